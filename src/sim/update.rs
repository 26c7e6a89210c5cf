//! Pass 4a, **update** on the GPU (`shaders/update.wgsl`): the twin of
//! [`crate::reference::update`] — the density update between the gathers, then integration,
//! walls and classification.

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::shader::with_common;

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
    ) -> Result<Self, String> {
        let source = with_common(include_str!("../../shaders/update.wgsl"));
        let advance = ctx.compute_pipeline("sph:pipeline:advance-density", &source, "advance_density")?;
        let integrate = ctx.compute_pipeline("sph:pipeline:integrate", &source, "integrate")?;
        let advance_group = ctx.bind_group(
            "sph:bind-group:advance-density",
            &advance.get_bind_group_layout(0),
            &[(0, params), (2, state), (3, particles), (4, interactions), (5, pressure_terms)],
        );
        let integrate_group = ctx.bind_group(
            "sph:bind-group:integrate",
            &integrate.get_bind_group_layout(0),
            &[(0, params), (1, adaptive), (2, state), (3, particles), (4, interactions)],
        );
        Ok(Self { advance, integrate, advance_group, integrate_group })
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
