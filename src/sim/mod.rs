//! The GPU simulation engine: each pass of the step is a WGSL compute shader under `shaders/`
//! paired with the Rust module that drives it, and each has a CPU twin in [`crate::reference`]
//! that its contract test compares against on a real wgpu device.
//!
//! | pass | WGSL | driver | CPU twin |
//! |---|---|---|---|
//! | exclusive prefix sum | `scan.wgsl` | [`scan`] | [`crate::reference::scan`] |
//! | dispatch arguments from the live count | `dispatch.wgsl` | [`dispatch`] | |
//! | bin (counting sort by voxel) | `bin.wgsl`, `bin_scatter.wgsl` | [`bin`] | [`crate::reference::bin`] |
//! | merge (runs of a voxel become one, compaction) | `merge.wgsl`, `merge_runs.wgsl` | [`merge`] | [`crate::reference::merge`] |
//!
//! The engine works on a plain `wgpu::Device`, so it runs in Bevy's render world (whose
//! `RenderDevice` wraps one) as well as in tests and the benchmark.

pub mod bin;
pub mod context;
pub mod dispatch;
pub mod merge;
pub mod scan;
pub mod shader;
