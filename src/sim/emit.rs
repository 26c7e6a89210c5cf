//! **Emission** (`shaders/emit.wgsl`): each [`FluidEmitter`] adds a layer of particles at the
//! start of a step whenever the simulated time passed its next emission time, entirely on the GPU
//! (the live count, the time and the emitter's own state stay in GPU buffers).

use bevy::math::Vec3;
use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use crate::kernel;
use crate::params::SphParams;
use crate::scene::FluidEmitter;

/// Most particles in one layer (the pass loops over them with one workgroup).
pub const MAX_LAYER: usize = 65_536;

/// Mirror of the WGSL `struct Emitter` (emit.wgsl): 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuEmitter {
    /// Nozzle centre (m).
    pub position: Vec3,
    /// Lattice spacing (m).
    pub spacing: f32,
    /// Emission velocity (m/s).
    pub velocity: Vec3,
    /// Particle mass `rho0 spacing^3` (kg).
    pub mass: f32,
    /// First axis of the nozzle plane.
    pub axis_u: Vec3,
    /// Smoothing length from Eq 3 (m).
    pub h: f32,
    /// Second axis of the nozzle plane.
    pub axis_w: Vec3,
    /// Initial density `rho0`.
    pub density: f32,
    /// Time between layers, `spacing / |velocity|` (s).
    pub period: f32,
    /// Particles per layer.
    pub layer: u32,
    /// Most particles to emit (0: no limit).
    pub limit: u32,
    /// 1 for the first emitter of a step.
    pub first: u32,
}

/// One emitter's pipeline and buffers.
pub struct GpuEmitterPass {
    pipeline: wgpu::ComputePipeline,
    group: wgpu::BindGroup,
    /// The emitter's particle mass (kg).
    pub mass: f32,
    /// `[next emission time (f32 bits), particles emitted]` (copied when the buffers grow).
    pub emit_state: wgpu::Buffer,
}

impl GpuEmitterPass {
    /// The pass for `emitter` (already validated against the domain) writing into `particles`.
    pub fn new(
        ctx: &GpuContext,
        emitter: &FluidEmitter,
        sph: &SphParams,
        first: bool,
        state: &wgpu::Buffer,
        particles: &wgpu::Buffer,
    ) -> Result<Self, GpuSimError> {
        let offsets = emitter.layer_offsets();
        if offsets.is_empty() || offsets.len() > MAX_LAYER {
            return Err(GpuSimError::EmitterLayer { particles: offsets.len(), max: MAX_LAYER });
        }
        let (axis_u, axis_w) = emitter.axes();
        let mass = sph.rest_density * emitter.spacing.powi(3);
        let uniform = GpuEmitter {
            position: emitter.position,
            spacing: emitter.spacing,
            velocity: emitter.velocity,
            mass,
            axis_u,
            h: kernel::smoothing_length(mass, sph.rest_density, sph.sigma),
            axis_w,
            density: sph.rest_density,
            period: emitter.period(),
            layer: offsets.len() as u32,
            limit: emitter.limit,
            first: first as u32,
        };
        let kernel = &ctx.pipelines()?.emit;
        let uniform_buffer = ctx.uniform("sph:buffer:emitter", &uniform);
        let emit_state = ctx.storage("sph:buffer:emitter-state", 16, wgpu::BufferUsages::empty());
        let offsets = ctx.storage_init("sph:buffer:emitter-offsets", &offsets);
        let group = kernel.bind(
            ctx,
            0,
            &[("emitter", &uniform_buffer), ("state", state), ("particles", particles), ("emit_state", &emit_state), ("offsets", &offsets)],
        )?;
        Ok(Self { pipeline: kernel.pipeline().clone(), group, mass, emit_state })
    }

    /// Records the pass (one workgroup; first thing in a step).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder) {
        GpuContext::pass(encoder, "sph:pass:emit", &self.pipeline, &self.group, None);
    }
}
