//! The plugin in a real Bevy app without a window (tier 4 of docs/architecture.md): frames run, the simulation
//! steps on the GPU, and `FluidStats` arrives in the main world.

use bevy::prelude::*;
use bevy_adaptive_sph::prelude::*;
use super::common::wcsph;

pub fn headless_app() -> App {
    // Fails with the fix, not deep inside bevy's renderer, when there is no adapter.
    match bevy_adaptive_sph::render::offscreen::headless_app(bevy::log::Level::INFO) {
        Ok((app, _)) => app,
        Err(e) => panic!("{e}"),
    }
}

/// A headless app with the dam break of about `particles` particles, `steps_per_frame` steps and
/// statistics every frame; returns the scene and the domain entity.
fn dam_break_app(particles: u32, steps_per_frame: u32) -> (App, SceneDescription, Entity) {
    let mut app = headless_app();
    app.insert_resource(SimulationControl { stats_interval: 1, ..SimulationControl::fixed(steps_per_frame) });
    let scene = wcsph(SceneDescription::dam_break(Some(particles)));
    app.insert_resource(scene.sph.clone()).insert_resource(scene.adaptive.clone());
    let domain = app.world_mut().spawn(scene.domain).id();
    app.world_mut().spawn(scene.blocks[0]);
    app.finish();
    app.cleanup();
    (app, scene, domain)
}

#[test]
fn plugin_simulates_in_a_headless_app() {
    let (mut app, scene, _) = dam_break_app(1500, 3);
    for _ in 0..12 {
        app.update();
    }
    let status = app.world().resource::<SimulationStatus>().clone();
    assert_eq!(status, SimulationStatus::Running, "{status:?}");
    let stats = *app.world().resource::<FluidStats>();
    println!("headless app after 12 frames: {stats:?}");
    assert!(stats.step >= 15, "the simulation did not step: {stats:?}");
    assert_eq!(stats.step % 3, 0, "3 steps per frame");
    assert!(stats.particles > 1500, "no splits happened: {stats:?}");
    let mass = scene.particle_count() as f64 * scene.blocks[0].spacing().powi(3) as f64 * scene.sph.rest_density as f64;
    assert!((stats.mass - mass).abs() < 1e-4 * mass, "mass {} vs {mass}", stats.mass);
    assert!(stats.time > 0.0 && stats.dt > 0.0);
    let diagnostics = app.world().resource::<bevy::diagnostic::DiagnosticsStore>();
    let particles = diagnostics.get(&bevy_adaptive_sph::sim::plugin::diagnostics::PARTICLES).and_then(|d| d.value());
    assert_eq!(particles, Some(stats.particles as f64), "the particle-count diagnostic");
    // The real-time factor: simulated seconds per wall second between readbacks.
    assert!(stats.real_time_factor > 0.0 && stats.real_time_factor.is_finite(), "{stats:?}");
    let rtf = diagnostics.get(&bevy_adaptive_sph::sim::plugin::diagnostics::REAL_TIME_FACTOR).and_then(|d| d.value());
    assert_eq!(rtf, Some(stats.real_time_factor), "the real-time-factor diagnostic");

    // Pause: the step count stops. Single step: exactly one more.
    app.world_mut().resource_mut::<SimulationControl>().paused = true;
    for _ in 0..4 {
        app.update();
    }
    let paused = app.world().resource::<FluidStats>().step;
    for _ in 0..4 {
        app.update();
    }
    assert_eq!(app.world().resource::<FluidStats>().step, paused, "paused but stepping");
    app.world_mut().resource_mut::<SimulationControl>().single_step = true;
    for _ in 0..4 {
        app.update();
    }
    assert_eq!(app.world().resource::<FluidStats>().step, paused + 1, "single step");

    // An invalid parameter change is refused, logged, and the old value kept.
    app.world_mut().resource_mut::<SphParams>().speed_of_sound = -5.0;
    app.update();
    assert_eq!(app.world().resource::<SphParams>().speed_of_sound, scene.sph.speed_of_sound);
    assert!(app.world().resource::<ParamRejection>().sph.as_ref().is_some_and(|m| m.contains("speed_of_sound")));
    assert_eq!(app.world().resource::<ParamRejection>().adaptive, None, "the SphParams error is not AdaptiveParams'");
    // Each validated resource keeps its own rejection: an accepted metaball change leaves the
    // refused simulation change on show, and a refused metaball change joins it.
    app.world_mut().resource_mut::<MetaballParams>().c1 = 2.0;
    app.update();
    assert_eq!(app.world().resource::<MetaballParams>().c1, 2.0, "a valid metaball change is applied");
    app.world_mut().resource_mut::<MetaballParams>().c2 = 1.5;
    app.update();
    let rejection = app.world().resource::<ParamRejection>().clone();
    assert!(rejection.sph.as_ref().is_some_and(|m| m.contains("speed_of_sound")), "{rejection:?}");
    let message = rejection.message().unwrap_or_default();
    assert!(message.contains("speed_of_sound") && message.contains("c2"), "{message}");
    // An invalid AdaptiveParams change goes to its own slot; the SphParams one stays.
    app.world_mut().resource_mut::<AdaptiveParams>().split_distance = f32::NAN;
    app.update();
    assert!(!app.world().resource::<AdaptiveParams>().split_distance.is_nan(), "the old value is kept");
    let rejection = app.world().resource::<ParamRejection>().clone();
    assert!(rejection.adaptive.as_ref().is_some_and(|m| m.contains("split_distance")), "{rejection:?}");
    assert!(rejection.sph.as_ref().is_some_and(|m| m.contains("speed_of_sound")), "{rejection:?}");
    // The divergence-free solver, chosen live, runs on the GPU: its iterations reach FluidStats.
    app.world_mut().resource_mut::<SphParams>().speed_of_sound = scene.sph.speed_of_sound;
    app.world_mut().resource_mut::<SphParams>().solver = PressureSolver::Dfsph;
    app.world_mut().resource_mut::<SimulationControl>().paused = false;
    let mut iterations = 0;
    for _ in 0..12 {
        app.update();
        iterations = app.world().resource::<FluidStats>().solver_iterations;
        if iterations > 0 {
            break;
        }
    }
    assert_eq!(app.world().resource::<SphParams>().solver, PressureSolver::Dfsph, "the solver change is applied");
    assert!(app.world().resource::<ParamRejection>().sph.is_none(), "{:?}", app.world().resource::<ParamRejection>());
    assert!(iterations >= 2, "DFSPH iterations reach FluidStats: {iterations}");
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::Running);
    // The plugin records fewer iterations than the cap once it has seen what the solves take
    // (by a quarter per readback, towards twice that), and none of them were cut short.
    for _ in 0..8 {
        app.update();
    }
    let recorded = {
        use bevy::render::RenderApp;
        use bevy_adaptive_sph::sim::render::RenderSph;
        let render = app.sub_app(RenderApp).world().resource::<RenderSph>();
        render.simulation().expect("simulating").dfsph().recorded_iterations()
    };
    let stats = *app.world().resource::<FluidStats>();
    println!("DFSPH in the plugin: {recorded} of {} iterations recorded, {} truncated solves, last {} / {}", scene.sph.solver_max_iterations, stats.truncated_solves, stats.solver_iterations, stats.divergence_iterations);
    assert!(recorded < scene.sph.solver_max_iterations, "still recording the cap of {}: {recorded}", scene.sph.solver_max_iterations);
    assert!(recorded >= stats.solver_iterations.max(stats.divergence_iterations), "{recorded} recorded, {stats:?}");
    app.world_mut().resource_mut::<SimulationControl>().paused = true;

    // Reset: back to the scene's particle count at step 0.
    {
        let mut control = app.world_mut().resource_mut::<SimulationControl>();
        control.reset = true;
    }
    for _ in 0..4 {
        app.update();
    }
    let stats = *app.world().resource::<FluidStats>();
    assert_eq!(stats.step, 0, "reset restarts at step 0: {stats:?}");
    assert_eq!(stats.particles as u64, scene.particle_count());
}

#[test]
fn real_time_pacing_spends_the_frame_budget_measured_on_the_gpu() {
    use bevy_adaptive_sph::sim::extract::SphFrame;
    let (mut app, _, _) = dam_break_app(1500, 4);
    // Fixed pacing first: warm up, then the wall time per step of 8 frames of 4 steps.
    for _ in 0..6 {
        app.update();
    }
    let start = std::time::Instant::now();
    for _ in 0..8 {
        app.update();
    }
    let wall_ms_per_step = start.elapsed().as_secs_f64() * 1e3 / 32.0;
    let gpu_ms = app.world().resource::<FluidStats>().gpu_ms_per_step as f64;
    let features = app.world().resource::<bevy::render::renderer::RenderDevice>().features();
    let timestamps = bevy_adaptive_sph::sim::context::TIMESTAMP_FEATURES;
    println!("pacing: wall {wall_ms_per_step:.2} ms/step, GPU (timestamps) {gpu_ms:.2} ms/step, timestamp queries: {}", features.contains(timestamps));
    if !features.contains(timestamps) {
        // Without timestamp queries nothing is measured (the pacing falls back to the frame rate).
        assert_eq!(gpu_ms, 0.0);
        return;
    }
    // On lavapipe the GPU is the CPU: the timestamps around the steps account for most of the frame.
    assert!(gpu_ms > 0.2 * wall_ms_per_step && gpu_ms < 1.5 * wall_ms_per_step, "GPU {gpu_ms} ms/step against {wall_ms_per_step} ms/step of wall time");
    // Where it goes: the phases of the first step of a timed frame add up to about one step, the
    // gathers (interact) take the most, and the frame's surface list is timed apart.
    let phases = app.world().resource::<FluidStats>().gpu_phase_ms;
    println!("pacing: GPU ms by phase {phases:?}, their sum {:.2}", phases.step_total());
    let total = phases.step_total() as f64;
    assert!(total > 0.5 * gpu_ms && total < 2.0 * gpu_ms, "the phases' {total} ms against {gpu_ms} ms per step");
    assert!(phases.merge > 0.0 && phases.split > 0.0 && phases.surface > 0.0 && phases.update >= 0.0, "{phases:?}");
    assert!(phases.interact > phases.merge.max(phases.update).max(phases.split), "the gathers take the most: {phases:?}");
    let diagnostics = app.world().resource::<bevy::diagnostic::DiagnosticsStore>();
    let interact = diagnostics.get(&bevy_adaptive_sph::sim::plugin::diagnostics::GPU_INTERACT_MS).and_then(|d| d.value());
    assert!(interact.is_some_and(|ms| ms > 0.0), "the sph/gpu_interact_ms diagnostic: {interact:?}");

    // Real time within a budget of 2.5 steps: the device cannot keep up (it would need hundreds of
    // steps a frame), so the budget decides: 1-4 steps a frame as the smoothed timing moves.
    {
        let mut control = app.world_mut().resource_mut::<SimulationControl>();
        control.pacing = StepPacing::RealTime;
        control.frame_budget_ms = (2.5 * gpu_ms) as f32;
        control.max_steps_per_frame = 64;
    }
    let mut planned = Vec::new();
    for _ in 0..10 {
        app.update();
        planned.push(app.world().resource::<SphFrame>().steps);
    }
    println!("pacing: steps per frame within a budget of {:.2} ms: {planned:?}", 2.5 * gpu_ms);
    assert!(planned.iter().all(|&n| (1..=4).contains(&n)), "a budget of 2.5 steps planned {planned:?}");
    // An unbounded budget: the cap decides (the real-time need is far above it).
    {
        let mut control = app.world_mut().resource_mut::<SimulationControl>();
        control.frame_budget_ms = 1e6;
        control.max_steps_per_frame = 6;
    }
    let step = app.world().resource::<FluidStats>().step;
    let mut planned = Vec::new();
    for _ in 0..6 {
        app.update();
        planned.push(app.world().resource::<SphFrame>().steps);
    }
    assert_eq!(planned, vec![6; 6], "an unbounded budget under a cap of 6");
    for _ in 0..3 {
        app.update();
    }
    let stats = *app.world().resource::<FluidStats>();
    assert!(stats.step > step + 24, "the planned steps were not taken: step {step} -> {}", stats.step);
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::Running);
}

#[test]
fn despawning_the_domain_stops_the_simulation_and_frees_it() {
    use bevy::render::RenderApp;
    use bevy_adaptive_sph::sim::render::RenderSph;
    let (mut app, scene, domain) = dam_break_app(1000, 2);
    for _ in 0..12 {
        app.update();
    }
    let surfaces = |app: &mut App| app.world_mut().query_filtered::<Entity, With<FluidSurface>>().iter(app.world()).count();
    let simulated = |app: &App| app.sub_app(RenderApp).world().resource::<RenderSph>().simulation().is_some();
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::Running);
    assert!(app.world().resource::<FluidStats>().step > 0);
    assert_eq!(surfaces(&mut app), 1, "the surface entity");
    assert!(simulated(&app));

    // The level unloads: the blocks stay, the domain goes.
    app.world_mut().despawn(domain);
    for _ in 0..4 {
        app.update();
    }
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::NoScene);
    assert!(!simulated(&app), "the GPU simulation (and its buffers) must be dropped");
    assert_eq!(surfaces(&mut app), 0, "the surface must go with the scene");
    let stopped = app.world().resource::<FluidStats>().step;
    for _ in 0..4 {
        app.update();
    }
    assert_eq!(app.world().resource::<FluidStats>().step, stopped, "no steps without a scene");

    // A domain again: a fresh simulation from step 0.
    app.world_mut().spawn(scene.domain);
    for _ in 0..6 {
        app.update();
    }
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::Running);
    assert!(simulated(&app));
    assert_eq!(surfaces(&mut app), 1);
    let stats = *app.world().resource::<FluidStats>();
    assert!(stopped > 12, "the first run must outlast the second: {stopped}");
    assert!(stats.step > 0 && stats.step <= 2 * 6, "a fresh start, not a continuation: {stats:?} (stopped at {stopped})");

    // The pipelines were compiled once, at start-up: two scenes, their render grids and a
    // despawn created no more than the set.
    let FluidPipelines::Ready { pipelines, seconds } = app.world().resource::<FluidPipelines>().clone() else {
        panic!("pipelines not ready: {:?}", app.world().resource::<FluidPipelines>());
    };
    println!("pipeline set: {pipelines} pipelines compiled in {seconds:.2} s");
    let ctx = app.sub_app(RenderApp).world().resource::<RenderSph>().context().expect("a device context");
    assert_eq!(ctx.pipelines_created(), pipelines as u64, "pipelines compiled after the set");
    assert_eq!(ctx.pipelines().expect("the set").kernels().len(), pipelines);
}

/// The set compiles on its own thread while frames run: an app without a scene keeps updating
/// (no frame waits for the compilation), and the set arrives in the main world as `Ready`.
#[test]
fn pipelines_compile_in_the_background_before_the_first_scene() {
    let mut app = headless_app();
    app.finish();
    app.cleanup();
    let start = std::time::Instant::now();
    let mut frames = 0u32;
    while !matches!(*app.world().resource::<FluidPipelines>(), FluidPipelines::Ready { .. }) {
        app.update();
        frames += 1;
        assert!(start.elapsed().as_secs() < 300, "no pipeline set after {frames} frames: {:?}", app.world().resource::<FluidPipelines>());
        let status = app.world().resource::<SimulationStatus>();
        assert!(!matches!(status, SimulationStatus::GpuError(_)), "{status:?}");
    }
    let FluidPipelines::Ready { pipelines, seconds } = app.world().resource::<FluidPipelines>().clone() else { unreachable!() };
    println!("{pipelines} pipelines in {seconds:.2} s, {frames} frames ran meanwhile");
    assert!(pipelines >= 30, "{pipelines}");
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::NoScene);
}

#[test]
fn an_invalid_scene_is_refused_with_a_status() {
    let mut app = headless_app();
    let mut scene = wcsph(SceneDescription::dam_break(Some(1500)));
    scene.blocks[0].max.x = 10.0; // outside the domain
    app.world_mut().spawn(scene.domain);
    app.world_mut().spawn(scene.blocks[0]);
    app.finish();
    app.cleanup();
    for _ in 0..3 {
        app.update();
    }
    match app.world().resource::<SimulationStatus>() {
        SimulationStatus::InvalidScene(msg) => assert!(msg.contains("not inside the domain"), "{msg}"),
        other => panic!("expected InvalidScene, got {other:?}"),
    }
    assert_eq!(app.world().resource::<FluidStats>().step, 0);
}

#[test]
fn the_plugin_grows_the_buffers_when_splits_are_suppressed() {
    let mut app = headless_app();
    // Start with room for only 100 more particles: the first splits are suppressed, then the
    // buffers double until they hold every split.
    let scene = wcsph(SceneDescription::dam_break(Some(1500)));
    app.insert_resource(SimulationControl { stats_interval: 1, initial_capacity: 1600, max_capacity: 100_000, ..SimulationControl::fixed(2) });
    app.insert_resource(scene.sph.clone()).insert_resource(scene.adaptive.clone());
    app.world_mut().spawn(scene.domain);
    app.world_mut().spawn(scene.blocks[0]);
    app.finish();
    app.cleanup();
    let mut suppressed_seen = false;
    for _ in 0..16 {
        app.update();
        suppressed_seen |= app.world().resource::<FluidStats>().suppressed_splits > 0;
    }
    let stats = *app.world().resource::<FluidStats>();
    println!("growing buffers: suppressed splits seen {suppressed_seen}; now {stats:?}");
    assert!(suppressed_seen, "the initial capacity never bound");
    assert!(stats.particles > 1600, "the buffers did not grow: {} particles", stats.particles);
    let mass = scene.particle_count() as f64 * scene.blocks[0].spacing().powi(3) as f64 * scene.sph.rest_density as f64;
    assert!((stats.mass - mass).abs() < 1e-4 * mass, "mass {} vs {mass}: particles were lost or duplicated", stats.mass);
}

/// `FluidDrain` entities remove the water entering them: `FluidStats` reports the removed mass,
/// and the live mass plus it is the initial mass. A drain with NaN and one wholly outside the
/// domain are left out (logged), and the rest of the scene runs.
#[test]
fn drains_in_an_app_remove_water_and_bad_ones_are_left_out() {
    use bevy_adaptive_sph::sim::plugin::SphDrains;
    let (mut app, scene, _) = dam_break_app(1500, 4);
    let a = SceneDescription::DAM_BREAK_A;
    app.world_mut().spawn(FluidDrain::cuboid(Vec3::new(0.0, 0.0, 0.0), Vec3::new(6.0 * a, 0.3 * a, 0.5 * a)));
    app.world_mut().spawn(FluidDrain::sphere(Vec3::splat(f32::NAN), 0.1));
    app.world_mut().spawn(FluidDrain::sphere(Vec3::splat(10.0), 0.1));
    let mut stats = FluidStats::default();
    for _ in 0..40 {
        app.update();
        stats = *app.world().resource::<FluidStats>();
    }
    let initial = scene.particle_count() as f64 * scene.blocks[0].spacing().powi(3) as f64 * scene.sph.rest_density as f64;
    println!("drains in an app: {} of {} particles left after {} steps, {} drained, mass {:.6} + removed {:.6} vs {initial:.6}", stats.particles, scene.particle_count(), stats.step, stats.total_drained, stats.mass, stats.removed_mass);
    assert_eq!(app.world().resource::<SphDrains>().list.len(), 1, "the two bad drains are left out");
    // (The count itself rises: the adaptive sampling splits more than the drain removes.)
    assert!(stats.step > 0 && stats.total_drained > 0 && stats.removed_mass > 0.0, "nothing drained: {stats:?}");
    assert!((stats.mass + stats.removed_mass - initial).abs() < 1e-4 * initial, "mass {} + {} vs {initial}", stats.mass, stats.removed_mass);
}

/// `AdaptiveSphPlugins` is the simulation plus the surface; the surface plugin stands aside where
/// it cannot draw (no PbrPlugin) and where the simulation plugin is missing, and the simulation
/// alone adds no drawing.
#[test]
fn the_plugin_group_adds_the_simulation_and_the_surface() {
    use bevy_adaptive_sph::render::plugin::FluidRenderSettings;
    // With bevy's 3-D renderer: both plugins, and the surface's resources.
    let mut app = headless_app();
    app.finish();
    assert!(app.is_plugin_added::<AdaptiveSphPlugin>() && app.is_plugin_added::<FluidRenderPlugin>());
    assert!(app.world().get_resource::<FluidRenderSettings>().is_some(), "the surface plugin did not set up");
    // Without a renderer: the group still simulates; the surface plugin is inert.
    let mut bare = App::new();
    bare.add_plugins((MinimalPlugins, AdaptiveSphPlugins));
    bare.finish();
    bare.cleanup();
    bare.update();
    assert!(bare.world().get_resource::<SphParams>().is_some(), "the simulation plugin set up");
    assert!(matches!(bare.world().resource::<SimulationStatus>(), SimulationStatus::Unsupported(_)), "no render world: says so");
    assert!(bare.world().get_resource::<FluidRenderSettings>().is_none(), "the surface plugin must stand aside without PbrPlugin");
    // The surface plugin alone (no simulation): inert, not a panic.
    let mut alone = App::new();
    alone.add_plugins((MinimalPlugins, FluidRenderPlugin));
    alone.finish();
    alone.update();
    assert!(alone.world().get_resource::<FluidRenderSettings>().is_none());
}

/// A `FluidCollider` entity in an app: the water flows around it on the GPU (no particle spawned
/// or pushed inside it), its `FluidForces` arrive from the readbacks (a held box under water is
/// pushed up by about rho0 g V), and a collider moved each frame gets its velocity from its
/// motion. The held box is level geometry: a `FluidMeshCollider` on an entity with a unit cube's
/// `Mesh3d`, scaled by its transform (the collider built from the scaled mesh); an open mesh (a
/// plane) is refused and makes no collider.
#[test]
fn fluid_colliders_in_an_app_feel_the_water_and_move() {
    use bevy_adaptive_sph::sim::plugin::SphColliders;
    let mut app = headless_app();
    app.insert_resource(SimulationControl { stats_interval: 1, ..SimulationControl::fixed(8) });
    let mut scene = SceneDescription::hydrostatic(Some(2000));
    scene.adaptive.enabled = false;
    app.insert_resource(scene.sph.clone()).insert_resource(scene.adaptive.clone());
    app.world_mut().spawn(scene.domain);
    app.world_mut().spawn(scene.blocks[0]);
    // A box through the tank's depth, 0.07-0.13 m up: held under water.
    let half = Vec3::new(0.03, 0.03, 0.04);
    // The cube's asset arrives late (as a loaded level's would): the water waits for it.
    let cube = app.world().resource::<Assets<Mesh>>().reserve_handle();
    let plane = app.world_mut().resource_mut::<Assets<Mesh>>().add(Plane3d::default().mesh().size(0.05, 0.05));
    let held = app.world_mut().spawn((Mesh3d(cube.clone()), FluidMeshCollider::new(0.005), Transform::from_xyz(0.1, 0.1, 0.025).with_scale(2.0 * half))).id();
    let open = app.world_mut().spawn((Mesh3d(plane), FluidMeshCollider::new(0.005), Transform::from_xyz(0.15, 0.25, 0.025))).id();
    // A ball above the water, moved along x by 2 mm a frame.
    let ball = app.world_mut().spawn((FluidCollider::new(ColliderShape::Sphere { radius: 0.01 }), Transform::from_xyz(0.05, 0.27, 0.025))).id();
    // A ball swinging on a path in the fluid's time, above the water too.
    let rest = Vec3::new(0.15, 0.27, 0.025);
    let motion = ColliderMotion::Oscillate { amplitude: Vec3::new(0.01, 0.0, 0.0), period: 0.5 };
    let swinging = app.world_mut().spawn((FluidCollider::new(ColliderShape::Sphere { radius: 0.01 }), FluidColliderPath { rest, motion }, Transform::from_translation(rest))).id();
    app.finish();
    app.cleanup();
    for _ in 0..3 {
        app.update();
    }
    assert_eq!(app.world().resource::<FluidStats>().particles, 0, "no water sampled while a mesh collider waits for its asset");
    assert!(app.world().get::<FluidMeshColliderRefused>(open).is_some(), "the open mesh is refused at once");
    app.world_mut().resource_mut::<Assets<Mesh>>().insert(cube.id(), Cuboid::new(1.0, 1.0, 1.0).into()).unwrap();
    let expected = scene.sph.rest_density * 9.81 * (2.0 * half.x) * (2.0 * half.y) * 0.05;
    let mut late = Vec::new();
    for frame in 0..50 {
        app.world_mut().get_mut::<Transform>(ball).unwrap().translation.x += 0.002;
        app.update();
        let stats = *app.world().resource::<FluidStats>();
        if stats.time > 0.25 {
            late.push(app.world().get::<FluidForces>(held).unwrap().force);
        }
        if frame == 49 {
            let status = app.world().resource::<SimulationStatus>().clone();
            assert_eq!(status, SimulationStatus::Running, "{status:?}");
        }
    }
    let stats = *app.world().resource::<FluidStats>();
    let colliders = app.world().resource::<SphColliders>().clone();
    assert_eq!(colliders.list.len(), 3, "the three colliders extracted, the open mesh left out");
    // Through a frame's steps the moved ball is carried on from the frame's first step, the path
    // from the readback's time it was posed at (FluidStats::time); the box under water (level
    // geometry, no velocity) has the default mode too.
    let mode = |e: Entity| colliders.extrapolations[colliders.entities.iter().position(|x| *x == e).unwrap()];
    assert_eq!((mode(ball), mode(swinging), mode(held)), (PoseExtrapolation::FromFirstStep, PoseExtrapolation::FromTime, PoseExtrapolation::FromFirstStep));
    // Posed at the fluid time of the readback before this frame's (the frame's colliders are
    // collected before its readback arrives).
    let pose_time = colliders.pose_time.expect("the path is posed at a fluid time");
    assert!(pose_time <= stats.time && pose_time > stats.time - 0.1, "posed at {pose_time} s, the fluid at {} s", stats.time);
    let path = &colliders.list[colliders.entities.iter().position(|x| *x == swinging).unwrap()];
    let (offset, velocity) = motion.at(pose_time);
    assert!((path.translation - rest - offset).length() < 1e-6 && (path.linear_velocity - velocity).length() < 1e-5, "the path's pose and velocity at {pose_time} s: {} {}", path.translation, path.linear_velocity);
    assert!(app.world().get::<FluidCollider>(open).is_none(), "an open mesh makes no collider");
    let built = app.world().get::<FluidCollider>(held).expect("the mesh collider is built");
    let ColliderShape::Mesh(m) = &built.shape else { panic!("{:?}", built.shape) };
    assert_eq!(m.mesh().triangles.len(), 12, "the cube welded closed");
    assert!((m.sample(Vec3::new(0.0, half.y + 0.01, 0.0)).0 - 0.01).abs() < 1e-4, "scaled by the transform");
    let moving = colliders.list[colliders.entities.iter().position(|e| *e == ball).unwrap()].clone();
    let dt = app.world().resource::<Time>().delta_secs();
    println!(
        "app with colliders: t = {:.3} s after {} steps, {} particles; held box force over the last {} readbacks {:?} N (rho0 g V = {expected:.3} N); moving ball velocity {} m/s (frame dt {dt:.4} s)",
        stats.time, stats.step, stats.particles, late.len(), late.last(), moving.linear_velocity
    );
    assert!(!late.is_empty(), "the run must pass 0.25 s simulated: {stats:?}");
    let mean = late.iter().copied().sum::<Vec3>() / late.len() as f32;
    assert!(mean.y > 0.5 * expected && mean.y < 1.5 * expected, "buoyancy {mean} vs {expected}");
    assert!(dt > 0.0 && (moving.linear_velocity.x - 0.002 / dt).abs() < 0.02 * 0.002 / dt, "velocity from motion {}", moving.linear_velocity);
    // Posed once a frame, the colliders move on along their velocities through the frame's steps.
    {
        use bevy::render::RenderApp;
        use bevy_adaptive_sph::sim::render::RenderSph;
        let render = app.sub_app(RenderApp).world().resource::<RenderSph>();
        assert!(render.simulation().expect("simulating").collider_extrapolation(), "the plugin extrapolates the colliders' poses");
    }
    // No particle inside the box: the lattice skipped it and the contacts keep it clear.
    let particles = scene.particle_count();
    assert!((stats.particles as u64) < particles, "the box displaces lattice points: {} of {particles}", stats.particles);
    // The weakly compressible solver has no collider term: refused while colliders exist.
    app.world_mut().resource_mut::<SphParams>().solver = PressureSolver::Wcsph;
    app.update();
    let refused = app.world().resource::<ParamRejection>().sph.clone();
    assert!(refused.as_deref().is_some_and(|m| m.contains("SphParams.solver = Wcsph: refused while FluidColliders exist")), "{refused:?}");
    assert_eq!(app.world().resource::<SphParams>().solver, PressureSolver::Dfsph, "reverted");
}

/// The `avian` feature, two-way: a free cube (side 0.08 m, rotation locked) dropped from 1 cm
/// above the water of a tank 0.2 m x 0.35 m x 0.2 m filled 0.16 m (dx 12.5 mm, fixed sampling:
/// the CPU test `a_light_cube_floats_half_submerged_and_a_heavy_one_sinks`'s tank), an avian rigid
/// body with the tank's floor and walls as static avian colliders, coupled by `SphAvianPlugin`
/// (the frame's mean force applied each avian step, velocities fed back, avian's clock on the
/// fluid's). A 500 kg/m^3 cube floats half submerged (+- 10%, averaged over 0.8-1.2 s of
/// simulated time; the surface from the water's volume and the part of the cube under it), a
/// 2,000 kg/m^3 one sinks to the floor, slower than it falls through air; the clocks agree.
#[cfg(feature = "avian")]
#[test]
fn avian_bodies_float_and_sink_in_the_water() {
    use avian3d::prelude::{Collider, ColliderDensity, LockedAxes, Physics, PhysicsPlugins, Position, RigidBody};
    use bevy_adaptive_sph::scene::BlockSampling;
    let (width, height, depth, level, side) = (0.2f32, 0.35f32, 0.2f32, 0.16f32, 0.08f32);
    let run = |density: f32, until: f64| {
        let mut app = headless_app();
        app.add_plugins((PhysicsPlugins::default(), SphAvianPlugin::default()));
        app.insert_resource(bevy::time::TimeUpdateStrategy::ManualDuration(std::time::Duration::from_secs_f64(1.0 / 60.0)));
        app.insert_resource(SimulationControl { stats_interval: 4, ..SimulationControl::fixed(16) });
        let mut scene = SceneDescription::hydrostatic(Some(2000));
        scene.domain.max = Vec3::new(width, height, depth);
        scene.blocks[0].max = Vec3::new(width, level, depth);
        scene.blocks[0].sampling = BlockSampling::Spacing(0.0125);
        scene.domain.cell_size = 0.0125 / 2.5;
        scene.adaptive.enabled = false;
        app.insert_resource(scene.sph.clone()).insert_resource(scene.adaptive.clone());
        app.world_mut().spawn(scene.domain);
        app.world_mut().spawn(scene.blocks[0]);
        // The tank for avian: floor and walls, 5 cm thick, outside the water.
        let wall = |size: Vec3, at: Vec3| (RigidBody::Static, Collider::cuboid(size.x, size.y, size.z), Transform::from_translation(at));
        let t = 0.05;
        app.world_mut().spawn(wall(Vec3::new(width + 2.0 * t, t, depth + 2.0 * t), Vec3::new(0.5 * width, -0.5 * t, 0.5 * depth)));
        for x in [-0.5 * t, width + 0.5 * t] {
            app.world_mut().spawn(wall(Vec3::new(t, height, depth), Vec3::new(x, 0.5 * height, 0.5 * depth)));
        }
        for z in [-0.5 * t, depth + 0.5 * t] {
            app.world_mut().spawn(wall(Vec3::new(width, height, t), Vec3::new(0.5 * width, 0.5 * height, z)));
        }
        let shape = ColliderShape::Cuboid { half_extents: Vec3::splat(0.5 * side) };
        let start = level + 0.01 + 0.5 * side;
        let cube = app
            .world_mut()
            .spawn((
                RigidBody::Dynamic,
                avian_collider(&shape),
                ColliderDensity(density),
                LockedAxes::ROTATION_LOCKED,
                FluidCollider::new(shape),
                Transform::from_xyz(0.5 * width, start, 0.5 * depth),
            ))
            .id();
        app.finish();
        app.cleanup();
        // The surface: the water's volume (the lattice's whole layers, 0.15 m: one particle per
        // dx^3) plus the cube's submerged part over the tank's area; f side = surface - bottom,
        // solved for the submerged share f.
        let area = width * depth;
        let water = scene.particle_count() as f32 * 0.0125f32.powi(3);
        let submerged = |y: f32| (water / area + 0.5 * side - y) / (side - side.powi(3) / area);
        let (mut sum, mut samples, mut frames, mut floor_at) = (0.0f64, 0u32, 0u32, None);
        let mut trace = Vec::new();
        loop {
            app.update();
            frames += 1;
            let stats = *app.world().resource::<FluidStats>();
            assert!(frames < 1000, "the fluid must reach {until} s: {stats:?}");
            let status = app.world().resource::<SimulationStatus>().clone();
            assert_eq!(status, SimulationStatus::Running);
            let y = app.world().get::<Position>(cube).unwrap().0.y;
            assert!(y.is_finite() && y > 0.0 && y < height, "the cube at {y}");
            if frames % 10 == 0 {
                trace.push(format!("t {:.2} y {y:.4} F {:.2} it {}/{}", stats.time, app.world().get::<FluidForces>(cube).unwrap().force.y, stats.divergence_iterations, stats.solver_iterations));
            }
            if floor_at.is_none() && y < 0.5 * side + 0.002 {
                floor_at = Some(app.world().resource::<Time<Physics>>().elapsed_secs_f64());
            }
            if (0.8..=until).contains(&stats.time) {
                sum += submerged(y) as f64;
                samples += 1;
            }
            if stats.time > until {
                break;
            }
        }
        let stats = *app.world().resource::<FluidStats>();
        let physics = app.world().resource::<Time<Physics>>().elapsed_secs_f64();
        let y = app.world().get::<Position>(cube).unwrap().0.y;
        let velocity = *app.world().get::<FluidColliderVelocity>(cube).expect("the coupling writes the body's velocity");
        let avian_velocity = app.world().get::<avian3d::prelude::LinearVelocity>(cube).unwrap().0;
        println!(
            "avian coupling (lavapipe), {density} kg/m^3 cube: {frames} frames, fluid t = {:.3} s ({} steps, {} particles, v_max {:.3}), avian t = {physics:.3} s; {:.1}% submerged over 0.8-{until} s ({samples} frames), centre at {y:.4} m, on the floor at {floor_at:?} s; {}",
            stats.time, stats.step, stats.particles, stats.v_max, 100.0 * sum / samples.max(1) as f64, trace.join("; ")
        );
        assert_eq!(velocity.linear, avian_velocity, "the body's velocity fed to the fluid");
        // Avian follows the fluid's clock to within the readback's frames.
        assert!((physics - stats.time).abs() < 0.1, "avian at {physics} s, the fluid at {} s", stats.time);
        assert!(stats.v_max.is_finite() && stats.v_max < 1.0, "the water stays calm: v_max {}", stats.v_max);
        (sum / samples.max(1) as f64, y, floor_at, start)
    };
    let (floating, y_light, _, _) = run(500.0, 1.2);
    assert!((floating - 0.5).abs() < 0.1 && y_light > 0.5 * side + 0.02, "the light cube floats half submerged: {:.1}%, centre at {y_light}", 100.0 * floating);
    // It reaches the floor at about 0.22 s; 0.4 s shows it stays there.
    let (_, y_heavy, floor_at, start) = run(2000.0, 0.4);
    assert!(y_heavy < 0.5 * side + 0.005, "the heavy cube sinks to the floor: centre at {y_heavy}");
    // Through air it would reach the floor after sqrt(2 d / g); the water slows it.
    let free_fall = (2.0 * (start - 0.5 * side) as f64 / 9.81).sqrt();
    let floor_at = floor_at.expect("on the floor");
    assert!(floor_at > 1.1 * free_fall, "the water slows the heavy cube: on the floor at {floor_at:.3} s, free fall {free_fall:.3} s");
}

/// Issue 37: a fault found by the statistics readback (here a runaway: `SphParams::max_speed`
/// set below the dam break's speed) stops the stepping with `SimulationStatus::Diverged`, the last
/// good state is put back on the GPU (its statistics are within the limit), and a reset starts
/// the scene again.
#[test]
fn a_diverging_app_stops_with_a_status_and_keeps_its_last_good_state() {
    let (mut app, _, _) = dam_break_app(1500, 3);
    let limit = 0.25;
    app.world_mut().resource_mut::<SphParams>().max_speed = limit;
    let mut frames = 0;
    while !matches!(app.world().resource::<SimulationStatus>(), SimulationStatus::Diverged(_)) {
        app.update();
        frames += 1;
        assert!(frames < 300, "no fault after 300 frames: {:?}", app.world().resource::<FluidStats>());
    }
    let SimulationStatus::Diverged(reason) = app.world().resource::<SimulationStatus>().clone() else { unreachable!() };
    println!("diverged after {frames} frames: {reason}");
    assert!(reason.contains("run away") && reason.contains("max_speed"), "{reason}");
    let faulty = *app.world().resource::<FluidStats>();
    assert!(faulty.v_max > limit, "the readback reported is the faulty one: {faulty:?}");
    for _ in 0..6 {
        app.update();
    }
    let kept = *app.world().resource::<FluidStats>();
    assert!(kept.step < faulty.step, "the last good state was not put back: step {} after the faulty {}", kept.step, faulty.step);
    assert!(kept.v_max <= limit && kept.non_finite == 0, "{kept:?}");
    for _ in 0..4 {
        app.update();
    }
    assert_eq!(app.world().resource::<FluidStats>().step, kept.step, "stepping did not stop");
    assert!(matches!(app.world().resource::<SimulationStatus>(), SimulationStatus::Diverged(_)));

    // A reset (with a sane limit) starts again.
    app.world_mut().resource_mut::<SphParams>().max_speed = 50.0;
    app.world_mut().resource_mut::<SimulationControl>().reset = true;
    for _ in 0..12 {
        app.update();
    }
    assert_eq!(*app.world().resource::<SimulationStatus>(), SimulationStatus::Running);
    assert!(app.world().resource::<FluidStats>().step > 0);
}
