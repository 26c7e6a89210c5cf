//! **The compaction block** that the passes which keep or add particles share: the merge (run
//! heads), the split (particles that split, each taking three more slots) and the surface list.
//! The pass's mark kernel writes a 0/1 (or count) per live particle into `slots`; the exclusive
//! scan (`scan.wgsl`, over the live count) turns it into each particle's output slot and leaves
//! the total on the GPU ([`GpuCompaction::total`]) for the pass's write and finish kernels. The
//! CPU twins use [`crate::reference::scan::exclusive_scan`] the same way.

use super::context::GpuContext;
use super::error::GpuSimError;
use super::scan::{GpuScan, ScanBindings, ScanLength};

/// Slots and scan of one compaction over up to `capacity` particles (clones share the buffers).
#[derive(Clone)]
pub struct GpuCompaction {
    scan: GpuScan,
    bindings: ScanBindings,
    /// One word per particle: the mark, scanned in place into slots.
    pub slots: wgpu::Buffer,
}

impl GpuCompaction {
    /// A compaction of up to `capacity` particles, `state[STATE_LIVE]` of them live; `label` names
    /// its buffers (`sph:buffer:<label>-slots`, ...).
    pub fn new(ctx: &GpuContext, label: &str, capacity: u32, state: &wgpu::Buffer) -> Result<Self, GpuSimError> {
        let slots = ctx.storage(&format!("sph:buffer:{label}-slots"), capacity as u64 * 4, wgpu::BufferUsages::empty());
        let scan = GpuScan::new(ctx, label, capacity, ScanLength::Dynamic(0))?;
        let bindings = scan.bind(ctx, &slots, Some(state))?;
        Ok(Self { scan, bindings, slots })
    }

    /// The buffer whose first word is the total of the marks after [`GpuCompaction::encode_scan`].
    pub fn total(&self) -> &wgpu::Buffer {
        self.scan.total_buffer()
    }

    /// Marks to slots (after the pass's mark kernel, before its write kernel).
    pub fn encode_scan(&self, encoder: &mut wgpu::CommandEncoder) {
        self.scan.encode(encoder, &self.bindings);
    }
}
