//! Pass 4a, **update** on the GPU (`shaders/update.wgsl`): the twin of
//! [`crate::reference::update`] — the density update between the gathers, then integration,
//! walls and classification.

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;

/// The two update kernels.
pub struct GpuUpdate {
    advance: wgpu::ComputePipeline,
    integrate: wgpu::ComputePipeline,
    advance_group: wgpu::BindGroup,
    integrate_group: wgpu::BindGroup,
}

impl GpuUpdate {
    /// Updates `particles` in place from `interactions`.
    pub fn new(
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        adaptive: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles: &wgpu::Buffer,
        interactions: &wgpu::Buffer,
        pressure_terms: &wgpu::Buffer,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let buffers = [
            ("params", params),
            ("adaptive", adaptive),
            ("state", state),
            ("particles", particles),
            ("interactions", interactions),
            ("pressure_terms", pressure_terms),
        ];
        let advance_group = pipes.advance_density.bind(ctx, 0, &buffers)?;
        let integrate_group = pipes.integrate.bind(ctx, 0, &buffers)?;
        Ok(Self { advance: pipes.advance_density.pipeline().clone(), integrate: pipes.integrate.pipeline().clone(), advance_group, integrate_group })
    }

    /// `rho += dt d rho/dt`, Eq 3, pressure terms.
    pub fn encode_advance_density(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:advance-density", &self.advance, &self.advance_group, Some(&dispatch.args));
    }

    /// Integration, walls, classification.
    pub fn encode_integrate(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:integrate", &self.integrate, &self.integrate_group, Some(&dispatch.args));
    }
}
