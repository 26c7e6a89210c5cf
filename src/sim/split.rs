//! Pass 4b, **split** on the GPU (`shaders/split.wgsl`, `shaders/drain.wgsl`): the twin of
//! [`crate::reference::split`] — request flags, their exclusive scan, the deterministic write with
//! the capacity respected, and the new live count; the drains' flags in a second compaction (only
//! scanned while drains exist) and their removed mass summed on the GPU.

use bevy::math::Vec3;
use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::compact::GpuCompaction;

use crate::drain::{DrainShape, FluidDrain, MAX_DRAINS};

/// `Drain.kind` of a box.
pub const DRAIN_CUBOID: u32 = 0;
/// `Drain.kind` of a ball.
pub const DRAIN_SPHERE: u32 = 1;

/// Mirror of the WGSL `struct Drain` (drain.wgsl): one [`FluidDrain`], 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuDrain {
    /// Centre (m).
    pub centre: Vec3,
    /// [`DRAIN_CUBOID`] or [`DRAIN_SPHERE`].
    pub kind: u32,
    /// Half extents of a box (m).
    pub half_extents: Vec3,
    /// Radius of a ball (m).
    pub radius: f32,
}

impl From<&FluidDrain> for GpuDrain {
    fn from(d: &FluidDrain) -> Self {
        match d.shape {
            DrainShape::Cuboid { half_extents } => Self { centre: d.centre, kind: DRAIN_CUBOID, half_extents, radius: 0.0 },
            DrainShape::Sphere { radius } => Self { centre: d.centre, kind: DRAIN_SPHERE, half_extents: Vec3::ZERO, radius },
        }
    }
}

/// Mirror of the WGSL `struct DrainSet` (a uniform buffer).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuDrainSet {
    /// Drains in use.
    pub count: u32,
    /// Padding.
    pub _pad: [u32; 3],
    /// The drains (the first `count`).
    pub items: [GpuDrain; MAX_DRAINS],
}

impl GpuDrainSet {
    /// The set of `drains` (at most [`MAX_DRAINS`]; the caller checks).
    pub fn new(drains: &[FluidDrain]) -> Self {
        let mut set = Self::zeroed();
        set.count = drains.len().min(MAX_DRAINS) as u32;
        for (item, d) in set.items.iter_mut().zip(drains) {
            *item = d.into();
        }
        set
    }
}

/// Pipelines and buffers of the split pass from one particle buffer into another.
pub struct GpuSplit {
    mark: wgpu::ComputePipeline,
    write: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    drained: wgpu::ComputePipeline,
    mark_group: wgpu::BindGroup,
    write_group: wgpu::BindGroup,
    finish_group: wgpu::BindGroup,
    drained_group: wgpu::BindGroup,
    compaction: GpuCompaction,
    /// The drained flags and their scan.
    drain_compaction: GpuCompaction,
    /// `GpuDrainSet`.
    drains_buffer: wgpu::Buffer,
    drains: Vec<FluidDrain>,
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
        let capacity = (particles_in.size() / ctx.precision().particle_bytes()) as u32;
        let drain_compaction = GpuCompaction::new(ctx, "drain", capacity, state)?;
        let drains_buffer = ctx.uniform("sph:buffer:drains", &GpuDrainSet::new(&[]));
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
            ("drains", &drains_buffer),
            ("drain_rank", &drain_compaction.slots),
            ("drain_total", drain_compaction.total()),
        ];
        let mark_group = pipes.split_mark.bind(ctx, 0, &buffers)?;
        let write_group = pipes.split_write.bind(ctx, 0, &buffers)?;
        let finish_group = pipes.split_finish.bind(ctx, 0, &buffers)?;
        let drained_group = pipes.split_drained.bind(ctx, 0, &buffers)?;
        let (mark, write, finish) = (pipes.split_mark.pipeline().clone(), pipes.split_write.pipeline().clone(), pipes.split_finish.pipeline().clone());
        let drained = pipes.split_drained.pipeline().clone();
        Ok(Self { mark, write, finish, drained, mark_group, write_group, finish_group, drained_group, compaction, drain_compaction, drains_buffer, drains: Vec::new() })
    }

    /// Replaces the drains for the following steps (validated by the caller; at most
    /// [`MAX_DRAINS`]: one buffer write).
    pub fn set_drains(&mut self, ctx: &GpuContext, drains: &[FluidDrain]) {
        ctx.queue.write_buffer(&self.drains_buffer, 0, bytemuck::bytes_of(&GpuDrainSet::new(drains)));
        self.drains = drains[..drains.len().min(MAX_DRAINS)].to_vec();
    }

    /// The drains in use.
    pub fn drains(&self) -> &[FluidDrain] {
        &self.drains
    }

    /// Records the split.
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:split-mark", &self.mark, &self.mark_group, Some(&dispatch.args));
        self.compaction.encode_scan(encoder);
        if !self.drains.is_empty() {
            self.drain_compaction.encode_scan(encoder);
        }
        GpuContext::pass(encoder, "sph:pass:split-write", &self.write, &self.write_group, Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:split-finish", &self.finish, &self.finish_group, None);
        // Always: it also clears the last step's drained count once the drains are gone.
        GpuContext::pass(encoder, "sph:pass:split-drained", &self.drained, &self.drained_group, None);
    }
}
