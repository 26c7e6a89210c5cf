//! Indirect dispatch arguments for passes over the live particles (`shaders/dispatch.wgsl`): the
//! GPU turns its own particle count into workgroup counts, so the CPU never reads the count.

use super::context::GpuContext;
use super::error::GpuSimError;

/// Workgroup size of every per-particle pass.
pub const WORKGROUP: u32 = 256;

/// Most workgroups along `x` in a dispatch whose size the GPU decides (`workgroup_grid` in
/// `shaders/workgroups.wgsl`): beyond it the grid has rows along `y`. Well under the 65,535 a
/// dimension allows everywhere, so that a scan test on lavapipe (128 MiB per storage binding)
/// reaches the 2-D path that the per-particle passes take beyond 4.2M particles.
pub const MAX_WORKGROUPS_X: u32 = 16_384;

/// The pipeline writing `(x, y, 1)` for `ceil(live / 256)` workgroups (`workgroup_grid`).
pub struct ParticleDispatch {
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    /// The indirect arguments (12 bytes).
    pub args: wgpu::Buffer,
}

impl ParticleDispatch {
    /// Arguments computed from `live[0]`.
    pub fn new(ctx: &GpuContext, live: &wgpu::Buffer) -> Result<Self, GpuSimError> {
        let kernel = &ctx.pipelines()?.particle_args;
        let args = ctx.storage("sph:buffer:particle-args", 12, wgpu::BufferUsages::INDIRECT);
        let bind_group = kernel.bind(ctx, 0, &[("live", live), ("args", &args)])?;
        Ok(Self { pipeline: kernel.pipeline().clone(), bind_group, args })
    }

    /// Records the argument pass (its own compute pass: the arguments are then used as INDIRECT).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder) {
        let mut pass = super::profile::begin_pass(encoder, "sph:pass:particle-args");
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        super::context::count_dispatch();
        pass.dispatch_workgroups(1, 1, 1);
    }
}
