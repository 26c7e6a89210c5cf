//! Pass 4b, **split** on the GPU (`shaders/split.wgsl`): the twin of [`crate::reference::split`] —
//! request flags, their exclusive scan, the deterministic write with the capacity respected, and
//! the new live count.

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::compact::GpuCompaction;

/// Pipelines and buffers of the split pass from one particle buffer into another.
pub struct GpuSplit {
    mark: wgpu::ComputePipeline,
    write: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    mark_group: wgpu::BindGroup,
    write_group: wgpu::BindGroup,
    finish_group: wgpu::BindGroup,
    compaction: GpuCompaction,
}

impl GpuSplit {
    /// Splits `particles_in` into `particles_out`, the children kept out of the `colliders`
    /// (`super::colliders::GpuColliders::buffer`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        adaptive: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles_in: &wgpu::Buffer,
        interactions: &wgpu::Buffer,
        particles_out: &wgpu::Buffer,
        colliders: &wgpu::Buffer,
        compaction: GpuCompaction,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let (split_rank, total) = (&compaction.slots, compaction.total());
        let buffers = [
            ("params", params),
            ("adaptive", adaptive),
            ("state", state),
            ("particles_in", particles_in),
            ("interactions", interactions),
            ("split_rank", split_rank),
            ("particles_out", particles_out),
            ("split_total", total),
            ("colliders", colliders),
        ];
        let mark_group = pipes.split_mark.bind(ctx, 0, &buffers)?;
        let write_group = pipes.split_write.bind(ctx, 0, &buffers)?;
        let finish_group = pipes.split_finish.bind(ctx, 0, &buffers)?;
        let (mark, write, finish) = (pipes.split_mark.pipeline().clone(), pipes.split_write.pipeline().clone(), pipes.split_finish.pipeline().clone());
        Ok(Self { mark, write, finish, mark_group, write_group, finish_group, compaction })
    }

    /// Records the split.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:split-mark", &self.mark, &self.mark_group, Some(&dispatch.args));
        self.compaction.encode_scan(encoder);
        GpuContext::pass(encoder, "sph:pass:split-write", &self.write, &self.write_group, Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:split-finish", &self.finish, &self.finish_group, None);
    }
}
