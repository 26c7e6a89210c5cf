//! Pass 1, **bin** on the GPU (`shaders/bin.wgsl`, `shaders/bin_scatter.wgsl`,
//! `shaders/bin_sort.wgsl`): the twin of [`crate::reference::bin`]. A counting sort by bucket of
//! the binning table ([`BucketGrid`]: room for the capacity, the live count's size in use; nothing
//! per voxel of the domain): atomic counts (each particle keeps its rank within its bucket), an
//! exclusive scan of the bucket counts, a scatter, then each bucket ordered by (voxel key, index). Afterwards `sorted` is the reference's order
//! and each voxel's particles are one run.

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::scan::{GpuScan, ScanBindings, ScanLength};
use crate::grid::{BucketGrid, MergeRule};

/// Mirror of the WGSL `BucketGrid` (64 bytes): the bucket grid and the [`MergeRule`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuBucketGrid {
    /// Centre of voxel (0, 0, 0).
    pub origin: [f32; 3],
    /// `1 / s`.
    pub inv_cell: f32,
    /// Voxels per axis.
    pub dims: [u32; 3],
    /// `MergeRule::cap` (kg).
    pub merge_cap: f32,
    /// `MergeRule::wall_min` (m).
    pub wall_min: [f32; 3],
    /// `MergeRule::wall_clearance` (units of `h`).
    pub wall_clearance: f32,
    /// `MergeRule::wall_max` (m).
    pub wall_max: [f32; 3],
    /// Padding to 16 bytes.
    pub table: u32,
}

impl GpuBucketGrid {
    /// From the CPU grid and the merge rule.
    pub fn new(grid: &BucketGrid, rule: &MergeRule) -> Self {
        let geometry = Self { origin: grid.origin.to_array(), inv_cell: grid.inv_cell(), dims: grid.dims.to_array(), table: grid.table, ..Self::zeroed() };
        geometry.with_rule(rule)
    }

    /// The same grid with another merge rule.
    pub fn with_rule(self, rule: &MergeRule) -> Self {
        Self {
            merge_cap: rule.cap,
            wall_min: rule.wall_min.to_array(),
            wall_clearance: rule.wall_clearance,
            wall_max: rule.wall_max.to_array(),
            ..self
        }
    }
}

/// Index of the binning table's size in use in the step state (WGSL `STATE_BIN_TABLE`).
pub const STATE_BIN_TABLE: u32 = 22;

/// Buffers and pipelines of the bin pass for a particle buffer.
pub struct GpuBin {
    count: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
    sort: wgpu::ComputePipeline,
    count_group: wgpu::BindGroup,
    scatter_group: wgpu::BindGroup,
    sort_group: wgpu::BindGroup,
    scan: GpuScan,
    scan_bindings: ScanBindings,
    grid: GpuBucketGrid,
    grid_buffer: wgpu::Buffer,
    /// Bucket counts, scanned in place into offsets.
    pub voxel_offsets: wgpu::Buffer,
    /// Bucket of each particle.
    pub particle_voxel: wgpu::Buffer,
    /// Voxel key of each particle (`vec2<u32>`: the low and high words of [`BucketGrid::key`]).
    pub particle_key: wgpu::Buffer,
    /// Rank of each particle within its voxel.
    pub particle_rank: wgpu::Buffer,
    /// Particle indices in voxel order.
    pub sorted: wgpu::Buffer,
    voxel_bytes: u64,
}

impl GpuBin {
    /// The bin pass over `particles` (capacity `capacity`), whose live count is `live[0]` and
    /// whose table in use is `live[STATE_BIN_TABLE]` buckets (at most `grid.table`).
    pub fn new(
        ctx: &GpuContext,
        grid: &GpuBucketGrid,
        particles: &wgpu::Buffer,
        live: &wgpu::Buffer,
        capacity: u32,
    ) -> Result<Self, String> {
        let voxels = grid.table;
        if !voxels.is_power_of_two() {
            return Err(format!("the binning table needs a power-of-two size, not {voxels}"));
        }
        let pipes = ctx.pipelines().map_err(|e| e.to_string())?;
        let grid_buffer = ctx.uniform("sph:buffer:bucket-grid", grid);
        let voxel_bytes = voxels as u64 * 4;
        let voxel_offsets = ctx.storage("sph:buffer:voxel-offsets", voxel_bytes, wgpu::BufferUsages::empty());
        let per_particle = capacity as u64 * 4;
        let particle_voxel = ctx.storage("sph:buffer:particle-bucket", per_particle, wgpu::BufferUsages::empty());
        let particle_key = ctx.storage("sph:buffer:particle-voxel-key", 2 * per_particle, wgpu::BufferUsages::empty());
        let particle_rank = ctx.storage("sph:buffer:particle-rank", per_particle, wgpu::BufferUsages::empty());
        let sorted = ctx.storage("sph:buffer:sorted", per_particle, wgpu::BufferUsages::empty());
        // The bucket counts are scanned in place into offsets; the scatter and the sort read them
        // under their own names.
        let buffers = [
            ("grid", &grid_buffer),
            ("particles", particles),
            ("live", live),
            ("bucket_counts", &voxel_offsets),
            ("voxel_offsets", &voxel_offsets),
            ("bucket_offsets", &voxel_offsets),
            ("particle_bucket", &particle_voxel),
            ("particle_voxel", &particle_voxel),
            ("particle_rank", &particle_rank),
            ("particle_key", &particle_key),
            ("sorted", &sorted),
        ];
        let count_group = pipes.bin_count.bind(ctx, 0, &buffers)?;
        let scatter_group = pipes.scatter.bind(ctx, 0, &buffers)?;
        let sort_group = pipes.bin_sort.bind(ctx, 0, &buffers)?;
        let (count, scatter, sort) = (pipes.bin_count.pipeline().clone(), pipes.scatter.pipeline().clone(), pipes.bin_sort.pipeline().clone());
        let scan = GpuScan::new(ctx, "voxels", voxels, ScanLength::Dynamic(STATE_BIN_TABLE))?;
        let scan_bindings = scan.bind(ctx, &voxel_offsets, Some(live))?;
        Ok(Self { count, scatter, sort, count_group, scatter_group, sort_group, scan, scan_bindings, grid: *grid, grid_buffer, voxel_offsets, particle_voxel, particle_key, particle_rank, sorted, voxel_bytes })
    }

    /// Changes the merge rule for the following steps (a live `AdaptiveParams` change).
    pub fn set_merge_rule(&mut self, ctx: &GpuContext, rule: &MergeRule) {
        self.grid = self.grid.with_rule(rule);
        ctx.queue.write_buffer(&self.grid_buffer, 0, bytemuck::bytes_of(&self.grid));
    }

    /// Records the pass; `dispatch` must have been encoded for the current live count.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        encoder.clear_buffer(&self.voxel_offsets, 0, Some(self.voxel_bytes));
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("sph:pass:bin-count"), timestamp_writes: None });
            pass.set_pipeline(&self.count);
            pass.set_bind_group(0, &self.count_group, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups_indirect(&dispatch.args, 0);
        }
        self.scan.encode(encoder, &self.scan_bindings);
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("sph:pass:bin-scatter"), timestamp_writes: None });
            pass.set_pipeline(&self.scatter);
            pass.set_bind_group(0, &self.scatter_group, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups_indirect(&dispatch.args, 0);
        }
        let groups = self.grid.table.div_ceil(256);
        let x = groups.min(65_535);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("sph:pass:bin-sort"), timestamp_writes: None });
        pass.set_pipeline(&self.sort);
        pass.set_bind_group(0, &self.sort_group, &[]);
        super::context::count_dispatch();
        pass.dispatch_workgroups(x, groups.div_ceil(x), 1);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::particle::{Particle, ParticleFlags};
    use crate::reference::bin::bin;
    use crate::scene::FluidDomain;
    use bevy::math::Vec3;

    /// A step state with `n` live particles and the binning table in use for them.
    pub(crate) fn state_words(n: u32) -> Vec<u32> {
        let mut words = vec![0u32; 24];
        words[0] = n;
        words[STATE_BIN_TABLE as usize] = crate::neighbours::table_size(n);
        words
    }

    #[test]
    fn gpu_bin_matches_cpu() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let domain = FluidDomain { min: Vec3::new(-0.1, 0.0, 0.2), max: Vec3::new(0.5, 0.3, 0.35), cell_size: 0.004 };
        let capacity = 40_000u32;
        let mut s = 99u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let n = 20_011usize;
        let mut particles: Vec<Particle> = (0..n)
            .map(|_| {
                let x = domain.min + Vec3::new(rnd(), rnd(), rnd()) * domain.extent();
                let mut p = Particle::new(x, Vec3::ZERO, if rnd() < 0.1 { 9.0 } else { 1.0 }, 1000.0, 0.01);
                if rnd() < 0.5 {
                    p.flags = ParticleFlags::INNER;
                }
                p
            })
            .collect();
        // Real walls: with h = 0.01 and a clearance of 1.26 h, the inner particles within 12.6 mm
        // of a wall (about a quarter of them in this thin box) keep their closest voxel.
        let rule = MergeRule { cap: 5.0, wall_min: domain.min, wall_max: domain.max, wall_clearance: 1.26 };
        let near_wall = particles.iter().filter(|p| p.is_inner() && p.mass < rule.cap && !rule.may_merge(p)).count();
        assert!(near_wall > 1000, "the test must exercise the wall clearance: {near_wall}");
        // The CPU bins through the table for n particles; the GPU has room for its capacity and
        // uses the table for its live count, the same.
        let grid = BucketGrid::new(&domain, n as u32);
        let expect = bin(&particles, &grid, &rule);
        particles.resize(capacity as usize, Particle::default());
        let buffer = ctx.storage_init("sph:buffer:particles", &particles);
        let live = ctx.storage_init("sph:buffer:live", &state_words(n as u32));
        let gpu_grid = GpuBucketGrid::new(&BucketGrid::new(&domain, capacity), &rule);
        let dispatch = ParticleDispatch::new(&ctx, &live).unwrap();
        let pass = GpuBin::new(&ctx, &gpu_grid, &buffer, &live, capacity).unwrap();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        dispatch.encode(&mut encoder);
        pass.encode(&mut encoder, &dispatch);
        ctx.queue.submit([encoder.finish()]);
        let keys: Vec<[u32; 2]> = ctx.read_back(&pass.particle_key, n);
        let voxel: Vec<u64> = keys.iter().map(|k| k[0] as u64 | (k[1] as u64) << 32).collect();
        assert_eq!(voxel, expect.voxel, "voxel key of each particle");
        // The sort is exactly the reference's: by (bucket, voxel key, index).
        let sorted: Vec<u32> = ctx.read_back(&pass.sorted, n);
        assert_eq!(sorted, expect.order);
        // Running it again (counts cleared each time) gives the same offsets.
        assert!(grid.table < gpu_grid.table, "the test must use a table smaller than the room");
        let offsets: Vec<u32> = ctx.read_back(&pass.voxel_offsets, grid.table as usize);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        dispatch.encode(&mut encoder);
        pass.encode(&mut encoder, &dispatch);
        ctx.queue.submit([encoder.finish()]);
        assert_eq!(ctx.read_back::<u32>(&pass.voxel_offsets, grid.table as usize), offsets);
        assert_eq!(ctx.read_back::<u32>(&pass.sorted, n), expect.order);
    }
}
