//! The neighbour grid on the GPU (`shaders/grid.wgsl`): the twin of
//! [`crate::reference::neighbors`]. Levels by `h` and their cells ([`crate::neighbours`]) are
//! computed on the GPU from the `h_min` that step control ([`super::step`]) reduced, so nothing is
//! read back; the table of buckets is sized by the capacity, not by the domain.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::pipelines::SphPipelines;
use super::scan::{GpuScan, ScanBindings, ScanLength};
use crate::neighbours::{NeighbourLevel, MAX_LEVELS};

/// Mirror of the WGSL `GridBounds`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GpuGridBounds {
    table: u32,
    _pad: [u32; 3],
}

/// Index of the neighbour table's size in the step state (WGSL `STATE_CELLS`).
pub(crate) const STATE_CELLS: u32 = 9;

/// Bind groups and buffers of the neighbour grid (its kernels are `SphPipelines::grid`).
pub struct GpuGrid {
    pipes: Arc<SphPipelines>,
    /// `grid.wgsl` group 0, shared by its kernels (each takes the bindings it uses).
    setup_levels: wgpu::BindGroup,
    reduce_levels: wgpu::BindGroup,
    setup: wgpu::BindGroup,
    count: wgpu::BindGroup,
    scatter: wgpu::BindGroup,
    sort: [wgpu::BindGroup; 2],
    cell_args_groups: [wgpu::BindGroup; 2],
    cell_args: wgpu::Buffer,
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
    /// power of two: [`crate::neighbours::table_size`] of the capacity).
    pub fn new(ctx: &GpuContext, params: &wgpu::Buffer, state: &wgpu::Buffer, particles: &wgpu::Buffer, capacity: u32, table: u32) -> Result<Self, String> {
        if !table.is_power_of_two() {
            return Err(format!("the neighbour table needs a power-of-two size, not {table}"));
        }
        let pipes = ctx.pipelines().map_err(|e| e.to_string())?;
        let k = &pipes.grid;
        let bounds = ctx.uniform("sph:buffer:grid-bounds", &GpuGridBounds { table, _pad: [0; 3] });
        let levels = ctx.storage("sph:buffer:neighbour-levels", (MAX_LEVELS * std::mem::size_of::<NeighbourLevel>()) as u64, wgpu::BufferUsages::empty());
        let cell_bytes = table as u64 * 4;
        let cell_offsets = ctx.storage("sph:buffer:cell-offsets", cell_bytes, wgpu::BufferUsages::empty());
        let per_particle = capacity as u64 * 4;
        let particle_cell = ctx.storage("sph:buffer:particle-cell", per_particle, wgpu::BufferUsages::empty());
        let particle_rank = ctx.storage("sph:buffer:particle-cell-rank", per_particle, wgpu::BufferUsages::empty());
        let cell_sorted = ctx.storage("sph:buffer:cell-sorted", per_particle, wgpu::BufferUsages::empty());
        let cell_args = ctx.storage("sph:buffer:cell-args", 12, wgpu::BufferUsages::INDIRECT);
        // grid.wgsl's names; the scatter (bin_scatter.wgsl) names the same buffers as the binning
        // does; the per-bucket sort binds the offsets and the sorted indices in group 1.
        let buffers = [
            ("params", params),
            ("bounds", &bounds),
            ("particles", particles),
            ("state", state),
            ("live", state),
            ("cell_counts", &cell_offsets),
            ("voxel_offsets", &cell_offsets),
            ("sort_offsets", &cell_offsets),
            ("particle_cell", &particle_cell),
            ("particle_voxel", &particle_cell),
            ("particle_rank", &particle_rank),
            ("sorted", &cell_sorted),
            ("sort_indices", &cell_sorted),
            ("level_words", &levels),
            ("cell_args", &cell_args),
        ];
        let scan = GpuScan::new(ctx, "cells", table, ScanLength::Dynamic(STATE_CELLS))?;
        let scan_bindings = scan.bind(ctx, &cell_offsets, Some(state))?;
        Ok(Self {
            setup_levels: k.setup_levels.bind(ctx, 0, &buffers)?,
            reduce_levels: k.reduce_levels.bind(ctx, 0, &buffers)?,
            setup: k.setup_grid.bind(ctx, 0, &buffers)?,
            count: k.count_cells.bind(ctx, 0, &buffers)?,
            scatter: pipes.scatter.bind(ctx, 0, &buffers)?,
            sort: [k.sort_cells.bind(ctx, 0, &buffers)?, k.sort_cells.bind(ctx, 1, &buffers)?],
            cell_args_groups: [k.write_cell_args.bind(ctx, 0, &buffers)?, k.write_cell_args.bind(ctx, 1, &buffers)?],
            pipes: pipes.clone(),
            cell_args,
            scan,
            scan_bindings,
            cell_offsets,
            cell_sorted,
            levels,
            cell_bytes,
        })
    }

    /// Builds the grid for the current positions and `h` (after step control reduced `h_min`).
    pub fn encode_build(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        let k = &self.pipes.grid;
        k.setup_levels.pass(encoder, "sph:pass:grid-setup-levels", &[&self.setup_levels], None);
        k.reduce_levels.pass(encoder, "sph:pass:grid-reduce-levels", &[&self.reduce_levels], Some(&dispatch.args));
        k.setup_grid.pass(encoder, "sph:pass:grid-setup", &[&self.setup], None);
        encoder.clear_buffer(&self.cell_offsets, 0, Some(self.cell_bytes));
        k.count_cells.pass(encoder, "sph:pass:grid-count", &[&self.count], Some(&dispatch.args));
        self.scan.encode(encoder, &self.scan_bindings);
        self.pipes.scatter.pass(encoder, "sph:pass:grid-scatter", &[&self.scatter], Some(&dispatch.args));
        k.write_cell_args.pass(encoder, "sph:pass:cell-args", &[&self.cell_args_groups[0], &self.cell_args_groups[1]], None);
        k.sort_cells.pass(encoder, "sph:pass:sort-cells", &[&self.sort[0], &self.sort[1]], Some(&self.cell_args));
    }
}
