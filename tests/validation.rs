//! Validation of the CPU reference solver (DESIGN section 6, tier 2) and of the headless runner.
//! One integration-test binary (each links all of Bevy); the scenarios are its modules.

mod validation {
    mod app;
    pub mod common;
    mod conservation;
    mod dam_break;
    mod gpu;
    mod headless_cli;
    mod hydrostatic;
    mod stability;
}
