//! Pass 5, the **surface list** (`shaders/surface.wgsl`): the surface particles compacted in index
//! order into the render buffer, `vec4(position, h)` each, for the metaball renderer (paper section
//! 6: only surface particles are rendered). The CPU twin is
//! [`ReferenceSolver::surface_indices`](crate::reference::ReferenceSolver::surface_indices).

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::compact::GpuCompaction;

/// Pipelines and buffers of the surface list.
pub struct GpuSurface {
    mark: wgpu::ComputePipeline,
    write: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    groups: [wgpu::BindGroup; 3],
    compaction: GpuCompaction,
    /// The render buffer: `vec4(position, h)` per surface particle; the count is the step state's
    /// `surface` word. The caller's buffer (the engine's particle buffer B, dead from the split to
    /// the next merge).
    pub list: wgpu::Buffer,
}

impl GpuSurface {
    /// The surface list of `particles`, written into `list` (16 bytes per particle of
    /// `compaction`'s capacity; not `particles`). `compaction` may be shared with passes that do
    /// not run at the same time.
    pub fn new(ctx: &GpuContext, state: &wgpu::Buffer, particles: &wgpu::Buffer, list: &wgpu::Buffer, compaction: GpuCompaction) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let needed = compaction.slots.size() * 4;
        if list.size() < needed {
            return Err(GpuSimError::BufferTooSmall { what: "surface list", bytes: list.size(), needed });
        }
        let list = list.clone();
        let buffers = [("state", state), ("particles", particles), ("surface_rank", &compaction.slots), ("surface", &list), ("surface_total", compaction.total())];
        let groups = [pipes.surface_mark.bind(ctx, 0, &buffers)?, pipes.surface_write.bind(ctx, 0, &buffers)?, pipes.surface_finish.bind(ctx, 0, &buffers)?];
        let (mark, write, finish) = (pipes.surface_mark.pipeline().clone(), pipes.surface_write.pipeline().clone(), pipes.surface_finish.pipeline().clone());
        Ok(Self { mark, write, finish, groups, compaction, list })
    }

    /// Records the pass (after the split, on the step's final particles).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:surface-mark", &self.mark, &self.groups[0], Some(&dispatch.args));
        self.compaction.encode_scan(encoder);
        GpuContext::pass(encoder, "sph:pass:surface-write", &self.write, &self.groups[1], Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:surface-finish", &self.finish, &self.groups[2], None);
    }
}
