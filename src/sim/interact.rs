//! Pass 3, **interact** on the GPU (`shaders/interact.wgsl`): the twin of
//! [`crate::reference::interact`] — the density gather (Eq 4, Eq 8, delta) and, after the density
//! update, the force gather (Eq 2, Eq 5, `Pi_ab`), with the walls as mirrors.

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::grid::GpuGrid;
use super::shader::with_neighbours;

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
    ) -> Result<Self, String> {
        let source = with_neighbours(include_str!("../../shaders/interact.wgsl"));
        // One shader, specialised into the two gathers by the `FORCES` override.
        let density = ctx.compute_pipeline_specialised("sph:pipeline:interact-density", &source, "gather", None, &[("FORCES", 0.0)])?;
        let forces = ctx.compute_pipeline_specialised("sph:pipeline:interact-forces", &source, "gather", None, &[("FORCES", 1.0)])?;
        let entries = [(0, params), (1, state), (2, particles), (3, &grid.cell_offsets), (4, &grid.cell_sorted), (5, interactions), (6, pressure_terms), (7, &grid.levels)];
        let density_group = ctx.bind_group("sph:bind-group:interact-density", &density.get_bind_group_layout(0), &entries);
        let forces_group = ctx.bind_group("sph:bind-group:interact-forces", &forces.get_bind_group_layout(0), &entries);
        Ok(Self { density, forces, density_group, forces_group })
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
