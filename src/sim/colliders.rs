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
use crate::collider::{GpuCollider, PosedCollider};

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

/// The collider buffer and what it holds.
pub struct GpuColliders {
    /// `ColliderSet`: the header, then [`MAX_COLLIDERS`] slots.
    pub buffer: wgpu::Buffer,
    specs: Vec<PosedCollider>,
}

impl GpuColliders {
    /// An empty set (count 0).
    pub fn new(ctx: &GpuContext) -> Self {
        let bytes = std::mem::size_of::<GpuColliderHeader>() + MAX_COLLIDERS * std::mem::size_of::<GpuCollider>();
        Self { buffer: ctx.storage("sph:buffer:colliders", bytes as u64, wgpu::BufferUsages::empty()), specs: Vec::new() }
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
}
