//! Pass 5, the **surface list** (`shaders/surface.wgsl`): the surface particles compacted in index
//! order into the render buffer, `vec4(position, h)` each, for the metaball renderer (paper section
//! 6: only surface particles are rendered). The CPU twin is
//! [`ReferenceSolver::surface_indices`](crate::reference::ReferenceSolver::surface_indices).

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::scan::{GpuScan, ScanBindings, ScanLength};
use super::shader::with_common;

/// Pipelines and buffers of the surface list.
pub struct GpuSurface {
    mark: wgpu::ComputePipeline,
    write: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    groups: [wgpu::BindGroup; 3],
    scan: GpuScan,
    scan_bindings: ScanBindings,
    /// The render buffer: `vec4(position, h)` per surface particle; the count is the step state's
    /// `surface` word.
    pub list: wgpu::Buffer,
}

impl GpuSurface {
    /// The surface list of `particles`.
    pub fn new(ctx: &GpuContext, state: &wgpu::Buffer, particles: &wgpu::Buffer, capacity: u32) -> Result<Self, String> {
        let source = with_common(include_str!("../../shaders/surface.wgsl"));
        let mark = ctx.compute_pipeline("sph:pipeline:surface-mark", &source, "mark_surface")?;
        let write = ctx.compute_pipeline("sph:pipeline:surface-write", &source, "write_surface")?;
        let finish = ctx.compute_pipeline("sph:pipeline:surface-finish", &source, "finish_surface")?;
        let rank = ctx.storage("sph:buffer:surface-rank", capacity as u64 * 4, wgpu::BufferUsages::empty());
        let list = ctx.storage("sph:buffer:surface-list", capacity as u64 * 16, wgpu::BufferUsages::empty());
        let scan = GpuScan::new(ctx, "surface", capacity, ScanLength::Dynamic(0))?;
        let scan_bindings = scan.bind(ctx, &rank, Some(state));
        let groups = [
            ctx.bind_group("sph:bind-group:surface-mark", &mark.get_bind_group_layout(0), &[(0, state), (1, particles), (2, &rank)]),
            ctx.bind_group("sph:bind-group:surface-write", &write.get_bind_group_layout(0), &[(0, state), (1, particles), (2, &rank), (3, &list)]),
            ctx.bind_group("sph:bind-group:surface-finish", &finish.get_bind_group_layout(0), &[(0, state), (4, scan.total_buffer())]),
        ];
        Ok(Self { mark, write, finish, groups, scan, scan_bindings, list })
    }

    /// Records the pass (after the split, on the step's final particles).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:surface-mark", &self.mark, &self.groups[0], Some(&dispatch.args));
        self.scan.encode(encoder, &self.scan_bindings);
        GpuContext::pass(encoder, "sph:pass:surface-write", &self.write, &self.groups[1], Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:surface-finish", &self.finish, &self.groups[2], None);
    }
}
