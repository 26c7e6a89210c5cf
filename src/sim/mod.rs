//! The GPU simulation engine: each pass of the step is a WGSL compute shader under `shaders/`
//! paired with the Rust module that drives it, and each has a CPU twin in [`crate::reference`]
//! that its contract test compares against on a real wgpu device.
//!
//! | pass | WGSL | driver | CPU twin |
//! |---|---|---|---|
//! | exclusive prefix sum | `scan.wgsl` | `sim/scan.rs` | [`crate::reference::scan`] |
//! | dispatch arguments from the live count | `dispatch.wgsl` | `sim/dispatch.rs` | |
//! | counting sort (clear, scatter over the table in use; shared) | `sort.wgsl` | `sim/sort.rs` | |
//! | bin (counting sort by voxel) | `bin.wgsl`, `bin_sort.wgsl` | `sim/bin.rs` | [`crate::reference::bin`] |
//! | merge (runs of a voxel become one, compaction) | `merge.wgsl` | `sim/merge.rs` | [`crate::reference::merge`] |
//! | step control: reductions, time step (CFL), counters, time | `step.wgsl` | `sim/step.rs` | [`crate::reference::ReferenceSolver::time_step`] |
//! | neighbour grid (levels by `h`, hashed table) | `grid.wgsl` | `sim/grid.rs` | [`crate::reference::neighbors`] |
//! | interact: density gather, force gather | `interact.wgsl` | `sim/interact.rs` | [`crate::reference::interact`] |
//! | update: density + Eq 3; integrate, walls, classify | `update.wgsl` | `sim/update.rs` | [`crate::reference::update`] |
//! | split (tetrahedron, prefix-sum slots, capacity) and drains (a second compaction, the removed mass) | `split.wgsl`, `drain.wgsl` | `sim/split.rs` | [`crate::reference::split`] |
//! | colliders (the analytic solids the DFSPH passes and the split read) | `collider.wgsl` | `sim/colliders.rs` | [`crate::collider`] |
//! | DFSPH (under `SphParams::solver = Dfsph`, in place of interact and update): gather, divergence and constant-density solves decided on the GPU | `dfsph.wgsl`, `dfsph_control.wgsl` | [`dfsph`] | [`crate::reference::dfsph`] |
//!
//! | emission (FluidEmitter layers, before the step) | `emit.wgsl` | [`emit`] | [`crate::reference::emit`] |
//! | surface list (render buffer of the surface particles) | `surface.wgsl` | `sim/surface.rs` | [`crate::reference::ReferenceSolver::surface_indices`] |
//! | statistics (counts, density, mass, momentum, energy; non-finite particles counted apart) | `stats.wgsl` | `sim/stats.rs` | [`crate::stats::FluidStats::measure`] |
//! | checkpoint (the last good state, kept or put back on the statistics' verdict; the plugin's) | `checkpoint.wgsl` | `sim/checkpoint.rs` | |
//!
//! [`engine::GpuSimulation`] strings them into the step. Every pipeline is compiled once per
//! device in [`pipelines::SphPipelines`] and bound by WGSL name ([`pipelines::Kernel::bind`]).
//!
//! The pass drivers are `pub(crate)`: a pass's buffers and bind groups are the engine's business.
//! The public surface is [`engine::GpuSimulation`] (step, read back, set emitters, drains and
//! colliders), [`context::GpuContext`] (device, queue, pipeline set), [`error`], [`pipelines`],
//! [`precision`], [`profile`] (GPU time per pass), the Bevy glue ([`plugin`], [`extract`], [`render`], [`collider_sync`]), and the
//! two passes whose figures tests read ([`emit`]'s layer mass, [`dfsph`]'s recording rule).
//!
//! The engine works on a plain `wgpu::Device`, so it runs in Bevy's render world (whose
//! `RenderDevice` wraps one) as well as in tests and the benchmark.

#[cfg(feature = "avian")]
pub mod avian;
pub(crate) mod bin;
pub(crate) mod checkpoint;
pub mod collider_sync;
pub(crate) mod colliders;
pub(crate) mod compact;
pub mod context;
pub mod dfsph;
pub(crate) mod dispatch;
pub mod emit;
pub mod engine;
pub mod error;
pub mod extract;
pub(crate) mod grid;
pub(crate) mod interact;
pub(crate) mod merge;
pub(crate) mod pacing;
pub(crate) mod params;
pub mod pipelines;
pub mod plugin;
pub mod precision;
pub mod profile;
pub mod render;
pub(crate) mod scan;
pub(crate) mod shader;
pub(crate) mod sort;
pub(crate) mod split;
pub(crate) mod stats;
pub(crate) mod step;
pub(crate) mod surface;
pub(crate) mod update;
