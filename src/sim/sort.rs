//! **The counting sort** (`shaders/sort.wgsl`) that every binning of particles into buckets uses:
//! the binning table of the merge ([`super::bin`]) and the neighbour table ([`super::grid`]).
//!
//! ```text
//! write_bucket_args -> clear_buckets -> (the pass's count kernel: bucket and rank per particle)
//!   -> scan (counts -> offsets) -> scatter -> (the pass's order within each bucket)
//! ```
//!
//! Everything runs over the table **in use** (`state[table_word]` buckets, which follows the live
//! count), never over the allocation: the clear and the per-bucket order are dispatched from
//! arguments the GPU writes. The CPU twins sort the same way (`reference::bin::bin`,
//! `reference::neighbors::NeighbourGrid::build`).

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::error::GpuSimError;
use super::pipelines::{Kernel, SphPipelines};
use super::scan::{GpuScan, ScanBindings, ScanLength};

/// Mirror of the WGSL `SortParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GpuSortParams {
    table_word: u32,
    _pad: [u32; 3],
}

/// The buffers and bind groups of one counting sort of up to `capacity` particles into a table.
pub struct GpuCountingSort {
    pipes: Arc<SphPipelines>,
    table: u32,
    /// `sph:pass:<label>-bucket-args`, `-clear`, `-scatter`, `-order` (made once, not per step).
    pass_labels: [String; 4],
    args_group: wgpu::BindGroup,
    clear_group: wgpu::BindGroup,
    scatter_group: wgpu::BindGroup,
    scan: GpuScan,
    scan_bindings: ScanBindings,
    /// Counts per bucket, scanned in place into offsets (the table's room, a power of two).
    pub offsets: wgpu::Buffer,
    /// The bucket of each particle (written by the pass's count kernel).
    pub bucket: wgpu::Buffer,
    /// Each particle's rank within its bucket (written by the pass's count kernel).
    pub rank: wgpu::Buffer,
    /// Particle indices, bucket by bucket.
    pub sorted: wgpu::Buffer,
    /// Indirect arguments: one thread per bucket in use (for the pass's per-bucket order).
    pub bucket_args: wgpu::Buffer,
}

impl GpuCountingSort {
    /// A sort into a table with room for `table` buckets (a power of two), of which
    /// `state[table_word]` are in use, of at most `capacity` particles (`state[STATE_LIVE]`
    /// live). `label` names its buffers (`sph:buffer:<label>-offsets`, ...).
    pub fn new(ctx: &GpuContext, label: &str, table: u32, table_word: u32, capacity: u32, state: &wgpu::Buffer) -> Result<Self, GpuSimError> {
        if !table.is_power_of_two() {
            return Err(GpuSimError::TableSize { what: "counting-sort", size: table });
        }
        let per_particle = capacity as u64 * 4;
        let storage = |what: &str, bytes: u64, extra| ctx.storage(&format!("sph:buffer:{label}-{what}"), bytes, extra);
        let offsets = storage("offsets", table as u64 * 4, wgpu::BufferUsages::empty());
        let bucket = storage("bucket", per_particle, wgpu::BufferUsages::empty());
        let rank = storage("rank", per_particle, wgpu::BufferUsages::empty());
        let sorted = storage("sorted", per_particle, wgpu::BufferUsages::empty());
        let bucket_args = storage("bucket-args", 12, wgpu::BufferUsages::INDIRECT);
        Self::assemble(ctx, label, table, table_word, state, [offsets, bucket, rank, sorted, bucket_args])
    }

    /// Another sort over the same buffers, for a table whose size in use is `state[table_word]`
    /// (at most this one's room): for passes whose sorts are never live at the same time (the
    /// binning's ends with the merge, before the neighbour grid is built), which so share their
    /// per-particle memory.
    pub fn sharing(&self, ctx: &GpuContext, label: &str, table_word: u32, state: &wgpu::Buffer) -> Result<Self, GpuSimError> {
        let buffers = [self.offsets.clone(), self.bucket.clone(), self.rank.clone(), self.sorted.clone(), self.bucket_args.clone()];
        Self::assemble(ctx, label, self.table, table_word, state, buffers)
    }

    /// The room of the table (buckets).
    pub fn table(&self) -> u32 {
        self.table
    }

    fn assemble(ctx: &GpuContext, label: &str, table: u32, table_word: u32, state: &wgpu::Buffer, buffers: [wgpu::Buffer; 5]) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let [offsets, bucket, rank, sorted, bucket_args] = buffers;
        let params = ctx.uniform(&format!("sph:buffer:{label}-sort-params"), &GpuSortParams { table_word, _pad: [0; 3] });
        let buffers = [
            ("sort", &params),
            ("live", state),
            ("bucket_offsets", &offsets),
            ("particle_bucket", &bucket),
            ("particle_rank", &rank),
            ("sorted", &sorted),
            ("bucket_args", &bucket_args),
        ];
        let k = &pipes.sort;
        let scan = GpuScan::new(ctx, label, table, ScanLength::Dynamic(table_word))?;
        let scan_bindings = scan.bind(ctx, &offsets, Some(state))?;
        Ok(Self {
            args_group: k.bucket_args.bind(ctx, 0, &buffers)?,
            clear_group: k.clear.bind(ctx, 0, &buffers)?,
            scatter_group: k.scatter.bind(ctx, 0, &buffers)?,
            pipes: pipes.clone(),
            table,
            pass_labels: ["bucket-args", "clear", "scatter", "order"].map(|what| format!("sph:pass:{label}-{what}")),
            scan,
            scan_bindings,
            offsets,
            bucket,
            rank,
            sorted,
            bucket_args,
        })
    }

    /// Before the pass's count: the per-bucket arguments and zeroed counts for the table in use
    /// (which must be set in the state by then).
    pub fn encode_clear(&self, encoder: &mut wgpu::CommandEncoder) {
        let k = &self.pipes.sort;
        k.bucket_args.pass(encoder, &self.pass_labels[0], &[&self.args_group], None);
        k.clear.pass(encoder, &self.pass_labels[1], &[&self.clear_group], Some(&self.bucket_args));
    }

    /// After the pass's count: counts to offsets, then the indices into their buckets.
    pub fn encode_scatter(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        self.scan.encode(encoder, &self.scan_bindings);
        self.pipes.sort.scatter.pass(encoder, &self.pass_labels[2], &[&self.scatter_group], Some(&dispatch.args));
    }

    /// Records the pass's per-bucket order (`kernel`, one thread per bucket in use).
    pub fn encode_order(&self, encoder: &mut wgpu::CommandEncoder, kernel: &Kernel, groups: &[&wgpu::BindGroup]) {
        kernel.pass(encoder, &self.pass_labels[3], groups, Some(&self.bucket_args));
    }
}
