//! The last good state (`shaders/checkpoint.wgsl`): a copy of the live particles and the step
//! state, taken on the GPU at each statistics readback that found nothing wrong and put back by
//! the one that found a fault ([`FluidStats::fault`](crate::stats::FluidStats::fault): a
//! non-finite field, or a particle faster than [`SphParams::max_speed`]). The decision is the
//! GPU's, in the frame whose statistics find the fault: nothing is read back for it. The plugin
//! enables it ([`GpuSimulation::enable_checkpoint`](super::engine::GpuSimulation::enable_checkpoint));
//! it costs one particle buffer and, per readback, one pass over the particles.
//!
//! What is not put back: the emitters' progress (an emitter goes on from where it was) and the
//! colliders (posed by the app each frame).

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::{MAX_WORKGROUPS_X, WORKGROUP};
use super::error::GpuSimError;
use crate::params::SphParams;

/// Mirror of the WGSL `CheckpointControl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCheckpointControl {
    /// [`SphParams::max_speed`] (m/s).
    pub max_speed: f32,
    /// 1: put the checkpoint back whatever the statistics say.
    pub restore: u32,
    /// Padding.
    pub _pad: [u32; 2],
}

/// The checkpoint's buffers and its two passes.
pub struct GpuCheckpoint {
    particles_pass: wgpu::ComputePipeline,
    state_pass: wgpu::ComputePipeline,
    particles_group: wgpu::BindGroup,
    state_group: wgpu::BindGroup,
    control: wgpu::Buffer,
    /// The last good particles (the size of `particles[0]`).
    saved: wgpu::Buffer,
    /// The last good step state.
    saved_state: wgpu::Buffer,
    /// Workgroups of the particle pass, over the whole capacity (the live count is the GPU's).
    groups: (u32, u32),
    current: GpuCheckpointControl,
}

impl GpuCheckpoint {
    /// A checkpoint of `particles` (a buffer of `capacity` particles) and `state`, holding their
    /// present contents (copied in `encoder`).
    pub fn new(
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        stats: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles: &wgpu::Buffer,
        capacity: u32,
        sph: &SphParams,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let current = GpuCheckpointControl { max_speed: sph.max_speed, ..Default::default() };
        let control = ctx.uniform("sph:buffer:checkpoint-control", &current);
        let saved = ctx.storage("sph:buffer:checkpoint-particles", particles.size(), wgpu::BufferUsages::empty());
        let saved_state = ctx.storage("sph:buffer:checkpoint-state", state.size(), wgpu::BufferUsages::empty());
        encoder.copy_buffer_to_buffer(particles, 0, &saved, 0, particles.size());
        encoder.copy_buffer_to_buffer(state, 0, &saved_state, 0, state.size());
        let buffers = [("control", &control), ("stats", stats), ("state", state), ("particles", particles), ("saved", &saved), ("saved_state", &saved_state)];
        let particles_group = pipes.checkpoint_particles.bind(ctx, 0, &buffers)?;
        let state_group = pipes.checkpoint_state.bind(ctx, 0, &buffers)?;
        let total = capacity.div_ceil(WORKGROUP).max(1);
        let x = total.min(MAX_WORKGROUPS_X);
        Ok(Self {
            particles_pass: pipes.checkpoint_particles.pipeline().clone(),
            state_pass: pipes.checkpoint_state.pipeline().clone(),
            particles_group,
            state_group,
            control,
            saved,
            saved_state,
            groups: (x, total.div_ceil(x)),
            current,
        })
    }

    /// Sets the speed limit and whether the next recorded checkpoint passes put the state back
    /// whatever the statistics say (written before the next submission).
    pub fn set_control(&mut self, ctx: &GpuContext, max_speed: f32, restore: bool) {
        let next = GpuCheckpointControl { max_speed, restore: restore as u32, _pad: [0; 2] };
        if next != self.current {
            ctx.queue.write_buffer(&self.control, 0, bytemuck::bytes_of(&next));
            self.current = next;
        }
    }

    /// Records the two passes (after the statistics reduction they read).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder) {
        {
            let mut pass = super::profile::begin_pass(encoder, "sph:pass:checkpoint-particles");
            pass.set_pipeline(&self.particles_pass);
            pass.set_bind_group(0, &self.particles_group, &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups(self.groups.0, self.groups.1, 1);
        }
        GpuContext::pass(encoder, "sph:pass:checkpoint-state", &self.state_pass, &self.state_group, None);
    }

    /// Bytes of GPU memory the checkpoint holds.
    pub fn bytes(&self) -> u64 {
        self.saved.size() + self.saved_state.size()
    }
}
