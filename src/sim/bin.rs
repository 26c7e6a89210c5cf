//! Pass 1, **bin** on the GPU (`shaders/bin.wgsl`, `shaders/bin_sort.wgsl`, and the shared
//! counting sort [`super::sort`]): the twin of [`crate::reference::bin`]. A counting sort by bucket
//! of the binning table ([`BucketGrid`]: room for the capacity, the live count's size in use;
//! nothing per voxel of the domain): atomic counts (each particle keeps its rank within its
//! bucket), an exclusive scan of the bucket counts, a scatter, then each bucket ordered by (voxel
//! key, index). Afterwards `sort.sorted` is the reference's order and each voxel's particles are
//! one run.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::error::GpuSimError;
use super::pipelines::SphPipelines;
use super::sort::GpuCountingSort;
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

/// Buffers and bind groups of the bin pass for a particle buffer.
pub struct GpuBin {
    pipes: Arc<SphPipelines>,
    count_group: wgpu::BindGroup,
    order_group: wgpu::BindGroup,
    grid: GpuBucketGrid,
    grid_buffer: wgpu::Buffer,
    /// The counting sort by bucket of the binning table (offsets, bucket and rank per particle,
    /// the sorted indices).
    pub sort: GpuCountingSort,
    /// Voxel key of each particle (`vec2<u32>`: the low and high words of [`BucketGrid::key`]);
    /// the caller's buffer, live from the bin to the merge only.
    pub particle_key: wgpu::Buffer,
}

impl GpuBin {
    /// The bin pass over `particles` (capacity `capacity`), whose live count is `live[0]` and
    /// whose table in use is `live[STATE_BIN_TABLE]` buckets (at most `grid.table`). Its sort has
    /// room for `share` buckets if that is more (a sort that shares its buffers: the neighbour
    /// table's). The voxel keys (8 bytes per particle) go to `keys`, which may be a buffer that is
    /// dead from the bin to the merge (the engine's interactions).
    pub fn new(
        ctx: &GpuContext,
        grid: &GpuBucketGrid,
        particles: &wgpu::Buffer,
        live: &wgpu::Buffer,
        keys: &wgpu::Buffer,
        capacity: u32,
        share: u32,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        if keys.size() < capacity as u64 * 8 {
            return Err(GpuSimError::BufferTooSmall { what: "voxel keys", bytes: keys.size(), needed: capacity as u64 * 8 });
        }
        let sort = GpuCountingSort::new(ctx, "bin", grid.table.max(share), STATE_BIN_TABLE, capacity, live)?;
        let grid_buffer = ctx.uniform("sph:buffer:bucket-grid", grid);
        let particle_key = keys.clone();
        // bin.wgsl counts into the sort's offsets (scanned in place); bin_sort.wgsl orders its
        // buckets by voxel key.
        let buffers = [
            ("grid", &grid_buffer),
            ("particles", particles),
            ("live", live),
            ("bucket_counts", &sort.offsets),
            ("bucket_offsets", &sort.offsets),
            ("particle_bucket", &sort.bucket),
            ("particle_rank", &sort.rank),
            ("particle_key", &particle_key),
            ("sorted", &sort.sorted),
        ];
        Ok(Self {
            count_group: pipes.bin_count.bind(ctx, 0, &buffers)?,
            order_group: pipes.bin_sort.bind(ctx, 0, &buffers)?,
            pipes: pipes.clone(),
            grid: *grid,
            grid_buffer,
            sort,
            particle_key,
        })
    }

    /// Changes the merge rule for the following steps (a live `AdaptiveParams` change).
    pub fn set_merge_rule(&mut self, ctx: &GpuContext, rule: &MergeRule) {
        self.grid = self.grid.with_rule(rule);
        ctx.queue.write_buffer(&self.grid_buffer, 0, bytemuck::bytes_of(&self.grid));
    }

    /// Records the pass; `dispatch` must have been encoded for the current live count, and the
    /// table in use (`STATE_BIN_TABLE`) set.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        self.sort.encode_clear(encoder);
        self.pipes.bin_count.pass(encoder, "sph:pass:bin-count", &[&self.count_group], Some(&dispatch.args));
        self.sort.encode_scatter(encoder, dispatch);
        self.sort.encode_order(encoder, &self.pipes.bin_sort, &[&self.order_group]);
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
        let keys = ctx.storage("sph:test:voxel-keys", capacity as u64 * 8, wgpu::BufferUsages::empty());
        let pass = GpuBin::new(&ctx, &gpu_grid, &buffer, &live, &keys, capacity, 0).unwrap();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        dispatch.encode(&mut encoder);
        pass.encode(&mut encoder, &dispatch);
        ctx.queue.submit([encoder.finish()]);
        let keys: Vec<[u32; 2]> = ctx.read_back(&pass.particle_key, n);
        let voxel: Vec<u64> = keys.iter().map(|k| k[0] as u64 | (k[1] as u64) << 32).collect();
        assert_eq!(voxel, expect.voxel, "voxel key of each particle");
        // The sort is exactly the reference's: by (bucket, voxel key, index).
        let sorted: Vec<u32> = ctx.read_back(&pass.sort.sorted, n);
        assert_eq!(sorted, expect.order);
        // Running it again (counts cleared each time) gives the same offsets.
        assert!(grid.table < gpu_grid.table, "the test must use a table smaller than the room");
        let offsets: Vec<u32> = ctx.read_back(&pass.sort.offsets, grid.table as usize);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        dispatch.encode(&mut encoder);
        pass.encode(&mut encoder, &dispatch);
        ctx.queue.submit([encoder.finish()]);
        assert_eq!(ctx.read_back::<u32>(&pass.sort.offsets, grid.table as usize), offsets);
        assert_eq!(ctx.read_back::<u32>(&pass.sort.sorted, n), expect.order);
    }
}
