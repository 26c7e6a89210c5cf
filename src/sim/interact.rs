//! Pass 3, **interact** on the GPU (`shaders/interact.wgsl`): the twin of
//! [`crate::reference::interact`] — the density gather (Eq 4, Eq 8, delta) and, after the density
//! update, the force gather (Eq 2, Eq 5, `Pi_ab`), with the walls as mirrors.

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::grid::GpuGrid;

/// The two gathers.
pub struct GpuInteract {
    density: wgpu::ComputePipeline,
    forces: wgpu::ComputePipeline,
    density_group: wgpu::BindGroup,
    forces_group: wgpu::BindGroup,
}

impl GpuInteract {
    /// Gathers over `particles` with the neighbour grid `grid`, writing `interactions`.
    pub fn new(
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles: &wgpu::Buffer,
        grid: &GpuGrid,
        interactions: &wgpu::Buffer,
        pressure_terms: &wgpu::Buffer,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let buffers = [
            ("params", params),
            ("state", state),
            ("particles", particles),
            ("cell_offsets", &grid.sort.offsets),
            ("cell_sorted", &grid.sort.sorted),
            ("cell_probes", &grid.cell_probes),
            ("interactions", interactions),
            ("pressure_terms", pressure_terms),
            ("neighbour_levels", &grid.levels),
        ];
        let density_group = pipes.interact_density.bind(ctx, 0, &buffers)?;
        let forces_group = pipes.interact_forces.bind(ctx, 0, &buffers)?;
        Ok(Self { density: pipes.interact_density.pipeline().clone(), forces: pipes.interact_forces.pipeline().clone(), density_group, forces_group })
    }

    /// The density gather.
    pub fn encode_density(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:interact-density", &self.density, &self.density_group, Some(&dispatch.args));
    }

    /// The force gather.
    pub fn encode_forces(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:interact-forces", &self.forces, &self.forces_group, Some(&dispatch.args));
    }
}
