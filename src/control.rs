//! Run-time control of the simulation and its status, as main-world resources.

use bevy::prelude::*;

/// How the simulation advances, read every frame by the plugin.
#[derive(Resource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource, Default, Debug)]
pub struct SimulationControl {
    /// Stop stepping (the state stays on the GPU). Default: false.
    pub paused: bool,
    /// Take exactly one step on the next frame, even when paused; cleared by the plugin.
    pub single_step: bool,
    /// Steps per rendered frame when `real_time` is off. Default: 4.
    pub steps_per_frame: u32,
    /// Pace the simulation to the wall clock: `frame time / dt` steps per frame (dt from the last
    /// statistics), at most `max_steps_per_frame`. Default: false.
    pub real_time: bool,
    /// Cap of steps per frame under real-time pacing. Default: 32.
    pub max_steps_per_frame: u32,
    /// Restart from the scene (the `FluidDomain` and `FluidBlock` entities); cleared by the plugin.
    pub reset: bool,
    /// Copy statistics back to `FluidStats` (asynchronously, a frame or two late). Default: true.
    pub stats: bool,
    /// Frames between statistics readbacks. Default: 4.
    pub stats_interval: u32,
    /// Largest particle capacity the GPU buffers may grow to when splits are suppressed; the
    /// effective limit is also bounded by `AdaptiveParams::particle_capacity`. Default: 4,194,304.
    pub max_capacity: u32,
    /// Particle capacity of the GPU buffers at the start; 0 chooses `max(4 n, 65,536)` for `n`
    /// initial particles. The buffers double (up to `max_capacity`) whenever splits were
    /// suppressed. Default: 0.
    pub initial_capacity: u32,
}

impl Default for SimulationControl {
    fn default() -> Self {
        Self {
            paused: false,
            single_step: false,
            steps_per_frame: 4,
            real_time: false,
            max_steps_per_frame: 32,
            reset: false,
            stats: true,
            stats_interval: 4,
            max_capacity: 1 << 22,
            initial_capacity: 0,
        }
    }
}

/// What the plugin is doing, for the app and the panel.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub enum SimulationStatus {
    /// No `FluidDomain` entity: none spawned yet, or it was despawned (a level unloading), which
    /// stops the simulation, frees its GPU buffers and removes the surface.
    #[default]
    NoScene,
    /// Simulating.
    Running,
    /// The scene was refused (the message says why); nothing is simulated.
    InvalidScene(String),
    /// The device cannot run the simulation (the message names the missing capability).
    Unsupported(String),
    /// A GPU pipeline or buffer could not be created (the message says which).
    GpuError(String),
}

/// The GPU pipeline set: compiled once per device on a background thread as soon as the app is
/// set up (before the first scene; frames go on meanwhile), then shared by every scene, reset,
/// buffer growth and emitter, which compile nothing. A scene spawned while it compiles waits for
/// the rest of the compilation; spawn the `FluidDomain` once this is `Ready` to never wait.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub enum FluidPipelines {
    /// Compiling (or not started: no render app).
    #[default]
    Compiling,
    /// Compiled.
    Ready {
        /// Pipelines in the set.
        pipelines: usize,
        /// Wall-clock seconds the compilation took.
        seconds: f64,
    },
    /// A pipeline failed to compile (the message names it); nothing can be simulated on this
    /// device, and `SimulationStatus` is `GpuError` with the same message.
    Failed(String),
}

/// The last refused parameter change of each validated resource, with its validation message
/// (shown by the panel). Each slot is cleared by the next accepted change of its own resources
/// only, so accepting a metaball change does not hide a refused simulation change.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct ParamRejection {
    /// `SphParams`.
    pub sph: Option<String>,
    /// `AdaptiveParams` (checked against the accepted `SphParams`).
    pub adaptive: Option<String>,
    /// `MetaballParams`.
    pub metaball: Option<String>,
}

impl ParamRejection {
    /// Every pending message, `; `-separated; `None` when nothing is refused.
    pub fn message(&self) -> Option<String> {
        let parts: Vec<&str> = [&self.sph, &self.adaptive, &self.metaball].into_iter().flatten().map(String::as_str).collect();
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}
