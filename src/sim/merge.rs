//! Pass 2, **merge** on the GPU (`shaders/merge.wgsl`): the twin of
//! [`crate::reference::merge`]. Head flags of the voxel runs, an exclusive scan of the flags into
//! output slots, one thread per run merging its members in ascending index order, and a GPU-side
//! copy of the new count into `live[0]`. Sums are in `f32` (the CPU twin uses `f64`).

use bytemuck::{Pod, Zeroable};

use super::bin::GpuBin;
use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::compact::GpuCompaction;

/// Runs up to this length are merged in index order (deterministic); longer ones in slot order.
pub const MAX_ORDERED_RUN: u32 = 64;

/// Mirror of the WGSL `MergeParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuMergeParams {
    /// `sigma` of Eq 3.
    pub sigma: f32,
    /// See [`MAX_ORDERED_RUN`].
    pub max_ordered_run: u32,
    /// Padding.
    pub _pad: [u32; 2],
}

/// Pipelines and buffers of the merge pass from one particle buffer into another.
pub struct GpuMerge {
    mark: wgpu::ComputePipeline,
    runs: wgpu::ComputePipeline,
    mark_group: wgpu::BindGroup,
    runs_group: wgpu::BindGroup,
    /// Head flags, scanned in place into output slots (`compaction.slots`).
    pub compaction: GpuCompaction,
    params: wgpu::Buffer,
}

impl GpuMerge {
    /// Merges `particles_in` (binned by `bin`) into `particles_out`; `live[0]` is updated.
    pub fn new(
        ctx: &GpuContext,
        sigma: f32,
        bin: &GpuBin,
        live: &wgpu::Buffer,
        particles_in: &wgpu::Buffer,
        particles_out: &wgpu::Buffer,
        capacity: u32,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let params = ctx.uniform("sph:buffer:merge-params", &GpuMergeParams { sigma, max_ordered_run: MAX_ORDERED_RUN, _pad: [0; 2] });
        let compaction = GpuCompaction::new(ctx, "compaction", capacity, live)?;
        let buffers = [
            ("params", &params),
            ("live", live),
            ("sorted", &bin.sort.sorted),
            ("particle_key", &bin.particle_key),
            ("head_slot", &compaction.slots),
            ("particles_in", particles_in),
            ("particles_out", particles_out),
        ];
        let mark_group = pipes.merge_heads.bind(ctx, 0, &buffers)?;
        let runs_group = pipes.merge_runs.bind(ctx, 0, &buffers)?;
        let (mark, runs) = (pipes.merge_heads.pipeline().clone(), pipes.merge_runs.pipeline().clone());
        Ok(Self { mark, runs, mark_group, runs_group, compaction, params })
    }

    /// Changes `sigma` of Eq 3 for the following steps (a live `SphParams` change).
    pub fn set_sigma(&self, ctx: &GpuContext, sigma: f32) {
        let params = GpuMergeParams { sigma, max_ordered_run: MAX_ORDERED_RUN, _pad: [0; 2] };
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
    }

    /// Records the pass after the bin pass; `live` is the buffer given to [`GpuMerge::new`].
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch, live: &wgpu::Buffer) {
        {
            let mut pass = super::profile::begin_pass(encoder, "sph:pass:merge-heads");
            pass.set_pipeline(&self.mark);
            pass.set_bind_group(0, &self.mark_group, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups_indirect(&dispatch.args, 0);
        }
        self.compaction.encode_scan(encoder);
        {
            let mut pass = super::profile::begin_pass(encoder, "sph:pass:merge-runs");
            pass.set_pipeline(&self.runs);
            pass.set_bind_group(0, &self.runs_group, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups_indirect(&dispatch.args, 0);
        }
        // The new live count: the number of runs.
        encoder.copy_buffer_to_buffer(self.compaction.total(), 0, live, 0, 4);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particle::{Particle, ParticleFlags};
    use crate::reference::bin::{bin, BucketGrid, MergeRule};
    use crate::reference::merge::merge;
    use crate::scene::FluidDomain;
    use crate::sim::bin::GpuBucketGrid;
    use bevy::math::Vec3;

    #[test]
    fn gpu_merge_matches_cpu() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::new(0.3, 0.2, 0.1), cell_size: 0.004 };
        let capacity = 20_000u32;
        let mut s = 5u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let n = 15_071usize;
        let mut particles: Vec<Particle> = (0..n)
            .map(|_| {
                let x = Vec3::new(rnd(), rnd(), rnd()) * domain.extent();
                let v = Vec3::new(rnd(), rnd(), rnd()) - Vec3::splat(0.5);
                let mut p = Particle::new(x, v, 1e-4 * (1.0 + rnd()), 990.0 + 20.0 * rnd(), 0.005);
                if rnd() < 0.7 {
                    p.flags = ParticleFlags::INNER;
                }
                p
            })
            .collect();
        let grid = BucketGrid::new(&domain, n as u32);
        let (expect, counts) = merge(&particles, &bin(&particles, &grid, &MergeRule::anywhere(1.0)), 1.3);
        assert!(counts.removed > 1000, "the test must merge: {counts:?}");
        particles.resize(capacity as usize, Particle::default());
        let input = ctx.storage_init("sph:buffer:particles-a", &particles);
        let output = ctx.storage("sph:buffer:particles-b", capacity as u64 * 48, wgpu::BufferUsages::empty());
        let live = ctx.storage_init("sph:buffer:live", &crate::sim::bin::tests::state_words(n as u32));
        let dispatch = ParticleDispatch::new(&ctx, &live).unwrap();
        let keys = ctx.storage("sph:test:voxel-keys", capacity as u64 * 8, wgpu::BufferUsages::empty());
        let bin_pass = GpuBin::new(&ctx, &GpuBucketGrid::new(&BucketGrid::new(&domain, capacity), &MergeRule::anywhere(1.0)), &input, &live, &keys, capacity, 0).unwrap();
        let merge_pass = GpuMerge::new(&ctx, 1.3, &bin_pass, &live, &input, &output, capacity).unwrap();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        dispatch.encode(&mut encoder);
        bin_pass.encode(&mut encoder, &dispatch);
        merge_pass.encode(&mut encoder, &dispatch, &live);
        ctx.queue.submit([encoder.finish()]);
        let count = ctx.read_back::<u32>(&live, 1)[0] as usize;
        assert_eq!(count, expect.len(), "particle count after merging");
        let got: Vec<Particle> = ctx.read_back(&output, count);
        for (i, (g, e)) in got.iter().zip(&expect).enumerate() {
            let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
            assert!(close(g.mass, e.mass) && close(g.density, e.density) && close(g.h, e.h), "{i}: {g:?} vs {e:?}");
            assert!((g.position - e.position).length() < 1e-6 && (g.velocity - e.velocity).length() < 1e-5, "{i}: {g:?} vs {e:?}");
            assert_eq!(g.flags, e.flags, "{i}");
        }
        let (m_gpu, m_cpu): (f64, f64) = (got.iter().map(|p| p.mass as f64).sum(), expect.iter().map(|p| p.mass as f64).sum());
        assert!((m_gpu - m_cpu).abs() < 1e-6 * m_cpu);
    }
}
