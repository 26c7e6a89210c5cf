//! The colliders of the GPU step (`ColliderSet` in `shaders/collider.wgsl`): one storage buffer,
//! a 16-byte header with the count and up to [`MAX_COLLIDERS`] [`GpuCollider`]s, rewritten
//! whenever the colliders change or move (a `write_buffer`, no pass rebuilt). The DFSPH gather and
//! solves (`dfsph.wgsl`), the contacts of `dfsph_finish` and the split's children read it, as the
//! CPU reference's [`crate::reference::dfsph::step_with_colliders`] and
//! [`crate::reference::split::split`] read a `&[PosedCollider]`.
//!
//! Every pass loops over all colliders per particle: cheap for the few solids of a scene (a
//! distance is a handful of flops next to the ~75 neighbours a particle visits), not for a level
//! of thousands (that needs them binned like the particles; not built).

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use crate::collider::{ColliderForce, GpuCollider, PosedCollider, FORCE_SCALE};

/// The most colliders one simulation holds (`GpuSimError::TooManyColliders` beyond).
pub const MAX_COLLIDERS: usize = 64;

/// The header of `ColliderSet` (WGSL): the live count, padded to 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuColliderHeader {
    /// Colliders in use.
    pub count: u32,
    /// Padding to the items' alignment.
    pub pad: [u32; 3],
}

/// 32-bit words of one collider's force sums: force and torque, each component a 64-bit
/// fixed-point sum ([`FORCE_SCALE`] per N or N m) in two words, low first.
pub const FORCE_WORDS: usize = 12;

/// The collider buffer and what it holds.
pub struct GpuColliders {
    /// `ColliderSet`: the header, then [`MAX_COLLIDERS`] slots.
    pub buffer: wgpu::Buffer,
    /// The fluid's force and torque on each collider over the last step ([`FORCE_WORDS`] words
    /// per collider, cleared as a step begins, summed by `dfsph_predict` and `dfsph_finish`).
    pub forces: wgpu::Buffer,
    specs: Vec<PosedCollider>,
}

impl GpuColliders {
    /// An empty set (count 0).
    pub fn new(ctx: &GpuContext) -> Self {
        let bytes = std::mem::size_of::<GpuColliderHeader>() + MAX_COLLIDERS * std::mem::size_of::<GpuCollider>();
        Self {
            buffer: ctx.storage("sph:buffer:colliders", bytes as u64, wgpu::BufferUsages::empty()),
            forces: ctx.storage("sph:buffer:collider-forces", (MAX_COLLIDERS * FORCE_WORDS * 4) as u64, wgpu::BufferUsages::empty()),
            specs: Vec::new(),
        }
    }

    /// Replaces the colliders for the following steps. Each is validated
    /// ([`PosedCollider::validate`]); on an error nothing changes.
    pub fn set(&mut self, ctx: &GpuContext, colliders: &[PosedCollider]) -> Result<(), GpuSimError> {
        if colliders.len() > MAX_COLLIDERS {
            return Err(GpuSimError::TooManyColliders { colliders: colliders.len(), max: MAX_COLLIDERS });
        }
        for (index, c) in colliders.iter().enumerate() {
            c.validate().map_err(|error| GpuSimError::Collider { index, error })?;
        }
        let header = GpuColliderHeader { count: colliders.len() as u32, pad: [0; 3] };
        let items: Vec<GpuCollider> = colliders.iter().map(GpuCollider::from).collect();
        let mut bytes = bytemuck::bytes_of(&header).to_vec();
        bytes.extend_from_slice(bytemuck::cast_slice(&items));
        ctx.queue.write_buffer(&self.buffer, 0, &bytes);
        self.specs = colliders.to_vec();
        Ok(())
    }

    /// The colliders the steps use.
    pub fn colliders(&self) -> &[PosedCollider] {
        &self.specs
    }

    /// Reads the last step's forces back (blocking: tests and tools; the plugin maps a copy
    /// asynchronously).
    pub fn read_forces(&self, ctx: &GpuContext) -> Vec<ColliderForce> {
        if self.specs.is_empty() {
            return Vec::new();
        }
        decode_forces(&ctx.read_back::<u32>(&self.forces, self.specs.len() * FORCE_WORDS))
    }
}

/// The forces in `words` ([`FORCE_WORDS`] per collider, as the GPU sums them).
pub fn decode_forces(words: &[u32]) -> Vec<ColliderForce> {
    let value = |k: usize| (((words[2 * k + 1] as u64) << 32 | words[2 * k] as u64) as i64) as f64 / FORCE_SCALE as f64;
    words
        .chunks_exact(FORCE_WORDS)
        .enumerate()
        .map(|(c, _)| {
            let v = |j: usize| value(c * FORCE_WORDS / 2 + j) as f32;
            ColliderForce { force: bevy::math::Vec3::new(v(0), v(1), v(2)), torque: bevy::math::Vec3::new(v(3), v(4), v(5)) }
        })
        .collect()
}
