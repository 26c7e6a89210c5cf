//! Statistics on the GPU (`shaders/stats.wgsl`): the twin of
//! [`FluidStats::measure`](crate::stats::FluidStats::measure), reduced in a fixed order into a small
//! buffer that the app copies back asynchronously (throttled, and skippable).

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use crate::stats::FluidStats;

/// Bytes of the WGSL `Partial` (checked against naga): the first reduction keeps one per
/// invocation in workgroup memory (`tile`) and writes one per workgroup to `partials`.
pub const PARTIAL_BYTES: u32 = 48;

/// Mirror of the WGSL `Stats` (80 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuFluidStats {
    /// Live particles.
    pub particles: u32,
    /// Surface particles.
    pub surface: u32,
    /// Inner particles.
    pub inner: u32,
    /// Splits in the last step.
    pub splits: u32,
    /// Particles removed by merging in the last step.
    pub merges: u32,
    /// Splits suppressed by the capacity in the last step.
    pub suppressed: u32,
    /// Splits since the start (wraps at 2^32).
    pub total_splits: u32,
    /// Particles removed by merging since the start (wraps at 2^32).
    pub total_merges: u32,
    /// Smallest density.
    pub rho_min: f32,
    /// Largest density.
    pub rho_max: f32,
    /// Mean density.
    pub rho_avg: f32,
    /// Largest speed.
    pub v_max: f32,
    /// Total mass.
    pub mass: f32,
    /// Kinetic energy.
    pub kinetic_energy: f32,
    /// Time step of the last step.
    pub dt: f32,
    /// Particles with a non-finite field, left out of every other figure.
    pub faults: u32,
    /// Total momentum.
    pub momentum: [f32; 3],
    /// Padding.
    pub _pad2: f32,
}

impl GpuFluidStats {
    /// Into the `FluidStats` resource (step counter, time and wall time are the caller's).
    pub fn to_fluid_stats(self) -> FluidStats {
        FluidStats {
            particles: self.particles,
            surface: self.surface,
            inner: self.inner,
            splits: self.splits,
            merges: self.merges,
            total_splits: self.total_splits as u64,
            total_merges: self.total_merges as u64,
            suppressed_splits: self.suppressed,
            rho_min: self.rho_min,
            rho_avg: self.rho_avg,
            rho_max: self.rho_max,
            v_max: self.v_max,
            mass: self.mass as f64,
            momentum: bevy::math::Vec3::from_array(self.momentum).as_dvec3(),
            kinetic_energy: self.kinetic_energy as f64,
            dt: self.dt,
            non_finite: self.faults,
            ..Default::default()
        }
    }
}

/// The two reduction passes and the stats buffer.
pub struct GpuStats {
    partial: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    partial_group: wgpu::BindGroup,
    finish_group: wgpu::BindGroup,
    /// The result (`GpuFluidStats`), COPY_SRC for readback.
    pub buffer: wgpu::Buffer,
}

impl GpuStats {
    /// Statistics of `particles` (capacity `capacity`).
    pub fn new(ctx: &GpuContext, state: &wgpu::Buffer, particles: &wgpu::Buffer, capacity: u32) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let partials = ctx.storage("sph:buffer:stats-partials", capacity.div_ceil(super::dispatch::WORKGROUP).max(1) as u64 * PARTIAL_BYTES as u64, wgpu::BufferUsages::empty());
        let buffer = ctx.storage("sph:buffer:stats", std::mem::size_of::<GpuFluidStats>() as u64, wgpu::BufferUsages::empty());
        let buffers = [("state", state), ("particles", particles), ("partials", &partials), ("stats", &buffer)];
        let partial_group = pipes.stats_partial.bind(ctx, 0, &buffers)?;
        let finish_group = pipes.stats_final.bind(ctx, 0, &buffers)?;
        Ok(Self { partial: pipes.stats_partial.pipeline().clone(), finish: pipes.stats_final.pipeline().clone(), partial_group, finish_group, buffer })
    }

    /// Records the reduction (after a step, with `dispatch` encoded for the current count).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:stats-partial", &self.partial, &self.partial_group, Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:stats-final", &self.finish, &self.finish_group, None);
    }
}
