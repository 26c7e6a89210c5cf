//! The neighbour grid on the GPU (`shaders/grid.wgsl`): the twin of
//! [`crate::reference::neighbors`], plus the reductions and the time step that need the same
//! pass structure. Levels by `h` and their cells ([`crate::neighbours`]) are computed on the GPU
//! from the reduced `h`, so nothing is read back; the table of buckets is sized by the capacity,
//! not by the domain.

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::scan::{GpuScan, ScanBindings, ScanLength};
use super::shader::with_common;
use crate::neighbours::{NeighbourLevel, MAX_LEVELS};

/// Mirror of the WGSL `GridBounds`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GpuGridBounds {
    table: u32,
    bin_table: u32,
    _pad: [u32; 2],
}

/// Index of the neighbour table's size in the step state (WGSL `STATE_CELLS`).
pub(crate) const STATE_CELLS: u32 = 9;

/// Pipelines and buffers of the neighbour grid.
pub struct GpuGrid {
    reset: wgpu::ComputePipeline,
    step_start: wgpu::ComputePipeline,
    count_merges: wgpu::ComputePipeline,
    reduce: wgpu::ComputePipeline,
    choose_dt: wgpu::ComputePipeline,
    setup_bin_table: wgpu::ComputePipeline,
    bin_table_group: wgpu::BindGroup,
    setup_levels: wgpu::ComputePipeline,
    reduce_levels: wgpu::ComputePipeline,
    setup: wgpu::ComputePipeline,
    count: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
    sort: wgpu::ComputePipeline,
    sort_groups: [wgpu::BindGroup; 2],
    cell_args_pipeline: wgpu::ComputePipeline,
    cell_args_groups: [wgpu::BindGroup; 2],
    cell_args: wgpu::Buffer,
    groups: [wgpu::BindGroup; 7],
    counters: [wgpu::BindGroup; 3],
    finish_step: wgpu::ComputePipeline,
    scatter_group: wgpu::BindGroup,
    scan: GpuScan,
    scan_bindings: ScanBindings,
    /// Per-cell counts, scanned into offsets.
    pub cell_offsets: wgpu::Buffer,
    /// Particle indices grouped by bucket.
    pub cell_sorted: wgpu::Buffer,
    /// The levels of the current build (`NeighbourLevel` x `MAX_LEVELS`).
    pub levels: wgpu::Buffer,
    cell_bytes: u64,
}

impl GpuGrid {
    /// A grid over `particles` (at most `capacity`) with room for a table of `table` buckets (a
    /// power of two: [`crate::neighbours::table_size`] of the capacity); `bin_table` is the
    /// binning table's room, whose size in use this pass also sets each step.
    pub fn new(
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles: &wgpu::Buffer,
        capacity: u32,
        table: u32,
        bin_table: u32,
    ) -> Result<Self, String> {
        let source = with_common(include_str!("../../shaders/grid.wgsl"));
        let pipeline = |entry: &str| ctx.compute_pipeline(&format!("sph:pipeline:grid-{entry}"), &source, entry);
        let (reset, reduce, choose_dt, setup, count) =
            (pipeline("reset_reductions")?, pipeline("reduce_h")?, pipeline("choose_dt")?, pipeline("setup_grid")?, pipeline("count_cells")?);
        let (step_start, count_merges) = (pipeline("mark_step_start")?, pipeline("count_merges")?);
        let scatter = ctx.compute_pipeline("sph:pipeline:grid-scatter", &with_common(include_str!("../../shaders/bin_scatter.wgsl")), "scatter")?;
        let (setup_levels, reduce_levels) = (pipeline("setup_levels")?, pipeline("reduce_levels")?);
        if !table.is_power_of_two() || !bin_table.is_power_of_two() {
            return Err(format!("the neighbour and binning tables need power-of-two sizes, not {table} and {bin_table}"));
        }
        let setup_bin_table = pipeline("setup_bin_table")?;
        let bounds = ctx.uniform("sph:buffer:grid-bounds", &GpuGridBounds { table, bin_table, _pad: [0; 2] });
        let levels = ctx.storage("sph:buffer:neighbour-levels", (MAX_LEVELS * std::mem::size_of::<NeighbourLevel>()) as u64, wgpu::BufferUsages::empty());
        let cell_bytes = table as u64 * 4;
        let cell_offsets = ctx.storage("sph:buffer:cell-offsets", cell_bytes, wgpu::BufferUsages::empty());
        let per_particle = capacity as u64 * 4;
        let particle_cell = ctx.storage("sph:buffer:particle-cell", per_particle, wgpu::BufferUsages::empty());
        let particle_rank = ctx.storage("sph:buffer:particle-cell-rank", per_particle, wgpu::BufferUsages::empty());
        let cell_sorted = ctx.storage("sph:buffer:cell-sorted", per_particle, wgpu::BufferUsages::empty());
        let group = |p: &wgpu::ComputePipeline, entries: &[(u32, &wgpu::Buffer)]| ctx.bind_group("sph:bind-group:grid", &p.get_bind_group_layout(0), entries);
        let finish_step = pipeline("finish_step")?;
        let counters = [group(&step_start, &[(3, state)]), group(&count_merges, &[(3, state)]), group(&finish_step, &[(3, state)])];
        let groups = [
            group(&reset, &[(3, state)]),
            group(&reduce, &[(2, particles), (3, state)]),
            group(&choose_dt, &[(0, params), (3, state)]),
            group(&setup, &[(0, params), (1, &bounds), (3, state), (7, &levels)]),
            group(&count, &[(0, params), (2, particles), (3, state), (4, &cell_offsets), (5, &particle_cell), (6, &particle_rank), (7, &levels)]),
            group(&setup_levels, &[(3, state), (7, &levels)]),
            group(&reduce_levels, &[(2, particles), (3, state), (7, &levels)]),
        ];
        let scatter_group = group(&scatter, &[(0, state), (1, &cell_offsets), (2, &particle_cell), (3, &particle_rank), (4, &cell_sorted)]);
        let sort = pipeline("sort_cells")?;
        let cell_args_pipeline = pipeline("write_cell_args")?;
        let cell_args = ctx.storage("sph:buffer:cell-args", 12, wgpu::BufferUsages::INDIRECT);
        let sort_groups = [
            ctx.bind_group("sph:bind-group:sort-cells", &sort.get_bind_group_layout(0), &[(3, state)]),
            ctx.bind_group("sph:bind-group:sort-cells-data", &sort.get_bind_group_layout(1), &[(0, &cell_offsets), (1, &cell_sorted)]),
        ];
        let cell_args_groups = [
            ctx.bind_group("sph:bind-group:cell-args", &cell_args_pipeline.get_bind_group_layout(0), &[(3, state)]),
            ctx.bind_group("sph:bind-group:cell-args-out", &cell_args_pipeline.get_bind_group_layout(1), &[(2, &cell_args)]),
        ];
        let bin_table_group = group(&setup_bin_table, &[(1, &bounds), (3, state)]);
        let scan = GpuScan::new(ctx, "cells", table, ScanLength::Dynamic(STATE_CELLS))?;
        let scan_bindings = scan.bind(ctx, &cell_offsets, Some(state));
        Ok(Self { setup_bin_table, bin_table_group, finish_step, sort, sort_groups, cell_args_pipeline, cell_args_groups, cell_args, reset, step_start, count_merges, counters, reduce, choose_dt, setup_levels, reduce_levels, setup, count, scatter, groups, scatter_group, scan, scan_bindings, cell_offsets, cell_sorted, levels, cell_bytes })
    }

    /// Sets the binning table in use for the live count (before the bin pass).
    pub fn encode_bin_table(&self, encoder: &mut wgpu::CommandEncoder) {
        GpuContext::pass(encoder, "sph:pass:bin-table", &self.setup_bin_table, &self.bin_table_group, None);
    }

    /// Remembers the live count before the merge pass.
    pub fn encode_step_start(&self, encoder: &mut wgpu::CommandEncoder) {
        GpuContext::pass(encoder, "sph:pass:step-start", &self.step_start, &self.counters[0], None);
    }

    /// Counts the step and adds its time step to the simulated time.
    pub fn encode_finish_step(&self, encoder: &mut wgpu::CommandEncoder) {
        GpuContext::pass(encoder, "sph:pass:finish-step", &self.finish_step, &self.counters[2], None);
    }

    /// Counts the particles the merge pass removed.
    pub fn encode_count_merges(&self, encoder: &mut wgpu::CommandEncoder) {
        GpuContext::pass(encoder, "sph:pass:count-merges", &self.count_merges, &self.counters[1], None);
    }

    /// Reduces `h_max`, `h_min` and `v_max` over the live particles.
    pub fn encode_reduce(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:reset-reductions", &self.reset, &self.groups[0], None);
        GpuContext::pass(encoder, "sph:pass:reduce-h", &self.reduce, &self.groups[1], Some(&dispatch.args));
    }

    /// Chooses the time step from the reductions (after [`GpuGrid::encode_reduce`]).
    pub fn encode_choose_dt(&self, encoder: &mut wgpu::CommandEncoder) {
        GpuContext::pass(encoder, "sph:pass:choose-dt", &self.choose_dt, &self.groups[2], None);
    }

    /// Builds the grid for the current positions and `h` (after [`GpuGrid::encode_reduce`]).
    pub fn encode_build(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        GpuContext::pass(encoder, "sph:pass:grid-setup-levels", &self.setup_levels, &self.groups[5], None);
        GpuContext::pass(encoder, "sph:pass:grid-reduce-levels", &self.reduce_levels, &self.groups[6], Some(&dispatch.args));
        GpuContext::pass(encoder, "sph:pass:grid-setup", &self.setup, &self.groups[3], None);
        encoder.clear_buffer(&self.cell_offsets, 0, Some(self.cell_bytes));
        GpuContext::pass(encoder, "sph:pass:grid-count", &self.count, &self.groups[4], Some(&dispatch.args));
        self.scan.encode(encoder, &self.scan_bindings);
        GpuContext::pass(encoder, "sph:pass:grid-scatter", &self.scatter, &self.scatter_group, Some(&dispatch.args));
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("sph:pass:cell-args"), timestamp_writes: None });
            pass.set_pipeline(&self.cell_args_pipeline);
            pass.set_bind_group(0, &self.cell_args_groups[0], &[]);
            pass.set_bind_group(1, &self.cell_args_groups[1], &[]);
            super::context::count_dispatch();
            pass.dispatch_workgroups(1, 1, 1);
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("sph:pass:sort-cells"), timestamp_writes: None });
        pass.set_pipeline(&self.sort);
        pass.set_bind_group(0, &self.sort_groups[0], &[]);
        pass.set_bind_group(1, &self.sort_groups[1], &[]);
        super::context::count_dispatch();
        pass.dispatch_workgroups_indirect(&self.cell_args, 0);
    }
}
