//! The dam break in a window with the egui panel and an orbit camera (feature `egui`).
//!
//! ```text
//! cargo run --release --features egui --example dam_break [-- --particles N]
//! ```
//! Drag with the left mouse button to orbit, scroll to zoom. The panel tunes every parameter
//! live, pauses, steps, resets, loads and saves presets from `assets/`, switches the Fig. 9 debug
//! view and plots the statistics.

use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::ui::SphEguiPlugin;
use bevy_egui::input::EguiWantsInput;
use bevy_egui::EguiPlugin;

fn main() {
    let particles = std::env::args().skip_while(|a| a != "--particles").nth(1).and_then(|n| n.parse().ok()).unwrap_or(8_000);
    // The crate's default solver, DFSPH: its ~1 ms steps move the surge several times faster than
    // the weakly compressible solver's ~0.1 ms ones in the same GPU time (README, "pressure
    // solvers"); the panel switches to `wcsph` live. The default pacing keeps it at real speed
    // within a 4 ms GPU budget per frame, or in slow motion where the device cannot.
    let scene = SceneDescription::dam_break(Some(particles));
    App::new()
        .add_plugins(DefaultPlugins.set(WindowPlugin {
            primary_window: Some(Window { title: "bevy_adaptive_sph: dam break".into(), resolution: (1280, 720).into(), ..default() }),
            ..default()
        }))
        .add_plugins((AdaptiveSphPlugins, EguiPlugin::default(), SphEguiPlugin::default()))
        .insert_resource(scene.sph.clone())
        .insert_resource(scene.adaptive.clone())
        .insert_resource(ClearColor(Color::srgb(0.06, 0.07, 0.09)))
        .add_systems(Startup, move |commands: Commands, meshes: ResMut<Assets<Mesh>>, materials: ResMut<Assets<StandardMaterial>>| {
            setup(commands, meshes, materials, &scene)
        })
        .add_systems(Update, orbit_camera)
        .run();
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

fn setup(mut commands: Commands, mut meshes: ResMut<Assets<Mesh>>, mut materials: ResMut<Assets<StandardMaterial>>, scene: &SceneDescription) {
    commands.spawn(scene.domain);
    for block in &scene.blocks {
        commands.spawn(*block);
    }
    let size = scene.domain.max - scene.domain.min;
    let centre = 0.5 * (scene.domain.min + scene.domain.max);
    // The tank: a floor and a back wall.
    let grey = materials.add(StandardMaterial { base_color: Color::srgb(0.35, 0.36, 0.38), perceptual_roughness: 0.9, ..default() });
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(size.x * 1.1, size.z * 1.6))),
        MeshMaterial3d(grey.clone()),
        Transform::from_xyz(centre.x, scene.domain.min.y, centre.z),
    ));
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::new(size.x * 1.1, size.y, 0.002))),
        MeshMaterial3d(grey),
        Transform::from_xyz(centre.x, centre.y, scene.domain.min.z - 0.001),
    ));
    commands.spawn((DirectionalLight { illuminance: 8_000.0, ..default() }, Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
    // Looking at the water column from the front right, the tank running off to the right (the
    // panel sits on the right edge of the window).
    let column = scene.blocks[0].max * Vec3::new(1.6, 0.5, 0.5);
    let orbit = Orbit { target: column + Vec3::new(0.12 * size.x, 0.0, 0.0), distance: 0.75 * size.x, yaw: 0.45, pitch: 0.32 };
    commands.spawn((Camera3d::default(), Tonemapping::None, orbit.transform(), orbit));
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
