//! The GPU simulation engine: each pass of the step is a WGSL compute shader under `shaders/`
//! paired with the Rust module that drives it, and each has a CPU twin in [`crate::reference`]
//! that its contract test compares against on a real wgpu device.
//!
//! | pass | WGSL | driver | CPU twin |
//! |---|---|---|---|
//! | exclusive prefix sum | `scan.wgsl` | [`scan`] | [`crate::reference::scan`] |
//! | dispatch arguments from the live count | `dispatch.wgsl` | [`dispatch`] | |
//! | counting sort (clear, scatter over the table in use; shared) | `sort.wgsl` | [`sort`] | |
//! | bin (counting sort by voxel) | `bin.wgsl`, `bin_sort.wgsl` | [`bin`] | [`crate::reference::bin`] |
//! | merge (runs of a voxel become one, compaction) | `merge.wgsl` | [`merge`] | [`crate::reference::merge`] |
//! | step control: reductions, time step (CFL), counters, time | `step.wgsl` | [`step`] | [`crate::reference::ReferenceSolver::time_step`] |
//! | neighbour grid (levels by `h`, hashed table) | `grid.wgsl` | [`grid`] | [`crate::reference::neighbors`] |
//! | interact: density gather, force gather | `interact.wgsl` | [`interact`] | [`crate::reference::interact`] |
//! | update: density + Eq 3; integrate, walls, classify | `update.wgsl` | [`update`] | [`crate::reference::update`] |
//! | split (tetrahedron, prefix-sum slots, capacity) and drains (a second compaction, the removed mass) | `split.wgsl`, `drain.wgsl` | [`split`] | [`crate::reference::split`] |
//! | colliders (the analytic solids the DFSPH passes and the split read) | `collider.wgsl` | [`colliders`] | [`crate::collider`] |
//! | DFSPH (under `SphParams::solver = Dfsph`, in place of interact and update): gather, divergence and constant-density solves decided on the GPU | `dfsph.wgsl`, `dfsph_control.wgsl` | [`dfsph`] | [`crate::reference::dfsph`] |
//!
//! | emission (FluidEmitter layers, before the step) | `emit.wgsl` | [`emit`] | [`crate::reference::emit`] |
//! | surface list (render buffer of the surface particles) | `surface.wgsl` | [`surface`] | [`crate::reference::ReferenceSolver::surface_indices`] |
//! | statistics (counts, density, mass, momentum, energy) | `stats.wgsl` | [`stats`] | [`crate::stats::FluidStats::measure`] |
//!
//! [`engine::GpuSimulation`] strings them into the step. Every pipeline is compiled once per
//! device in [`pipelines::SphPipelines`] and bound by WGSL name ([`pipelines::Kernel::bind`]).
//!
//! The engine works on a plain `wgpu::Device`, so it runs in Bevy's render world (whose
//! `RenderDevice` wraps one) as well as in tests and the benchmark.

#[cfg(feature = "avian")]
pub mod avian;
pub mod bin;
pub mod collider_sync;
pub mod colliders;
pub mod compact;
pub mod context;
pub mod dfsph;
pub mod dispatch;
pub mod emit;
pub mod engine;
pub mod error;
pub mod extract;
pub mod grid;
pub mod interact;
pub mod merge;
pub mod pacing;
pub mod params;
pub mod pipelines;
pub mod plugin;
pub mod precision;
pub mod render;
pub mod scan;
pub mod shader;
pub mod sort;
pub mod split;
pub mod stats;
pub mod step;
pub mod surface;
pub mod update;
