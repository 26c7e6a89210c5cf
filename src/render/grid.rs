//! The **render grid** (`shaders/render_grid.wgsl`): the GPU-built structure that gives every pixel
//! its metaball set (the paper's section 6.2 uses DX10 grouping textures; we use a uniform grid
//! walked along the ray). Built every frame from the simulation's surface list, entirely on the
//! GPU: collect the items, count the cells each item's sphere overlaps, prefix-sum the counts,
//! scatter the item indices. Nothing about particles goes through the CPU.
//!
//! Its cost and size follow the surface: inner particles are not in the surface list, so a deeper
//! body of water with the same free surface builds (and ray-casts) the same grid.

use bevy::math::{UVec3, Vec3};
use bytemuck::{Pod, Zeroable};

use crate::params::MetaballParams;
use crate::scene::FluidDomain;
use crate::sim::context::GpuContext;
use crate::sim::error::GpuSimError;
use crate::sim::dispatch::ParticleDispatch;
use crate::sim::engine::GpuSimulation;
use crate::sim::scan::{GpuScan, ScanBindings, ScanLength};

/// Most cells a render grid may have; beyond it the cells grow instead.
pub const MAX_RENDER_CELLS: u32 = 1 << 22;

/// Wall-contact particles (see [`MetaballParams::draw_wall_contact`]) lie within this many `h` of
/// a wall of the domain.
pub const WALL_BAND: f32 = 1.0;

/// Entries (item-in-cell pairs) per particle of capacity: a sphere no wider than a cell overlaps
/// at most 2 x 2 x 2 cells.
pub const ENTRIES_PER_PARTICLE: u64 = 8;

/// Where the render grid lies: a box around the domain, cut into cubic cells. Computed once per
/// scene in the main world (it also sizes the proxy mesh) and used unchanged in the render world.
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
    /// most [`MAX_RENDER_CELLS`] cells.
    pub fn new(domain: &FluidDomain, h_max: f32, c1: f32) -> Self {
        let size = domain.max - domain.min;
        let mut cell = (2.5 * c1 * h_max).max(1e-4 * size.max_element());
        loop {
            let dims = ((size + Vec3::splat(2.0 * cell)) / cell).ceil().as_uvec3().max(UVec3::ONE);
            if (dims.x as u64) * (dims.y as u64) * (dims.z as u64) <= MAX_RENDER_CELLS as u64 {
                return Self { origin: domain.min - Vec3::splat(cell), cell, dims, domain_min: domain.min, domain_max: domain.max };
            }
            cell *= 1.25;
        }
    }

    /// Upper corner (m).
    pub fn max(&self) -> Vec3 {
        self.origin + self.dims.as_vec3() * self.cell
    }

    /// Number of cells.
    pub fn cells(&self) -> u32 {
        self.dims.x * self.dims.y * self.dims.z
    }
}

/// Mirror of the WGSL `struct RenderGrid` (render_grid.wgsl, metaball.wgsl): 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuRenderGrid {
    /// Lower corner (m).
    pub origin: Vec3,
    /// Cell edge (m).
    pub cell: f32,
    /// Cells per axis.
    pub dims: UVec3,
    /// `dims.x * dims.y * dims.z`.
    pub cells: u32,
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
    /// The uniform for `plan` with `params`.
    pub fn new(plan: &RenderGridPlan, params: &MetaballParams, max_entries: u32) -> Self {
        let debug = params.debug_view;
        Self {
            origin: plan.origin,
            cell: plan.cell,
            dims: plan.dims,
            cells: plan.cells(),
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
    /// First entry of each cell (`cells + 1` words; the last is the total).
    pub starts: wgpu::Buffer,
    /// Item index per entry, grouped by cell.
    pub entries: wgpu::Buffer,
    /// `vec4(position, radius)` per item.
    pub items: wgpu::Buffer,
    /// Particle flags per item (the debug view colours by them).
    pub item_flags: wgpu::Buffer,
    /// `[items, dropped entries, wall-contact items, 0]`.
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
        let cells = plan.cells();
        let binding_words = ctx.device.limits().max_storage_buffer_binding_size / 4;
        let max_entries = (sim.capacity as u64 * ENTRIES_PER_PARTICLE).min(binding_words).min(u32::MAX as u64) as u32;
        let uniform = GpuRenderGrid::new(plan, params, max_entries);
        let uniform_buffer = ctx.uniform("sph:buffer:render-grid", &uniform);
        let starts = ctx.storage("sph:buffer:render-starts", (cells as u64 + 1) * 4, wgpu::BufferUsages::empty());
        let fill = ctx.storage("sph:buffer:render-fill", (cells as u64 + 1) * 4, wgpu::BufferUsages::empty());
        let entries = ctx.storage("sph:buffer:render-entries", max_entries as u64 * 4, wgpu::BufferUsages::empty());
        let items = ctx.storage("sph:buffer:render-items", sim.capacity as u64 * 16, wgpu::BufferUsages::empty());
        let item_flags = ctx.storage("sph:buffer:render-item-flags", sim.capacity as u64 * 4, wgpu::BufferUsages::empty());
        let render_state = ctx.storage("sph:buffer:render-state", 16, wgpu::BufferUsages::empty());
        let scan = GpuScan::new(ctx, "render", cells + 1, ScanLength::Static(cells + 1))?;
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
        self.uniform = GpuRenderGrid::new(&plan, params, self.uniform.max_entries);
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

    /// The cell starts (`cells + 1` words) and entries of the last build (tests only).
    pub fn read_cells(&self, ctx: &GpuContext) -> (Vec<u32>, Vec<u32>) {
        let starts: Vec<u32> = ctx.read_back(&self.starts, self.uniform.cells as usize + 1);
        let total = (starts[self.uniform.cells as usize] as usize).min(self.uniform.max_entries as usize);
        (starts, ctx.read_back(&self.entries, total))
    }

    /// The items of the last build (tests only).
    pub fn read_items(&self, ctx: &GpuContext) -> Vec<[f32; 4]> {
        let (n, _, _) = self.read_counts(ctx);
        ctx.read_back(&self.items, n as usize)
    }
}
