//! Pass 4b, **split** on the GPU (`shaders/split.wgsl`): the twin of [`crate::reference::split`] —
//! request flags, their exclusive scan, the deterministic write with the capacity respected, and
//! the new live count.

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::scan::{GpuScan, ScanBindings, ScanLength};
use super::shader::with_common;

/// Pipelines and buffers of the split pass from one particle buffer into another.
pub struct GpuSplit {
    mark: wgpu::ComputePipeline,
    write: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    mark_group: wgpu::BindGroup,
    write_group: wgpu::BindGroup,
    finish_group: wgpu::BindGroup,
    scan: GpuScan,
    scan_bindings: ScanBindings,
}

impl GpuSplit {
    /// Splits `particles_in` into `particles_out`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        adaptive: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles_in: &wgpu::Buffer,
        interactions: &wgpu::Buffer,
        particles_out: &wgpu::Buffer,
        capacity: u32,
    ) -> Result<Self, String> {
        let source = with_common(include_str!("../../shaders/split.wgsl"));
        let mark = ctx.compute_pipeline("sph:pipeline:split-mark", &source, "mark_splits")?;
        let write = ctx.compute_pipeline("sph:pipeline:split-write", &source, "write_split")?;
        let finish = ctx.compute_pipeline("sph:pipeline:split-finish", &source, "finish_split")?;
        let split_rank = ctx.storage("sph:buffer:split-rank", capacity as u64 * 4, wgpu::BufferUsages::empty());
        let scan = GpuScan::new(ctx, "split", capacity, ScanLength::Dynamic(0))?;
        let scan_bindings = scan.bind(ctx, &split_rank, Some(state));
        let total = scan.total_buffer();
        let mark_group = ctx.bind_group("sph:bind-group:split-mark", &mark.get_bind_group_layout(0), &[(1, adaptive), (2, state), (3, particles_in), (5, &split_rank)]);
        let write_group = ctx.bind_group(
            "sph:bind-group:split-write",
            &write.get_bind_group_layout(0),
            &[(0, params), (1, adaptive), (2, state), (3, particles_in), (4, interactions), (5, &split_rank), (6, particles_out), (7, total)],
        );
        let finish_group = ctx.bind_group("sph:bind-group:split-finish", &finish.get_bind_group_layout(0), &[(1, adaptive), (2, state), (7, total)]);
        Ok(Self { mark, write, finish, mark_group, write_group, finish_group, scan, scan_bindings })
    }

    /// Records the split.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:split-mark", &self.mark, &self.mark_group, Some(&dispatch.args));
        self.scan.encode(encoder, &self.scan_bindings);
        GpuContext::pass(encoder, "sph:pass:split-write", &self.write, &self.write_group, Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:split-finish", &self.finish, &self.finish_group, None);
    }
}
