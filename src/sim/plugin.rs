//! [`AdaptiveSphPlugin`]: the simulation in any Bevy app. The main world holds the parameter
//! resources, [`SimulationControl`] and the scene entities; each frame they are validated and
//! extracted to the render world, where [`super::render`] runs the GPU step before the cameras.

use std::sync::Arc;

use bevy::diagnostic::{Diagnostic, Diagnostics, RegisterDiagnostic};
use bevy::prelude::*;
use bevy::render::extract_resource::ExtractResourcePlugin;
use bevy::render::renderer::{RenderAdapter, RenderAdapterInfo, RenderDevice, RenderGraph, RenderGraphSystems, RenderQueue};
use bevy::render::{Render, RenderApp, RenderSystems};

use super::render::{finish_readback, prepare_simulation, run_simulation, RenderSph};
use crate::control::{FluidPipelines, ParamRejection, SimulationControl, SimulationStatus, StepPacing};
use super::pacing::Pacer;
use crate::params::{AdaptiveParams, MetaballParams, SphParams};
use super::precision::Precision;
use crate::drain::FluidDrain;
use crate::scene::{FluidBlock, FluidDomain, FluidEmitter, SceneDescription};
use crate::stats::{AdaptivityMonitor, FluidStats};

/// The crate's plugins, grouped the way avian groups its own: [`AdaptiveSphPlugin`] (the
/// simulation) then [`FluidRenderPlugin`](crate::render::FluidRenderPlugin) (the surface; it stands
/// aside with a log line in apps without bevy's `PbrPlugin`). Add it after `DefaultPlugins`;
/// `AdaptiveSphPlugins.build().disable::<FluidRenderPlugin>()` simulates without drawing.
pub struct AdaptiveSphPlugins;

impl PluginGroup for AdaptiveSphPlugins {
    fn build(self) -> bevy::app::PluginGroupBuilder {
        bevy::app::PluginGroupBuilder::start::<Self>().add(AdaptiveSphPlugin).add(crate::render::FluidRenderPlugin)
    }
}

/// The adaptive SPH simulation (part of [`AdaptiveSphPlugins`]). Spawn one [`FluidDomain`] and any
/// number of [`FluidBlock`]s; tune with [`SphParams`], [`AdaptiveParams`] and
/// [`SimulationControl`]; read [`FluidStats`]. Alone it simulates without drawing.
#[derive(Default)]
pub struct AdaptiveSphPlugin;

/// System sets of the plugin in the main world's `PostUpdate`.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum SphSystems {
    /// Validates parameter changes (refused ones are reverted and logged).
    Params,
    /// Builds the particle set from the scene entities on change or reset.
    Scene,
    /// Decides this frame's steps and statistics readback; takes in finished readbacks.
    Control,
    /// Validates [`MetaballParams`] and keeps the fluid's proxy entity and material in step with
    /// the scene (added by [`FluidRenderPlugin`](crate::render::FluidRenderPlugin)).
    Render,
}

/// System sets of the plugins in bevy's **render world**, in frame order. [`AdaptiveSphPlugin`]
/// configures them (in its `finish`); [`FluidRenderPlugin`](crate::render::FluidRenderPlugin)
/// puts its systems into them, so neither names the other's systems.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum SphRenderSystems {
    /// `Render` schedule, in `RenderSystems::Prepare`: takes in the pipeline set, applies new
    /// scenes, parameter changes, emitters and buffer growth (it may replace the simulation and
    /// its buffers).
    Prepare,
    /// `Render`, in `RenderSystems::Prepare`, after [`SphRenderSystems::Prepare`]: the render grid
    /// rebinds to the simulation's buffers, which `Prepare` may have replaced.
    PrepareRenderGrid,
    /// `RenderGraph` schedule, in `RenderGraphSystems::Render`, before the cameras: this frame's
    /// steps (and the statistics copy), so the material of this frame sees this frame's particles.
    Steps,
    /// `RenderGraph`, in `RenderGraphSystems::Render`, after [`SphRenderSystems::Steps`] and before
    /// the cameras: the render grid from the surface list of the frame's last step.
    RenderGrid,
    /// `RenderGraph`, in `RenderGraphSystems::Finish`: maps the statistics readbacks, which can
    /// only be mapped once the frame's commands are submitted.
    Readback,
}

/// Diagnostics the plugin records from each statistics readback (see `bevy::diagnostic`).
pub mod diagnostics {
    use bevy::diagnostic::DiagnosticPath;

    /// Live particles.
    pub const PARTICLES: DiagnosticPath = DiagnosticPath::const_new("sph/particles");
    /// Surface particles.
    pub const SURFACE: DiagnosticPath = DiagnosticPath::const_new("sph/surface_particles");
    /// Simulation steps per second of wall-clock time.
    pub const STEPS_PER_SECOND: DiagnosticPath = DiagnosticPath::const_new("sph/steps_per_second");
    /// Simulated seconds per wall-clock second (the real-time factor).
    pub const REAL_TIME_FACTOR: DiagnosticPath = DiagnosticPath::const_new("sph/real_time_factor");
    /// Splits in the last step.
    pub const SPLITS: DiagnosticPath = DiagnosticPath::const_new("sph/splits");
    /// Particles removed by merging in the last step.
    pub const MERGES: DiagnosticPath = DiagnosticPath::const_new("sph/merges");
    /// Time step (ms).
    pub const TIME_STEP_MS: DiagnosticPath = DiagnosticPath::const_new("sph/time_step_ms");
    /// GPU time of one step (ms; timestamp queries, where the device has them).
    pub const GPU_MS_PER_STEP: DiagnosticPath = DiagnosticPath::const_new("sph/gpu_ms_per_step");

    /// GPU time of a step's merge phase (emitters, bin, merge; ms; `FluidStats::gpu_phase_ms`).
    pub const GPU_MERGE_MS: DiagnosticPath = DiagnosticPath::const_new("sph/gpu_merge_ms");
    /// GPU time of a step's interact phase (grids, gathers; the DFSPH solve; ms).
    pub const GPU_INTERACT_MS: DiagnosticPath = DiagnosticPath::const_new("sph/gpu_interact_ms");
    /// GPU time of a step's update phase (integration, classification; ms).
    pub const GPU_UPDATE_MS: DiagnosticPath = DiagnosticPath::const_new("sph/gpu_update_ms");
    /// GPU time of a step's split phase (ms).
    pub const GPU_SPLIT_MS: DiagnosticPath = DiagnosticPath::const_new("sph/gpu_split_ms");
    /// GPU time of the frame's surface list (ms).
    pub const GPU_SURFACE_MS: DiagnosticPath = DiagnosticPath::const_new("sph/gpu_surface_ms");

    /// All of them.
    pub const ALL: [DiagnosticPath; 13] = [
        PARTICLES,
        SURFACE,
        STEPS_PER_SECOND,
        REAL_TIME_FACTOR,
        SPLITS,
        MERGES,
        TIME_STEP_MS,
        GPU_MS_PER_STEP,
        GPU_MERGE_MS,
        GPU_INTERACT_MS,
        GPU_UPDATE_MS,
        GPU_SPLIT_MS,
        GPU_SURFACE_MS,
    ];
}

/// Smallest storage-buffer binding the passes need: the particle buffer of the smallest
/// automatic capacity (65,536 particles of 48 bytes).
pub const REQUIRED_STORAGE_BINDING_BYTES: u64 = 65_536 * 48;

/// Storage buffers per compute stage the widest passes bind (the DFSPH gather: 11, with the
/// neighbour table's probes; checked against every kernel in `sim::pipelines` tests).
pub const REQUIRED_STORAGE_BUFFERS: u32 = 11;

pub use super::extract::{ActiveParams, Feedback, PipelineReport, SphColliders, SphDrains, SphEmitters, SphFeedback, SphFrame, SphUpload};
use super::collider_sync::{build_mesh_colliders, receive_forces, sync_colliders, FluidCollider, FluidForces, FluidMeshCollider};

impl Plugin for AdaptiveSphPlugin {
    fn build(&self, app: &mut App) {
        for path in diagnostics::ALL {
            app.register_diagnostic(Diagnostic::new(path));
        }
        app.register_type::<SphParams>()
            .register_type::<AdaptiveParams>()
            .register_type::<MetaballParams>()
            .register_type::<SimulationControl>()
            .register_type::<StepPacing>()
            .register_type::<Precision>()
            .register_type::<FluidStats>()
            .register_type::<FluidDomain>()
            .register_type::<FluidBlock>()
            .init_resource::<SphParams>()
            .init_resource::<Precision>()
            .init_resource::<AdaptiveParams>()
            .init_resource::<MetaballParams>()
            .init_resource::<SimulationControl>()
            .init_resource::<SimulationStatus>()
            .init_resource::<FluidPipelines>()
            .init_resource::<ParamRejection>()
            .init_resource::<FluidStats>()
            .init_resource::<SphUpload>()
            .init_resource::<ActiveParams>()
            .init_resource::<SphFrame>()
            .init_resource::<SphEmitters>()
            .init_resource::<SphDrains>()
            .register_type::<FluidEmitter>()
            .register_type::<FluidDrain>()
            .register_type::<FluidCollider>()
            .register_type::<FluidMeshCollider>()
            .register_type::<super::collider_sync::FluidFloatingBody>()
            .register_type::<FluidForces>()
            .register_type::<super::collider_sync::FluidColliderVelocity>()
            .register_type::<super::collider_sync::FluidColliderPath>()
            .register_type::<crate::collider::PoseExtrapolation>()
            .init_resource::<SphColliders>()
            .init_resource::<SphFeedback>()
            .configure_sets(
                PostUpdate,
                (
                    // A scene is built with the parameters that were accepted this frame.
                    SphSystems::Scene.after(SphSystems::Params),
                    // The frame plan reads the status the scene system set.
                    SphSystems::Control.after(SphSystems::Scene),
                ),
            )
            .add_systems(
                PostUpdate,
                (
                    validate_params.in_set(SphSystems::Params),
                    warn_precision_change.in_set(SphSystems::Params),
                    sync_scene.in_set(SphSystems::Scene),
                    // Emitters are checked against the domain the scene system settled.
                    sync_emitters.in_set(SphSystems::Scene).after(sync_scene),
                    // Drains are checked against the emitters that were accepted.
                    sync_drains.in_set(SphSystems::Scene).after(sync_emitters),
                    // Colliders are posed from the propagated transforms, and before a new scene
                    // is sampled (no particle is spawned inside one).
                    sync_colliders.in_set(SphSystems::Scene).before(sync_scene).after(bevy::transform::TransformSystems::Propagate),
                    // Scripted colliders are moved before the transforms propagate, so that
                    // sync_colliders poses them where they are this frame.
                    super::collider_sync::follow_collider_paths.in_set(SphSystems::Scene).before(bevy::transform::TransformSystems::Propagate),
                    // Floating bodies are moved before the transforms propagate, so that
                    // sync_colliders poses them where they are this frame.
                    super::collider_sync::integrate_floating_bodies.in_set(SphSystems::Scene).before(bevy::transform::TransformSystems::Propagate),
                    // A mesh collider is built from the propagated scale, and inserted before
                    // sync_colliders collects the colliders (the same frame).
                    build_mesh_colliders.in_set(SphSystems::Scene).before(sync_colliders).after(bevy::transform::TransformSystems::Propagate),
                    (receive_feedback, receive_forces, plan_frame).in_set(SphSystems::Control),
                ),
            )
            ;
        // The engine runs in bevy's render world: without one nothing is extracted (`finish` says
        // so once and sets `SimulationStatus::Unsupported`).
        if app.get_sub_app(RenderApp).is_none() {
            return;
        }
        app.add_plugins((
            ExtractResourcePlugin::<SphUpload>::default(),
            ExtractResourcePlugin::<ActiveParams>::default(),
            ExtractResourcePlugin::<SphFrame>::default(),
            ExtractResourcePlugin::<SphEmitters>::default(),
            ExtractResourcePlugin::<SphDrains>::default(),
            ExtractResourcePlugin::<SphColliders>::default(),
        ));
    }

    fn finish(&self, app: &mut App) {
        let feedback = app.world().resource::<SphFeedback>().clone();
        // Read once: the pipeline set is compiled for it.
        let precision = app.world().get_resource::<Precision>().copied().unwrap_or_default();
        app.insert_resource(PrecisionInUse(precision));
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else {
            warn!("AdaptiveSphPlugin: no render app (RenderPlugin missing); the fluid is not simulated");
            app.insert_resource(SimulationStatus::Unsupported("no render app: add RenderPlugin (DefaultPlugins)".into()));
            return;
        };
        let Some(device) = render_app.world().get_resource::<RenderDevice>() else {
            app.insert_resource(SimulationStatus::Unsupported("no render device".into()));
            return;
        };
        // Without the adapter resource, the device's own limits alone.
        let flags = render_app.world().get_resource::<RenderAdapter>().map_or(wgpu::DownlevelFlags::COMPUTE_SHADERS, |a| a.get_downlevel_capabilities().flags);
        let checked = super::context::check_adapter(flags, &device.limits());
        if let Err(reason) = checked {
            error!("AdaptiveSphPlugin: {reason}; the fluid is not simulated");
            app.insert_resource(SimulationStatus::Unsupported(reason));
            return;
        }
        let mut sph = RenderSph::new(feedback);
        sph.set_precision(precision);
        let world = render_app.world();
        if let (Some(queue), Some(info)) = (world.get_resource::<RenderQueue>(), world.get_resource::<RenderAdapterInfo>()) {
            // The pipeline set compiles from here on, on its own thread, while the app starts.
            sph.start(device, queue, info);
        }
        render_app
            .insert_resource(sph)
            .configure_sets(
                Render,
                // New scenes, parameter changes and buffer growth are applied before anything
                // renders; the render grid then binds the buffers they leave.
                (SphRenderSystems::Prepare, SphRenderSystems::PrepareRenderGrid).chain().in_set(RenderSystems::Prepare),
            )
            .configure_sets(
                RenderGraph,
                (
                    // The steps are recorded into the frame's command encoder ahead of the cameras,
                    // so the metaball material of this frame sees this frame's particles, and the
                    // render grid is built from their surface list.
                    (SphRenderSystems::Steps, SphRenderSystems::RenderGrid)
                        .chain()
                        .in_set(RenderGraphSystems::Render)
                        .before(bevy::core_pipeline::schedule::camera_driver),
                    // Readback buffers can only be mapped once the frame's commands are submitted.
                    SphRenderSystems::Readback.in_set(RenderGraphSystems::Finish),
                ),
            )
            .add_systems(Render, prepare_simulation.in_set(SphRenderSystems::Prepare))
            .add_systems(RenderGraph, run_simulation.in_set(SphRenderSystems::Steps))
            .add_systems(RenderGraph, finish_readback.in_set(SphRenderSystems::Readback));
    }
}

/// The [`Precision`] the plugin read in `finish` (the pipeline set's).
#[derive(Resource, Clone, Copy, Debug)]
struct PrecisionInUse(Precision);

/// [`Precision`] is read once, when the plugin is finished: a later change is logged and ignored.
fn warn_precision_change(precision: Option<Res<Precision>>, in_use: Option<Res<PrecisionInUse>>) {
    let (Some(precision), Some(in_use)) = (precision, in_use) else { return };
    if precision.is_changed() && *precision != in_use.0 {
        warn!("AdaptiveSphPlugin: Precision changed to {} after start-up; the simulation keeps {} (insert the resource before the app runs)", *precision, in_use.0);
    }
}

/// The device limits the passes need (storage buffers, binding size, workgroups), with a message
/// naming the first that falls short. The plugin's `finish` checks compute-shader support too
/// ([`check_adapter`](super::context::check_adapter)).
pub fn check_capabilities(device: &RenderDevice) -> Result<(), String> {
    super::context::check_limits(&device.limits())
}

/// Accepts valid parameter changes; reverts and logs invalid ones.
fn validate_params(
    mut sph: ResMut<SphParams>,
    mut adaptive: ResMut<AdaptiveParams>,
    mut active: ResMut<ActiveParams>,
    mut rejection: ResMut<ParamRejection>,
    domains: Query<&FluidDomain>,
    colliders: Res<SphColliders>,
) {
    if active.generation > 0 && !(sph.is_changed() || adaptive.is_changed()) {
        return;
    }
    if active.generation > 0 && *sph == active.sph && *adaptive == active.adaptive {
        return;
    }
    let cell = domains.iter().next().map(|d| d.cell_size).unwrap_or(0.01);
    // The weakly compressible solver has no collider term: refused while colliders exist (the
    // render world would keep DFSPH anyway; this way the panel shows what runs).
    let solver_with_colliders = || {
        if sph.solver == crate::params::PressureSolver::Wcsph && !colliders.list.is_empty() {
            return Err(crate::params::ParamError {
                resource: "SphParams",
                field: "solver",
                value: 0.0,
                kind: crate::params::ParamErrorKind::ChoiceRefused {
                    choice: "Wcsph",
                    reason: "refused while FluidColliders exist (the weakly compressible solver has no collider term: colliders need solver = Dfsph)",
                },
            });
        }
        Ok(())
    };
    match sph.validate().and_then(|_| adaptive.validate(&sph, cell)).and_then(|_| solver_with_colliders()) {
        Ok(()) => {
            active.sph = sph.clone();
            active.adaptive = adaptive.clone();
            active.generation += 1;
            // Both are valid now (AdaptiveParams is checked against these SphParams).
            rejection.sph = None;
            rejection.adaptive = None;
        }
        Err(e) => {
            warn!("AdaptiveSphPlugin: parameter change refused, previous value kept: {e}");
            // The slot of the resource the error names (its `resource` field).
            match e.resource {
                "SphParams" => rejection.sph = Some(e.to_string()),
                _ => rejection.adaptive = Some(e.to_string()),
            }
            if active.generation == 0 {
                // Invalid from the start: fall back to the defaults.
                active.sph = SphParams::default();
                active.adaptive = AdaptiveParams::default();
                active.generation = 1;
            }
            *sph.bypass_change_detection() = active.sph.clone();
            *adaptive.bypass_change_detection() = active.adaptive.clone();
        }
    }
}

/// Builds the particle set when the scene entities change or a reset is requested; when the
/// `FluidDomain` is despawned, uploads "no scene" so that the render world frees the simulation.
// A Bevy system: each argument is a query, resource or local it needs.
#[allow(clippy::too_many_arguments)]
fn sync_scene(
    domains: Query<Ref<FluidDomain>>,
    blocks: Query<Ref<FluidBlock>>,
    mut removed_domains: RemovedComponents<FluidDomain>,
    active: Res<ActiveParams>,
    mut control: ResMut<SimulationControl>,
    mut upload: ResMut<SphUpload>,
    mut status: ResMut<SimulationStatus>,
    pipelines: Res<FluidPipelines>,
    colliders: Res<SphColliders>,
    pending_meshes: super::collider_sync::PendingMeshColliders,
    mut last_blocks: Local<usize>,
    mut held: Local<bool>,
) {
    // Blocks as emitters in sync_emitters: changes and the count.
    let removed = removed_domains.read().count() > 0;
    let changed = removed || domains.iter().any(|d| d.is_changed()) || blocks.iter().any(|b| b.is_changed()) || blocks.iter().len() != *last_blocks;
    if !(changed || control.reset || *held) {
        return;
    }
    // A mesh collider still waiting for its asset: sample the water once it is there (none
    // spawned inside the level geometry), remembering that a new scene is due.
    if !removed && !pending_meshes.is_empty() {
        *held = true;
        return;
    }
    *held = false;
    control.reset = false;
    *last_blocks = blocks.iter().len();
    let domain = match domains.iter().len() {
        0 => {
            // The level that held the water is gone: stop, and let the render world free the
            // simulation's buffers and the surface go (an upload without a domain).
            if upload.domain.is_some() {
                info!("AdaptiveSphPlugin: the FluidDomain was removed; the simulation stops and its GPU buffers are freed");
                upload.generation += 1;
                upload.domain = None;
                upload.particles = Arc::new(Vec::new());
            }
            *status = SimulationStatus::NoScene;
            return;
        }
        1 => *domains.single().expect("one domain"),
        n => {
            let msg = format!("{n} FluidDomain entities; the simulation supports exactly one");
            error!("AdaptiveSphPlugin: {msg}");
            *status = SimulationStatus::InvalidScene(msg);
            return;
        }
    };
    let scene = SceneDescription {
        name: "app".into(),
        domain,
        blocks: blocks.iter().map(|b| *b).collect(),
        sph: active.sph.clone(),
        adaptive: active.adaptive.clone(),
        // No particle is spawned inside a collider (the render world gets them separately).
        colliders: colliders.list.clone(),
        // Emitters and drains go to the render world on their own (SphEmitters, SphDrains).
        emitters: Vec::new(),
        drains: Vec::new(),
        // The floating bodies are among the colliders (FluidCollider entities).
        bodies: Vec::new(),
    };
    match scene.spawn_particles() {
        Ok(particles) => {
            upload.generation += 1;
            upload.domain = Some(domain);
            upload.particles = Arc::new(particles);
            *status = match &*pipelines {
                // Logged once when the compilation failed; the scene cannot run on this device.
                FluidPipelines::Failed(e) => SimulationStatus::GpuError(e.clone()),
                _ => SimulationStatus::Running,
            };
        }
        Err(e) => {
            error!("AdaptiveSphPlugin: scene refused: {e}");
            *status = SimulationStatus::InvalidScene(e.to_string());
        }
    }
}

/// Validates the emitter entities against the domain when they or the domain change; invalid ones
/// are left out with an error in the log.
fn sync_emitters(emitters: Query<Ref<FluidEmitter>>, domains: Query<Ref<FluidDomain>>, mut out: ResMut<SphEmitters>, mut last: Local<usize>) {
    // A new emitter is a change; one gone shows in the count, which also catches an entity
    // disabled or enabled (bevy's `Disabled` sends neither a removal nor a change). A removal and
    // a spawn in the same frame keep the count, but the spawn is a change.
    let changed = emitters.iter().any(|e| e.is_changed()) || domains.iter().any(|d| d.is_changed()) || emitters.iter().len() != *last;
    if !changed {
        return;
    }
    *last = emitters.iter().len();
    let Some(domain) = domains.iter().next() else { return };
    out.list = emitters
        .iter()
        .filter(|e| match e.validate(&domain) {
            Ok(()) => true,
            Err(msg) => {
                error!("AdaptiveSphPlugin: emitter refused: {msg}");
                false
            }
        })
        .map(|e| *e)
        .collect();
    out.generation += 1;
}

/// Validates the drain entities against the domain and the accepted emitters when any of them
/// change; invalid ones (degenerate, wholly outside the domain, overlapping an emitter, beyond
/// [`MAX_DRAINS`](crate::drain::MAX_DRAINS)) are left out with an error naming the entity.
fn sync_drains(
    drains: Query<(Entity, Ref<FluidDrain>)>,
    domains: Query<Ref<FluidDomain>>,
    emitters: Res<SphEmitters>,
    mut out: ResMut<SphDrains>,
    mut last: Local<usize>,
) {
    // Changes and the count as in sync_emitters; `emitters` changes when sync_emitters (before
    // this system) accepted a new list.
    let changed = emitters.is_changed() || drains.iter().any(|(_, d)| d.is_changed()) || domains.iter().any(|d| d.is_changed()) || drains.iter().len() != *last;
    if !changed {
        return;
    }
    *last = drains.iter().len();
    let Some(domain) = domains.iter().next() else { return };
    let mut list = Vec::new();
    for (entity, drain) in &drains {
        let accepted = drain.validate(&domain).and_then(|()| match emitters.list.iter().position(|e| drain.overlaps_emitter(e)) {
            Some(j) => Err(format!("it overlaps emitter {j}: it would remove the water as it is poured")),
            None => Ok(()),
        });
        match accepted {
            Ok(()) if list.len() < crate::drain::MAX_DRAINS => list.push(*drain),
            Ok(()) => error!("AdaptiveSphPlugin: FluidDrain on {entity} refused: more than {} drains", crate::drain::MAX_DRAINS),
            Err(msg) => error!("AdaptiveSphPlugin: FluidDrain on {entity} refused: {msg}"),
        }
    }
    out.list = list;
    out.generation += 1;
}

/// Takes in the statistics and errors the render world produced.
// A Bevy system: each argument is a resource or local it reads or writes.
#[allow(clippy::too_many_arguments)]
fn receive_feedback(
    feedback: Res<SphFeedback>,
    mut stats: ResMut<FluidStats>,
    mut status: ResMut<SimulationStatus>,
    time: Res<Time<Real>>,
    mut diagnostics: Diagnostics,
    mut last: Local<Option<(u64, f64, f64)>>,
    mut monitor: Local<AdaptivityMonitor>,
    adaptive: Res<AdaptiveParams>,
    mut pipelines: ResMut<FluidPipelines>,
) {
    let mut fb = feedback.0.lock().expect("feedback lock");
    match fb.pipelines.take() {
        Some(Ok(report)) => {
            info!("AdaptiveSphPlugin: {} GPU pipelines compiled in {:.2} s", report.pipelines, report.seconds);
            *pipelines = FluidPipelines::Ready { pipelines: report.pipelines, seconds: report.seconds };
        }
        Some(Err(e)) => {
            error!("AdaptiveSphPlugin: GPU pipeline compilation failed, nothing can be simulated: {e}");
            *pipelines = FluidPipelines::Failed(e.clone());
            *status = SimulationStatus::GpuError(e);
        }
        None => {}
    }
    if let Some(error) = fb.error.take() {
        error!("AdaptiveSphPlugin: {error}");
        *status = SimulationStatus::GpuError(error);
    }
    if let Some(reason) = fb.diverged.take() {
        error!("AdaptiveSphPlugin: the simulation diverged: {reason}; stepping stopped and the last good state was put back (SimulationControl::reset starts again)");
        *status = SimulationStatus::Diverged(reason);
    }
    if let Some(mut new) = fb.stats.take() {
        let now = time.elapsed_secs_f64();
        if let Some((step, sim_time, at)) = *last
            && now > at
            && new.step >= step
        {
            new.steps_per_second = (new.step - step) as f64 / (now - at);
            new.real_time_factor = (new.time - sim_time).max(0.0) / (now - at);
        }
        *last = Some((new.step, new.time, now));
        diagnostics.add_measurement(&diagnostics::PARTICLES, || new.particles as f64);
        diagnostics.add_measurement(&diagnostics::SURFACE, || new.surface as f64);
        diagnostics.add_measurement(&diagnostics::STEPS_PER_SECOND, || new.steps_per_second);
        diagnostics.add_measurement(&diagnostics::REAL_TIME_FACTOR, || new.real_time_factor);
        diagnostics.add_measurement(&diagnostics::SPLITS, || new.splits as f64);
        diagnostics.add_measurement(&diagnostics::MERGES, || new.merges as f64);
        diagnostics.add_measurement(&diagnostics::TIME_STEP_MS, || new.dt as f64 * 1e3);
        if new.gpu_ms_per_step > 0.0 {
            diagnostics.add_measurement(&diagnostics::GPU_MS_PER_STEP, || new.gpu_ms_per_step as f64);
            let p = new.gpu_phase_ms;
            diagnostics.add_measurement(&diagnostics::GPU_MERGE_MS, || p.merge as f64);
            diagnostics.add_measurement(&diagnostics::GPU_INTERACT_MS, || p.interact as f64);
            diagnostics.add_measurement(&diagnostics::GPU_UPDATE_MS, || p.update as f64);
            diagnostics.add_measurement(&diagnostics::GPU_SPLIT_MS, || p.split as f64);
            diagnostics.add_measurement(&diagnostics::GPU_SURFACE_MS, || p.surface as f64);
        }
        if let Some(warning) = monitor.observe(&new, &adaptive) {
            warn!("AdaptiveSphPlugin: {warning}");
        }
        *stats = new;
    }
}

/// Decides this frame's steps from [`SimulationControl`] (its pacing: see [`Pacer`]).
fn plan_frame(
    mut control: ResMut<SimulationControl>,
    stats: Res<FluidStats>,
    status: Res<SimulationStatus>,
    time: Res<Time<Real>>,
    colliders: Res<SphColliders>,
    mut frame: ResMut<SphFrame>,
    mut pacer: Local<Pacer>,
) {
    frame.frame += 1;
    let steps = if *status != SimulationStatus::Running {
        0
    } else if control.single_step {
        1
    } else if control.paused {
        0
    } else {
        pacer.plan(&control, stats.dt, time.delta_secs(), stats.gpu_ms_per_step)
    };
    if control.single_step {
        control.single_step = false;
    }
    frame.steps = steps;
    // Colliders get their forces with the statistics: every frame while there are any, so a
    // physics engine pushes its bodies with forces at most a frame or two old.
    frame.read_stats = control.stats && (!colliders.list.is_empty() || frame.frame.is_multiple_of(control.stats_interval.max(1) as u64));
    frame.max_capacity = control.max_capacity;
    frame.initial_capacity = control.initial_capacity;
    frame.adaptive_recording = control.adaptive_recording;
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::ecs::system::RunSystemOnce;

    /// Drain entities are checked against the domain and the accepted emitters: a degenerate
    /// one, one wholly outside and one over an emitter are left out, the good one is kept, and a
    /// change of the emitters checks them again.
    #[test]
    fn drains_are_validated_against_the_domain_and_the_emitters() {
        let mut world = World::new();
        world.spawn(FluidDomain::new(Vec3::ZERO, Vec3::ONE));
        let emitter = FluidEmitter::new(Vec3::new(0.5, 0.8, 0.5), Vec3::new(0.0, -1.0, 0.0), 0.05, 0.02);
        world.insert_resource(SphEmitters { generation: 1, list: vec![emitter] });
        world.init_resource::<SphDrains>();
        let good = FluidDrain::cuboid(Vec3::ZERO, Vec3::new(1.0, 0.05, 1.0));
        let over_nozzle = FluidDrain::sphere(Vec3::new(0.5, 0.7, 0.5), 0.1);
        world.spawn(good);
        world.spawn(over_nozzle);
        world.spawn(FluidDrain::sphere(Vec3::splat(0.5), -0.1));
        world.spawn(FluidDrain::sphere(Vec3::splat(5.0), 0.1));
        world.run_system_once(sync_drains).unwrap();
        let drains = world.resource::<SphDrains>();
        assert_eq!((drains.list.as_slice(), drains.generation), ([good].as_slice(), 1));
        // Without the emitter the drain over its nozzle is accepted.
        world.insert_resource(SphEmitters { generation: 2, list: Vec::new() });
        world.run_system_once(sync_drains).unwrap();
        assert_eq!(world.resource::<SphDrains>().list, [good, over_nozzle]);
    }

    /// The emitter and drain lists follow their entities (their changes and counts, and the
    /// accepted emitters' change for the drains): a frame without changes leaves them (and their
    /// generations) alone, a despawned emitter leaves the
    /// list, and the drain it blocked is checked again and accepted in the same frame.
    #[test]
    fn emitter_and_drain_lists_follow_spawns_and_despawns() {
        let mut world = World::new();
        world.init_resource::<SphEmitters>();
        world.init_resource::<SphDrains>();
        world.spawn(FluidDomain::new(Vec3::ZERO, Vec3::ONE));
        let emitter = FluidEmitter::new(Vec3::new(0.5, 0.8, 0.5), Vec3::new(0.0, -1.0, 0.0), 0.05, 0.02);
        let over_nozzle = FluidDrain::sphere(Vec3::new(0.5, 0.7, 0.5), 0.1);
        let e = world.spawn(emitter).id();
        world.spawn(over_nozzle);
        let mut schedule = Schedule::default();
        schedule.add_systems((sync_emitters, sync_drains.after(sync_emitters)));
        schedule.run(&mut world);
        let lists = |world: &World| {
            let (emitters, drains) = (world.resource::<SphEmitters>(), world.resource::<SphDrains>());
            (emitters.list.len(), emitters.generation, drains.list.len(), drains.generation)
        };
        assert_eq!(lists(&world), (1, 1, 0, 1), "the emitter accepted, the drain over its nozzle refused");
        schedule.run(&mut world);
        assert_eq!(lists(&world), (1, 1, 0, 1), "nothing changed: nothing validated again");
        world.despawn(e);
        schedule.run(&mut world);
        assert_eq!(lists(&world), (0, 2, 1, 2), "the emitter gone, the drain accepted");
        assert_eq!(world.resource::<SphDrains>().list, [over_nozzle]);
        schedule.run(&mut world);
        assert_eq!(lists(&world), (0, 2, 1, 2));
    }

    /// The scene is sampled again when a block is despawned, and not on a frame without changes.
    #[test]
    fn a_despawned_block_resamples_the_scene() {
        let mut world = World::new();
        world.init_resource::<ActiveParams>();
        world.init_resource::<SphUpload>();
        world.init_resource::<SphColliders>();
        world.init_resource::<SimulationControl>();
        world.init_resource::<SimulationStatus>();
        world.init_resource::<FluidPipelines>();
        world.spawn(FluidDomain::new(Vec3::ZERO, Vec3::ONE));
        let a = world.spawn(FluidBlock::new(Vec3::ZERO, Vec3::splat(0.2)).with_spacing(0.05)).id();
        world.spawn(FluidBlock::new(Vec3::new(0.6, 0.0, 0.6), Vec3::new(0.8, 0.2, 0.8)).with_spacing(0.05));
        let mut schedule = Schedule::default();
        schedule.add_systems(sync_scene);
        schedule.run(&mut world);
        let upload = |world: &World| {
            let u = world.resource::<SphUpload>();
            (u.generation, u.particles.len())
        };
        let (generation, both) = upload(&world);
        assert_eq!(generation, 1, "{:?}", world.resource::<SimulationStatus>());
        assert!(both > 0);
        schedule.run(&mut world);
        assert_eq!(upload(&world), (1, both), "nothing changed: no new upload");
        world.despawn(a);
        schedule.run(&mut world);
        let (generation, one) = upload(&world);
        assert_eq!(generation, 2, "the despawned block starts the scene afresh");
        assert!(0 < one && one < both, "{one} of {both} particles");
    }
}
