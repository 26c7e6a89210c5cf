//! Validation (docs/architecture.md, "Test tiers"): the CPU reference (tier 2), the GPU passes against it on a real
//! wgpu device (tier 3), the plugin in a headless app (tier 4), and the headless runner.
//! One integration-test binary (each links all of Bevy); the scenarios are its modules.

mod validation {
    mod app;
    pub mod common;
    mod colliders;
    mod conservation;
    pub mod dam_break;
    mod dfsph;
    mod drains;
    mod gpu;
    mod gpu_physics;
    mod headless_cli;
    mod panel;
    mod precision;
    mod render;
    pub mod hydrostatic;
    mod stability;
    mod still_water;
}
