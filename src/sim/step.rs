//! **Step control** on the GPU (`shaders/step.wgsl`): the reductions of `h` and `v` over the live
//! particles, the time step (CFL), the step's counters and the simulated time, all words of the
//! step state. The twin is [`ReferenceSolver::time_step`](crate::reference::ReferenceSolver::time_step)
//! with [`kernel::cfl_time_step`](crate::kernel::cfl_time_step). Kept apart from the neighbour
//! grid ([`super::grid`]), which only reads the reduced `h_min`, so that another pressure solver
//! can bring its own time step and counters.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::pipelines::SphPipelines;

/// Mirror of the WGSL `StepBounds`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GpuStepBounds {
    bin_table: u32,
    _pad: [u32; 3],
}

/// Bind groups of step control (its kernels are `SphPipelines::step`).
pub struct GpuStepControl {
    pipes: Arc<SphPipelines>,
    /// One bind group of `step.wgsl`'s bindings; each kernel takes what it uses.
    groups: StepGroups,
}

struct StepGroups {
    reset: wgpu::BindGroup,
    reduce: wgpu::BindGroup,
    choose_dt: wgpu::BindGroup,
    step_start: wgpu::BindGroup,
    count_merges: wgpu::BindGroup,
    finish_step: wgpu::BindGroup,
    bin_table: wgpu::BindGroup,
}

impl GpuStepControl {
    /// Step control over `particles` and the step `state`; `bin_table` is the binning table's
    /// room (a power of two), whose size in use this pass sets each step for the live count.
    pub fn new(ctx: &GpuContext, params: &wgpu::Buffer, state: &wgpu::Buffer, particles: &wgpu::Buffer, bin_table: u32) -> Result<Self, GpuSimError> {
        if !bin_table.is_power_of_two() {
            return Err(GpuSimError::TableSize { what: "binning", size: bin_table });
        }
        let pipes = ctx.pipelines()?;
        let k = &pipes.step;
        let bounds = ctx.uniform("sph:buffer:step-bounds", &GpuStepBounds { bin_table, _pad: [0; 3] });
        let buffers = [("params", params), ("bounds", &bounds), ("particles", particles), ("state", state)];
        let groups = StepGroups {
            reset: k.reset_reductions.bind(ctx, 0, &buffers)?,
            reduce: k.reduce_h.bind(ctx, 0, &buffers)?,
            choose_dt: k.choose_dt.bind(ctx, 0, &buffers)?,
            step_start: k.mark_step_start.bind(ctx, 0, &buffers)?,
            count_merges: k.count_merges.bind(ctx, 0, &buffers)?,
            finish_step: k.finish_step.bind(ctx, 0, &buffers)?,
            bin_table: k.setup_bin_table.bind(ctx, 0, &buffers)?,
        };
        Ok(Self { pipes: pipes.clone(), groups })
    }

    /// Remembers the live count before the merge pass.
    pub fn encode_step_start(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pipes.step.mark_step_start.pass(encoder, "sph:pass:step-start", &[&self.groups.step_start], None);
    }

    /// Sets the binning table in use for the live count (before the bin pass).
    pub fn encode_bin_table(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pipes.step.setup_bin_table.pass(encoder, "sph:pass:bin-table", &[&self.groups.bin_table], None);
    }

    /// Counts the particles the merge pass removed.
    pub fn encode_count_merges(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pipes.step.count_merges.pass(encoder, "sph:pass:count-merges", &[&self.groups.count_merges], None);
    }

    /// Reduces `h_max`, `h_min` and `v_max` over the live particles.
    pub fn encode_reduce(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        let k = &self.pipes.step;
        k.reset_reductions.pass(encoder, "sph:pass:reset-reductions", &[&self.groups.reset], None);
        k.reduce_h.pass(encoder, "sph:pass:reduce-h", &[&self.groups.reduce], Some(&dispatch.args));
    }

    /// Chooses the time step from the reductions (after [`GpuStepControl::encode_reduce`]).
    pub fn encode_choose_dt(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pipes.step.choose_dt.pass(encoder, "sph:pass:choose-dt", &[&self.groups.choose_dt], None);
    }

    /// Counts the step and adds its time step to the simulated time.
    pub fn encode_finish_step(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pipes.step.finish_step.pass(encoder, "sph:pass:finish-step", &[&self.groups.finish_step], None);
    }
}
