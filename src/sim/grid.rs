//! The neighbour grid on the GPU (`shaders/grid.wgsl`): the twin of
//! [`crate::reference::neighbors`]. Levels by `h` and their cells ([`crate::neighbours`]) are
//! computed on the GPU from the `h_min` that step control ([`super::step`]) reduced, so nothing is
//! read back; the table of buckets is sized by the capacity, not by the domain.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::error::GpuSimError;
use super::dispatch::ParticleDispatch;
use super::pipelines::SphPipelines;
use super::sort::GpuCountingSort;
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
    setup_levels: wgpu::BindGroup,
    reduce_levels: wgpu::BindGroup,
    setup: wgpu::BindGroup,
    count: wgpu::BindGroup,
    order: [wgpu::BindGroup; 2],
    /// The counting sort by bucket of the neighbour table: `sort.offsets` are the buckets'
    /// offsets into `sort.sorted`, the particle indices bucket by bucket.
    pub sort: GpuCountingSort,
    /// The levels of the current build (`NeighbourLevel` x `MAX_LEVELS`).
    pub levels: wgpu::Buffer,
    /// Position and `h` (`vec4<f32>`) of the particle in each slot of `sort.sorted`, written by
    /// `sort_cells`: the gathers test a slot on them in slot order, without the index. The
    /// caller's buffer (the engine's particle buffer A, dead from the merge to the split).
    pub cell_probes: wgpu::Buffer,
}

impl GpuGrid {
    /// A grid over `particles` whose table is sorted by `sort` (its table in use read from
    /// `state[STATE_CELLS]`; room: [`crate::neighbours::neighbour_table_size`] of the capacity).
    /// The probes (16 bytes per slot) go to `probes`, which must not be `particles` and is
    /// overwritten by every build.
    pub fn new(ctx: &GpuContext, params: &wgpu::Buffer, state: &wgpu::Buffer, particles: &wgpu::Buffer, probes: &wgpu::Buffer, sort: GpuCountingSort) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let k = &pipes.grid;
        let table = sort.table();
        let bounds = ctx.uniform("sph:buffer:grid-bounds", &GpuGridBounds { table, _pad: [0; 3] });
        let levels = ctx.storage("sph:buffer:neighbour-levels", (MAX_LEVELS * std::mem::size_of::<NeighbourLevel>()) as u64, wgpu::BufferUsages::empty());
        // One probe per slot of the sorted indices (one per particle of capacity).
        let needed = sort.sorted.size() / 4 * 16;
        if probes.size() < needed {
            return Err(GpuSimError::BufferTooSmall { what: "neighbour probes", bytes: probes.size(), needed });
        }
        let cell_probes = probes.clone();
        // grid.wgsl's names: it counts into the sort's offsets; `sort_cells` orders each bucket
        // by index (group 1: the offsets and the sorted indices).
        let buffers = [
            ("params", params),
            ("bounds", &bounds),
            ("particles", particles),
            ("state", state),
            ("cell_counts", &sort.offsets),
            ("sort_offsets", &sort.offsets),
            ("particle_cell", &sort.bucket),
            ("particle_rank", &sort.rank),
            ("sort_indices", &sort.sorted),
            ("level_words", &levels),
            ("cell_probes", &cell_probes),
        ];
        Ok(Self {
            setup_levels: k.setup_levels.bind(ctx, 0, &buffers)?,
            reduce_levels: k.reduce_levels.bind(ctx, 0, &buffers)?,
            setup: k.setup_grid.bind(ctx, 0, &buffers)?,
            count: k.count_cells.bind(ctx, 0, &buffers)?,
            order: [k.sort_cells.bind(ctx, 0, &buffers)?, k.sort_cells.bind(ctx, 1, &buffers)?],
            pipes: pipes.clone(),
            sort,
            levels,
            cell_probes,
        })
    }

    /// Builds the grid for the current positions and `h` (after step control reduced `h_min`).
    pub fn encode_build(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        let k = &self.pipes.grid;
        k.setup_levels.pass(encoder, "sph:pass:grid-setup-levels", &[&self.setup_levels], None);
        k.reduce_levels.pass(encoder, "sph:pass:grid-reduce-levels", &[&self.reduce_levels], Some(&dispatch.args));
        // Sets the table in use (STATE_CELLS) the sort then works over.
        k.setup_grid.pass(encoder, "sph:pass:grid-setup", &[&self.setup], None);
        self.sort.encode_clear(encoder);
        k.count_cells.pass(encoder, "sph:pass:grid-count", &[&self.count], Some(&dispatch.args));
        self.sort.encode_scatter(encoder, dispatch);
        self.sort.encode_order(encoder, &k.sort_cells, &[&self.order[0], &self.order[1]]);
    }
}
