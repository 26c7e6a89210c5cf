//! The **render grid** (`shaders/render_grid.wgsl`): the GPU-built structure that gives every pixel
//! its metaball set (the paper's section 6.2 uses DX10 grouping textures; we use a uniform grid
//! walked along the ray). Built every frame from the simulation's surface list, entirely on the
//! GPU: collect the items, count the cells each item's sphere overlaps, prefix-sum the counts,
//! scatter the item indices. Nothing about particles goes through the CPU.
//!
//! Its cost follows the surface: inner particles are not in the surface list, so a deeper body of
//! water with the same free surface builds (and ray-casts) the same grid. Its memory follows the
//! particle capacity, never the box: the cells are hashed into a table of buckets
//! (`shaders/render_cells.wgsl`, [`bucket`]), so a large level keeps cells the size of its metaballs.

use bevy::math::{UVec3, Vec3};
use bytemuck::{Pod, Zeroable};

use crate::params::MetaballParams;
use crate::scene::FluidDomain;
use crate::sim::context::GpuContext;
use crate::sim::error::GpuSimError;
use crate::sim::dispatch::ParticleDispatch;
use crate::sim::engine::GpuSimulation;
use crate::sim::scan::{GpuScan, ScanBindings, ScanLength};

/// Most cells a render grid has along an axis: the cells are never smaller than this fraction of
/// the domain's longest side (the grid walk along a ray is bounded by the cells per axis).
pub const MAX_RENDER_CELLS_PER_AXIS: u32 = 10_000;

/// Words of the build's `render_state`: `[items, dropped entries, wall-contact items, 0, the items'
/// box lo (3), hi (3), 0, 0]` (the box's words as order-preserving integers, see
/// `ordered_bits` in `shaders/render_grid.wgsl`).
pub const RENDER_STATE_WORDS: u64 = 12;

/// First word of the items' box's lower corner in `render_state` (`shaders/render_cells.wgsl`).
pub const RENDER_BOUNDS_LO: usize = 4;

/// First word of the items' box's upper corner in `render_state`.
pub const RENDER_BOUNDS_HI: usize = 7;

/// Seed of the render table's row hash (the bucket grid and the neighbour levels use others).
pub const RENDER_ROW_SEED: u32 = 0x7e4d;

/// Bucket of render cell `c` in a table of `buckets` (a power of two) buckets: the neighbour
/// table's bucket function with the render seed, so a row of cells along `x` is a run of buckets
/// (`render_bucket` in `shaders/render_cells.wgsl`).
#[inline]
pub fn bucket(c: UVec3, buckets: u32) -> u32 {
    crate::neighbours::bucket(RENDER_ROW_SEED, c, buckets)
}

/// Buckets of the render table for a simulation of `capacity` particles on `plan`: two to four
/// per particle of capacity (a power of two, at least 1024), whatever the box, or fewer when the
/// box has fewer cells (a small tank keeps the table, and its clearing and scan each frame, the
/// size of its grid: on lavapipe a 262,144-bucket table cost the dam-break tank's frame 25-30 ms).
pub fn buckets_for(capacity: u32, plan: &RenderGridPlan) -> u32 {
    let cells = plan.dims.x as u64 * plan.dims.y as u64 * plan.dims.z as u64;
    let by_cells = cells.max(1024).next_power_of_two().min(1 << 31) as u32;
    crate::neighbours::table_size(capacity).min(by_cells)
}

/// Wall-contact particles (see [`MetaballParams::draw_wall_contact`]) lie within this many `h` of
/// a wall of the domain.
pub const WALL_BAND: f32 = 1.0;

/// Entries (item-in-cell pairs) per particle of capacity: a sphere no wider than a cell overlaps
/// at most 2 x 2 x 2 cells.
pub const ENTRIES_PER_PARTICLE: u64 = 8;

/// Where the render grid lies: a box around the domain, cut into cubic cells (hashed, so the box's
/// volume costs no memory). Computed once per scene in the main world (it also sizes the proxy
/// mesh) and used unchanged in the render world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderGridPlan {
    /// Lower corner (m).
    pub origin: Vec3,
    /// Cell edge (m).
    pub cell: f32,
    /// Cells along each axis.
    pub dims: UVec3,
    /// The domain's box (m): particles near its walls are drawn too.
    pub domain_min: Vec3,
    /// Upper corner of the domain (m).
    pub domain_max: Vec3,
}

impl RenderGridPlan {
    /// The grid for `domain` whose largest metaball radius is about `c1 * h_max`: cells twice
    /// that radius with a 25% margin for `h` growing (a sphere then overlaps at most 8 cells), one
    /// cell of margin around the domain (spheres reach past the walls by their radius), and at
    /// most [`MAX_RENDER_CELLS_PER_AXIS`] cells along an axis.
    pub fn new(domain: &FluidDomain, h_max: f32, c1: f32) -> Self {
        let size = domain.max - domain.min;
        let longest = size.max_element();
        let cell = (2.5 * c1 * h_max).max(longest / (MAX_RENDER_CELLS_PER_AXIS - 3) as f32);
        let dims = ((size + Vec3::splat(2.0 * cell)) / cell).ceil().as_uvec3().clamp(UVec3::ONE, UVec3::splat(MAX_RENDER_CELLS_PER_AXIS));
        Self { origin: domain.min - Vec3::splat(cell), cell, dims, domain_min: domain.min, domain_max: domain.max }
    }

    /// Upper corner (m).
    pub fn max(&self) -> Vec3 {
        self.origin + self.dims.as_vec3() * self.cell
    }

}

/// `ordered_bits` of `shaders/render_grid.wgsl`: an `f32` as a `u32` of the same order.
pub fn ordered_bits(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 { !b } else { b | 0x8000_0000 }
}

/// The inverse of [`ordered_bits`] (`from_ordered_bits` in `shaders/render_cells.wgsl`).
pub fn from_ordered_bits(u: u32) -> f32 {
    f32::from_bits(if u & 0x8000_0000 != 0 { u & 0x7fff_ffff } else { !u })
}

/// Mirror of the WGSL `struct RenderGrid` (shaders/render_cells.wgsl): 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuRenderGrid {
    /// Lower corner (m).
    pub origin: Vec3,
    /// Cell edge (m).
    pub cell: f32,
    /// Cells per axis.
    pub dims: UVec3,
    /// Buckets of the table ([`buckets_for`] the capacity and the box; a power of two).
    pub buckets: u32,
    /// Item radius over `h`: `c1` (metaball support `r_s = c1 h`) or the debug sphere size.
    pub radius_scale: f32,
    /// 1 in the debug view (every particle, paper Fig. 9), else 0 (surface metaballs).
    pub debug: u32,
    /// Capacity of the entry list.
    pub max_entries: u32,
    /// 1: draw the particles touching a wall as well ([`MetaballParams::draw_wall_contact`]).
    pub wall_contact: u32,
    /// Lower corner of the domain (m).
    pub wall_lo: Vec3,
    /// [`WALL_BAND`].
    pub wall_band: f32,
    /// Upper corner of the domain (m).
    pub wall_hi: Vec3,
    /// Padding.
    pub _pad: u32,
}

impl GpuRenderGrid {
    /// The uniform for `plan` with `params`, `buckets` buckets and room for `max_entries`.
    pub fn new(plan: &RenderGridPlan, params: &MetaballParams, buckets: u32, max_entries: u32) -> Self {
        let debug = params.debug_view;
        Self {
            origin: plan.origin,
            cell: plan.cell,
            dims: plan.dims,
            buckets,
            radius_scale: if debug { params.debug_radius } else { params.c1 },
            debug: debug as u32,
            max_entries,
            wall_contact: params.draw_wall_contact as u32,
            wall_lo: plan.domain_min,
            wall_band: WALL_BAND,
            wall_hi: plan.domain_max,
            _pad: 0,
        }
    }
}

/// Pipelines and buffers of the render grid of one simulation.
pub struct RenderGrid {
    /// The uniform's CPU copy.
    pub uniform: GpuRenderGrid,
    /// The uniform (bound by the material too).
    pub uniform_buffer: wgpu::Buffer,
    /// First entry of each bucket (`buckets + 1` words; the last is the total).
    pub starts: wgpu::Buffer,
    /// Item index per entry, grouped by bucket.
    pub entries: wgpu::Buffer,
    /// `vec4(position, radius)` per item.
    pub items: wgpu::Buffer,
    /// Particle flags per item (the debug view colours by them).
    pub item_flags: wgpu::Buffer,
    /// `[items, dropped entries, wall-contact items, 0, bounds ...]` ([`RENDER_STATE_WORDS`]; the
    /// material reads the items' box from it).
    pub render_state: wgpu::Buffer,
    fill: wgpu::Buffer,
    collect: wgpu::ComputePipeline,
    count: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
    groups: [wgpu::BindGroup; 3],
    scan: GpuScan,
    scan_bindings: ScanBindings,
    dispatch: ParticleDispatch,
}

impl RenderGrid {
    /// The render grid of `sim` laid out by `plan`.
    pub fn new(ctx: &GpuContext, sim: &GpuSimulation, plan: &RenderGridPlan, params: &MetaballParams) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let buckets = buckets_for(sim.capacity, plan);
        let binding_words = ctx.device.limits().max_storage_buffer_binding_size / 4;
        let max_entries = (sim.capacity as u64 * ENTRIES_PER_PARTICLE).min(binding_words).min(u32::MAX as u64) as u32;
        let uniform = GpuRenderGrid::new(plan, params, buckets, max_entries);
        let uniform_buffer = ctx.uniform("sph:buffer:render-grid", &uniform);
        let starts = ctx.storage("sph:buffer:render-starts", (buckets as u64 + 1) * 4, wgpu::BufferUsages::empty());
        let fill = ctx.storage("sph:buffer:render-fill", (buckets as u64 + 1) * 4, wgpu::BufferUsages::empty());
        let entries = ctx.storage("sph:buffer:render-entries", max_entries as u64 * 4, wgpu::BufferUsages::empty());
        let items = ctx.storage("sph:buffer:render-items", sim.capacity as u64 * 16, wgpu::BufferUsages::empty());
        let item_flags = ctx.storage("sph:buffer:render-item-flags", sim.capacity as u64 * 4, wgpu::BufferUsages::empty());
        let render_state = ctx.storage("sph:buffer:render-state", RENDER_STATE_WORDS * 4, wgpu::BufferUsages::empty());
        let scan = GpuScan::new(ctx, "render", buckets + 1, ScanLength::Static(buckets + 1))?;
        let scan_bindings = scan.bind(ctx, &starts, None)?;
        let dispatch = ParticleDispatch::new(ctx, &sim.state)?;
        let buffers = [
            ("grid", &uniform_buffer),
            ("state", &sim.state),
            ("surface", sim.surface_list()),
            ("particles", &sim.particles[0]),
            ("items", &items),
            ("item_flags", &item_flags),
            ("counts", &starts),
            ("fill", &fill),
            ("entries", &entries),
            ("render_state", &render_state),
        ];
        let groups = [pipes.render_collect.bind(ctx, 0, &buffers)?, pipes.render_count.bind(ctx, 0, &buffers)?, pipes.render_scatter.bind(ctx, 0, &buffers)?];
        let (collect, count, scatter) = (pipes.render_collect.pipeline().clone(), pipes.render_count.pipeline().clone(), pipes.render_scatter.pipeline().clone());
        Ok(Self {
            uniform,
            uniform_buffer,
            starts,
            entries,
            items,
            item_flags,
            render_state,
            fill,
            collect,
            count,
            scatter,
            groups,
            scan,
            scan_bindings,
            dispatch,
        })
    }

    /// Applies changed metaball parameters (radius scale, debug view).
    pub fn set_params(&mut self, ctx: &GpuContext, params: &MetaballParams) {
        let plan = RenderGridPlan {
            origin: self.uniform.origin,
            cell: self.uniform.cell,
            dims: self.uniform.dims,
            domain_min: self.uniform.wall_lo,
            domain_max: self.uniform.wall_hi,
        };
        self.uniform = GpuRenderGrid::new(&plan, params, self.uniform.buckets, self.uniform.max_entries);
        ctx.queue.write_buffer(&self.uniform_buffer, 0, bytemuck::bytes_of(&self.uniform));
    }

    /// Records the build (after the frame's simulation steps, before the cameras).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.clear_buffer(&self.starts, 0, None);
        encoder.clear_buffer(&self.render_state, 0, None);
        encoder.clear_buffer(&self.fill, 0, None);
        self.dispatch.encode(encoder);
        GpuContext::pass(encoder, "sph:pass:render-collect", &self.collect, &self.groups[0], Some(&self.dispatch.args));
        GpuContext::pass(encoder, "sph:pass:render-count", &self.count, &self.groups[1], Some(&self.dispatch.args));
        self.scan.encode(encoder, &self.scan_bindings);
        GpuContext::pass(encoder, "sph:pass:render-scatter", &self.scatter, &self.groups[2], Some(&self.dispatch.args));
    }

    /// `(items, dropped entries, wall-contact items)` of the last build (blocking; tests and tools
    /// only).
    pub fn read_counts(&self, ctx: &GpuContext) -> (u32, u32, u32) {
        let s: Vec<u32> = ctx.read_back(&self.render_state, 3);
        (s[0], s[1], s[2])
    }

    /// The bounding box `(lo, hi)` of the last build's items (their spheres), `None` without
    /// items (blocking; tests and tools only).
    pub fn read_bounds(&self, ctx: &GpuContext) -> Option<(Vec3, Vec3)> {
        let s: Vec<u32> = ctx.read_back(&self.render_state, RENDER_STATE_WORDS as usize);
        let corner = |first: usize, invert: bool| Vec3::from_array(std::array::from_fn(|a| from_ordered_bits(if invert { !s[first + a] } else { s[first + a] })));
        (s[0] > 0).then(|| (corner(RENDER_BOUNDS_LO, true), corner(RENDER_BOUNDS_HI, false)))
    }

    /// The bucket starts (`buckets + 1` words) and entries of the last build (tests only).
    pub fn read_cells(&self, ctx: &GpuContext) -> (Vec<u32>, Vec<u32>) {
        let starts: Vec<u32> = ctx.read_back(&self.starts, self.uniform.buckets as usize + 1);
        let total = (starts[self.uniform.buckets as usize] as usize).min(self.uniform.max_entries as usize);
        (starts, ctx.read_back(&self.entries, total))
    }

    /// Bytes of the grid's own buffers (starts, fill counters, entries, items and their flags;
    /// without the scan's block sums): they follow the simulation's capacity, not its box.
    pub fn bytes(&self) -> u64 {
        [&self.uniform_buffer, &self.starts, &self.fill, &self.entries, &self.items, &self.item_flags, &self.render_state].iter().map(|b| b.size()).sum()
    }

    /// The items of the last build (tests only).
    pub fn read_items(&self, ctx: &GpuContext) -> Vec<[f32; 4]> {
        let (n, _, _) = self.read_counts(ctx);
        ctx.read_back(&self.items, n as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ordered_bits_keep_the_order_of_floats_and_invert() {
        let xs = [f32::MIN, -1e30, -2.5, -1.0, -1e-30, -0.0, 0.0, 1e-30, 0.5, 1.0, 3.0e5, f32::MAX];
        for w in xs.windows(2) {
            assert!(ordered_bits(w[0]) <= ordered_bits(w[1]), "{} {}", w[0], w[1]);
        }
        for x in xs {
            assert_eq!(from_ordered_bits(ordered_bits(x)).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn the_wgsl_layout_constants_are_these() {
        let cells = crate::sim::shader::RENDER_CELLS;
        assert!(cells.contains(&format!("const RENDER_BOUNDS_LO: u32 = {RENDER_BOUNDS_LO}u;")));
        assert!(cells.contains(&format!("const RENDER_BOUNDS_HI: u32 = {RENDER_BOUNDS_HI}u;")));
        assert!(RENDER_BOUNDS_HI + 3 <= RENDER_STATE_WORDS as usize);
    }

    #[test]
    fn the_plan_keeps_its_cells_in_a_large_box() {
        let tank = FluidDomain { min: Vec3::ZERO, max: Vec3::new(0.6, 0.3, 0.15), cell_size: 0.004 };
        let level = FluidDomain { max: Vec3::new(20.0, 5.0, 20.0), ..tank };
        let (a, b) = (RenderGridPlan::new(&tank, 0.01, 1.0), RenderGridPlan::new(&level, 0.01, 1.0));
        assert_eq!(a.cell, b.cell);
        assert!(b.dims.max_element() <= MAX_RENDER_CELLS_PER_AXIS && b.max().cmpge(level.max).all());
        // A box too large for its metaballs' cells: the cells widen to the per-axis limit.
        let huge = FluidDomain { max: Vec3::splat(1.0e4), ..tank };
        let c = RenderGridPlan::new(&huge, 0.01, 1.0);
        assert!(c.dims.max_element() <= MAX_RENDER_CELLS_PER_AXIS && c.max().cmpge(huge.max).all(), "{c:?}");
    }
}
