//! Water in a small level (the built-in `level` scene): a nozzle pours onto a landing, the water
//! runs down three steps, around a pillar, is pushed by a swinging paddle and leaves through a
//! drain at the far wall's foot, so the level runs at a steady amount of water. Two crates (400
//! and 600 kg/m^3, the scene's `bodies`) float in the pool: with the `avian` feature as avian
//! bodies coupled by `SphAvianPlugin`, without it moved by the plugin's own integrator
//! (`FluidFloatingBody`). Orbit camera (drag with the left button, scroll to zoom) and the parameter
//! panel, which lists the colliders with their forces and the emitter and drain.
//!
//! ```text
//! cargo run --release --features egui,avian --example level [-- --particles N]
//! cargo run --release --features egui,avian --example level -- --frames 60   # headless check
//! ```

use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::windowless_plugins;
use bevy_adaptive_sph::ui::SphEguiPlugin;
use bevy_egui::input::EguiWantsInput;
use bevy_egui::EguiPlugin;

fn main() -> AppExit {
    let args: Vec<String> = std::env::args().collect();
    let value = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse::<u32>().ok());
    let frames = value("--frames");
    let scene = SceneDescription::level(Some(value("--particles").unwrap_or(if frames.is_some() { 2_500 } else { 6_000 })));
    let mut app = App::new();
    match frames {
        Some(frames) => {
            app.add_plugins(windowless_plugins())
            .add_plugins(bevy::app::ScheduleRunnerPlugin::run_loop(std::time::Duration::ZERO))
            // A headless run is a check: the same steps every frame, statistics every frame.
            .insert_resource(SimulationControl { stats_interval: 1, ..SimulationControl::fixed(2) })
            .add_systems(Last, move |n: Local<u32>, stats: Res<FluidStats>, status: Res<SimulationStatus>, paths: Query<(&FluidColliderPath, &Transform)>, exit: MessageWriter<AppExit>| {
                check(frames, n, &stats, &status, &paths, exit)
            });
        }
        None => {
            app.add_plugins(DefaultPlugins.set(WindowPlugin {
                primary_window: Some(Window { title: "bevy_adaptive_sph: level".into(), resolution: (1280, 720).into(), ..default() }),
                ..default()
            }))
            .add_plugins((EguiPlugin::default(), SphEguiPlugin::default()))
            .add_systems(Update, orbit_camera);
        }
    }
    app.add_plugins(AdaptiveSphPlugins)
        .insert_resource(scene.sph.clone())
        .insert_resource(scene.adaptive.clone())
        .insert_resource(ClearColor(Color::srgb(0.56, 0.70, 0.84)))
        .add_systems(Startup, move |commands: Commands, meshes: ResMut<Assets<Mesh>>, materials: ResMut<Assets<StandardMaterial>>| {
            setup(commands, meshes, materials, &scene)
        });
    #[cfg(feature = "avian")]
    // After setup: the crates are the scene's bodies, spawned there.
    app.add_plugins((avian3d::prelude::PhysicsPlugins::default(), SphAvianPlugin::default())).add_systems(PostStartup, crates);
    app.run()
}

/// The headless check: it passes at the first frame where the simulation runs, water has been
/// drained and the paddle has moved (the statistics arrive a frame or two late, later on a busy
/// machine), and fails if that has not happened after `frames` frames.
fn check(frames: u32, mut n: Local<u32>, stats: &FluidStats, status: &SimulationStatus, paths: &Query<(&FluidColliderPath, &Transform)>, mut exit: MessageWriter<AppExit>) {
    *n += 1;
    let moved = paths.iter().map(|(p, t)| (t.translation - p.rest).length()).fold(0.0, f32::max);
    let ok = *status == SimulationStatus::Running && stats.step > 0 && stats.total_drained > 0 && moved > 0.0;
    if !ok && *n < frames {
        return;
    }
    println!(
        "level: {} frames (at most {frames}), {status:?}, step {}, t = {:.3} s, {} particles, {} drained ({:.4} kg), paddle {:.4} m from rest",
        *n, stats.step, stats.time, stats.particles, stats.total_drained, stats.removed_mass, moved
    );
    exit.write(if ok { AppExit::Success } else { AppExit::error() });
}

/// The scene's entities, with meshes for its solids, a floor and a light.
fn setup(mut commands: Commands, mut meshes: ResMut<Assets<Mesh>>, mut materials: ResMut<Assets<StandardMaterial>>, scene: &SceneDescription) {
    let entities = scene.spawn(&mut commands);
    let stone = materials.add(StandardMaterial { base_color: Color::srgb(0.55, 0.53, 0.5), perceptual_roughness: 0.9, ..default() });
    let wood = materials.add(StandardMaterial { base_color: Color::srgb(0.55, 0.35, 0.2), ..default() });
    let first = 1 + scene.blocks.len();
    let (lo, hi) = (scene.domain.min, scene.domain.max);
    for (c, &entity) in scene.colliders.iter().zip(&entities[first..]) {
        let material = if c.motion.is_some() { wood.clone() } else { stone.clone() };
        // The stairs and the pillar reach through the floor and the walls: drawn clipped to the
        // domain, as separate meshes (the rotation is the identity for all of them).
        let (mesh, at): (Mesh, Vec3) = match c.shape {
            ColliderShape::Cuboid { half_extents } => {
                let (a, b) = ((c.translation - half_extents).max(lo), (c.translation + half_extents).min(hi));
                (Cuboid::from_size(b - a).into(), 0.5 * (a + b))
            }
            ColliderShape::Cylinder { radius, half_height } => {
                let (y0, y1) = ((c.translation.y - half_height).max(lo.y), (c.translation.y + half_height).min(hi.y));
                (Cylinder::new(radius, y1 - y0).into(), Vec3::new(c.translation.x, 0.5 * (y0 + y1), c.translation.z))
            }
            ColliderShape::Sphere { radius } => (Sphere::new(radius).mesh().uv(32, 16), c.translation),
            ColliderShape::Capsule { radius, half_height } => (Capsule3d::new(radius, 2.0 * half_height).into(), c.translation),
            ColliderShape::Mesh(ref m) => (m.to_mesh(), c.translation),
            ColliderShape::HalfSpace => continue,
        };
        let visual = (Mesh3d(meshes.add(mesh)), MeshMaterial3d(material));
        if c.motion.is_some() {
            // The paddle's mesh moves with its collider entity.
            commands.entity(entity).insert(visual);
        } else {
            commands.spawn((visual, Transform::from_translation(at).with_rotation(c.rotation)));
        }
    }
    // The floating crates (the scene's bodies, spawned last): meshes on their entities, which move.
    let first_body = entities.len() - scene.bodies.len();
    for (k, (b, &entity)) in scene.bodies.iter().zip(&entities[first_body..]).enumerate() {
        let ColliderShape::Cuboid { half_extents } = b.collider.shape else { continue };
        let colour = [Color::srgb(0.6, 0.45, 0.25), Color::srgb(0.45, 0.3, 0.2)][k % 2];
        commands.entity(entity).insert((Mesh3d(meshes.add(Cuboid::from_size(2.0 * half_extents))), MeshMaterial3d(materials.add(StandardMaterial { base_color: colour, ..default() }))));
    }
    let centre = 0.5 * (lo + hi);
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(hi.x - lo.x, hi.z - lo.z))),
        MeshMaterial3d(materials.add(StandardMaterial { base_color: Color::srgb(0.35, 0.36, 0.38), ..default() })),
        Transform::from_xyz(centre.x, lo.y, centre.z),
    ));
    // The back wall, behind the water.
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::new(hi.x - lo.x, 0.6, 0.004))),
        MeshMaterial3d(materials.add(StandardMaterial { base_color: Color::srgb(0.42, 0.43, 0.45), ..default() })),
        Transform::from_xyz(centre.x, 0.3, lo.z - 0.002),
    ));
    commands.spawn((DirectionalLight { illuminance: 9_000.0, ..default() }, Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
    // From the front, a little to the left and above, the level left of the panel.
    let orbit = Orbit { target: Vec3::new(1.6, 0.2, 0.25), distance: 3.0, yaw: -0.2, pitch: 0.55 };
    commands.spawn((Camera3d::default(), Tonemapping::None, orbit.transform(), orbit));
}

/// The scene's two crates as avian bodies (the `FluidCollider`s the scene spawned, with an avian
/// collider of the same shape and their density), with the level's floor, walls and solids as
/// static avian colliders so the crates rest on them.
#[cfg(feature = "avian")]
fn crates(mut commands: Commands, bodies: Query<(Entity, &FluidCollider, &FluidFloatingBody)>) {
    use avian3d::prelude::{Collider, ColliderDensity, RigidBody};
    let level = SceneDescription::level(None);
    let (lo, hi) = (level.domain.min, level.domain.max);
    let size = hi - lo;
    let t = 0.05;
    let walls = [
        (Vec3::new(size.x, t, size.z), Vec3::new(0.5 * size.x, -0.5 * t, 0.5 * size.z)),
        (Vec3::new(t, size.y, size.z), Vec3::new(hi.x + 0.5 * t, 0.5 * size.y, 0.5 * size.z)),
        (Vec3::new(size.x, size.y, t), Vec3::new(0.5 * size.x, 0.5 * size.y, -0.5 * t)),
        (Vec3::new(size.x, size.y, t), Vec3::new(0.5 * size.x, 0.5 * size.y, hi.z + 0.5 * t)),
    ];
    for (s, at) in walls {
        commands.spawn((RigidBody::Static, Collider::cuboid(s.x, s.y, s.z), Transform::from_translation(at)));
    }
    for c in level.colliders.iter().filter(|c| c.motion.is_none()) {
        // (The crates' entities are the scene's bodies; `level.colliders` holds only the solids.)
        commands.spawn((RigidBody::Static, avian_collider(&c.shape), Transform::from_translation(c.translation).with_rotation(c.rotation)));
    }
    // The scene's floating crates become avian bodies (the plugin's own integrator stands aside).
    for (entity, collider, body) in &bodies {
        commands.entity(entity).remove::<FluidFloatingBody>().insert((RigidBody::Dynamic, avian_collider(&collider.shape), ColliderDensity(body.density)));
    }
}

/// Orbit state: the point looked at, the distance and two angles.
#[derive(Component)]
struct Orbit {
    target: Vec3,
    distance: f32,
    yaw: f32,
    pitch: f32,
}

impl Orbit {
    fn transform(&self) -> Transform {
        let offset = Quat::from_euler(EulerRot::YXZ, self.yaw, -self.pitch, 0.0) * Vec3::new(0.0, 0.0, self.distance);
        Transform::from_translation(self.target + offset).looking_at(self.target, Vec3::Y)
    }
}

fn orbit_camera(
    buttons: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    egui: Res<EguiWantsInput>,
    mut cameras: Query<(&mut Orbit, &mut Transform)>,
) {
    if egui.wants_any_pointer_input() {
        return;
    }
    for (mut orbit, mut transform) in &mut cameras {
        if buttons.pressed(MouseButton::Left) {
            orbit.yaw -= motion.delta.x * 0.005;
            orbit.pitch = (orbit.pitch + motion.delta.y * 0.005).clamp(-1.4, 1.4);
        }
        orbit.distance *= (1.0 - 0.1 * scroll.delta.y).clamp(0.5, 1.5);
        *transform = orbit.transform();
    }
}
