//! Run-time control of the simulation and its status, as main-world resources.

use bevy::prelude::*;

/// How the steps of a frame are chosen (see [`SimulationControl`]).
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StepPacing {
    /// Real time within a budget (the default): each frame takes the steps that keep simulated
    /// time level with wall-clock time, as many as `frame_budget_ms` of GPU time allows (measured
    /// with timestamp queries where the device has them; elsewhere as many as keep the frame rate
    /// at or above `min_frame_rate`), at most `max_steps_per_frame`. The water moves at real
    /// speed when the device can; when it cannot it moves in slow motion (`FluidStats::
    /// real_time_factor` shows by how much) and the frame rate holds.
    #[default]
    RealTime,
    /// Exactly `steps_per_frame` steps every frame, whatever they cost or however long the frame
    /// (reproducible runs, tests, offline rendering).
    Fixed,
}

/// How the simulation advances, read every frame by the plugin.
#[derive(Resource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource, Default, Debug)]
pub struct SimulationControl {
    /// Stop stepping (the state stays on the GPU). Default: false.
    pub paused: bool,
    /// Take exactly one step on the next frame, even when paused; cleared by the plugin.
    pub single_step: bool,
    /// How the steps of a frame are chosen. Default: [`StepPacing::RealTime`].
    pub pacing: StepPacing,
    /// Steps per frame under [`StepPacing::Fixed`]. Default: 4.
    pub steps_per_frame: u32,
    /// GPU time per frame the simulation may take under [`StepPacing::RealTime`] (ms), measured
    /// with timestamp queries around the frame's steps (`FluidStats::gpu_ms_per_step`). Default:
    /// 4 ms (a quarter of a 60 Hz frame).
    pub frame_budget_ms: f32,
    /// Under [`StepPacing::RealTime`] on a device without timestamp queries: the frame rate (Hz)
    /// below which the steps per frame are cut back (by a quarter per slow frame; one more per
    /// fast frame). Default: 30 Hz.
    pub min_frame_rate: f32,
    /// Cap of steps per frame under [`StepPacing::RealTime`]. Default: 128.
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
    /// DFSPH: record about twice the iterations the solves took lately instead of
    /// `SphParams::solver_max_iterations` per solve (less CPU recording and fewer empty GPU
    /// dispatches per step; identical steps while no solve needs more, a solve that does is
    /// counted in `FluidStats::truncated_solves` and the recording doubles). Off: every step
    /// records the cap (bit-for-bit the engine's `GpuSimulation::step`). Default: true.
    pub adaptive_recording: bool,
}

impl Default for SimulationControl {
    fn default() -> Self {
        Self {
            paused: false,
            single_step: false,
            pacing: StepPacing::RealTime,
            steps_per_frame: 4,
            frame_budget_ms: 4.0,
            min_frame_rate: 30.0,
            max_steps_per_frame: 128,
            reset: false,
            stats: true,
            stats_interval: 4,
            max_capacity: 1 << 22,
            initial_capacity: 0,
            adaptive_recording: true,
        }
    }
}

impl SimulationControl {
    /// The defaults with [`StepPacing::Fixed`] at `steps` steps per frame.
    pub fn fixed(steps: u32) -> Self {
        Self { pacing: StepPacing::Fixed, steps_per_frame: steps, ..Self::default() }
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
    /// The simulation diverged (the message says at which step, and whether a value became
    /// non-finite or a particle ran faster than `SphParams::max_speed`): the statistics readback
    /// found it, stepping stopped and the last good state (that of the readback before) was put
    /// back on the GPU. Set [`SimulationControl::reset`] to start the scene again.
    Diverged(String),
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
