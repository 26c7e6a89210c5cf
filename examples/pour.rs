//! A nozzle filling a basin: a `FluidEmitter` pours water (emitted on the GPU) onto a ball lying
//! in a shallow puddle (a `FluidCollider`, drawn with a mesh of its own; the fluid's force on it is
//! in its `FluidForces`). The basin's walls are the domain's. With the `avian` feature a crate
//! (400 kg/m^3) floats on the puddle, an avian rigid body coupled by `SphAvianPlugin`, pushed by
//! the stream.
//!
//! ```text
//! cargo run --release --features window --example pour               # a window
//! cargo run --release --features window --example pour -- --frames 60 # headless: 60 frames
//! cargo run --release --features window,avian --example pour         # with the floating crate
//! ```

use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::prelude::*;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::windowless_plugins;

const DX: f32 = 0.012;

fn main() -> AppExit {
    let mut app = App::new();
    match frames_arg() {
        Some(frames) => {
            app.add_plugins(windowless_plugins())
            .add_plugins(bevy::app::ScheduleRunnerPlugin::run_loop(std::time::Duration::ZERO))
            // A headless run is a check: the same steps every time (windows pace to real time).
            .insert_resource(SimulationControl::fixed(4))
            .add_systems(Last, move |mut n: Local<u32>, mut first: Local<Option<u32>>, stats: Res<FluidStats>, status: Res<SimulationStatus>, mut exit: MessageWriter<AppExit>| {
                *n += 1;
                if first.is_none() && stats.particles > 0 {
                    *first = Some(stats.particles);
                }
                if *n >= frames {
                    let start = first.unwrap_or(0);
                    println!("pour: {frames} frames, {:?}, step {}, particles {start} -> {}", *status, stats.step, stats.particles);
                    let ok = *status == SimulationStatus::Running && stats.particles > start;
                    exit.write(if ok { AppExit::Success } else { AppExit::error() });
                }
            });
        }
        None => {
            app.add_plugins(DefaultPlugins);
        }
    }
    // Fixed sampling keeps the particle count equal to what was poured.
    app.add_plugins(AdaptiveSphPlugins)
        .insert_resource(AdaptiveParams { enabled: false, ..default() })
        .insert_resource(SphParams { speed_of_sound: 25.0, ..default() })
        .add_systems(Startup, setup);
    #[cfg(feature = "avian")]
    app.add_plugins((avian3d::prelude::PhysicsPlugins::default(), SphAvianPlugin::default())).add_systems(Startup, floating_crate);
    app.run()
}

/// A crate floating on the puddle (an avian body and a `FluidCollider` of the same shape), and
/// the basin's floor and walls for avian (the fluid's are the domain's).
#[cfg(feature = "avian")]
fn floating_crate(mut commands: Commands, mut meshes: ResMut<Assets<Mesh>>, mut materials: ResMut<Assets<StandardMaterial>>) {
    use avian3d::prelude::{Collider, ColliderDensity, RigidBody};
    let basin = BASIN;
    let t = 0.05;
    let walls = [
        (Vec3::new(basin.x + 2.0 * t, t, basin.z + 2.0 * t), Vec3::new(0.5 * basin.x, -0.5 * t, 0.5 * basin.z)),
        (Vec3::new(t, basin.y, basin.z), Vec3::new(-0.5 * t, 0.5 * basin.y, 0.5 * basin.z)),
        (Vec3::new(t, basin.y, basin.z), Vec3::new(basin.x + 0.5 * t, 0.5 * basin.y, 0.5 * basin.z)),
        (Vec3::new(basin.x, basin.y, t), Vec3::new(0.5 * basin.x, 0.5 * basin.y, -0.5 * t)),
        (Vec3::new(basin.x, basin.y, t), Vec3::new(0.5 * basin.x, 0.5 * basin.y, basin.z + 0.5 * t)),
    ];
    for (size, at) in walls {
        commands.spawn((RigidBody::Static, Collider::cuboid(size.x, size.y, size.z), Transform::from_translation(at)));
    }
    let half = Vec3::new(0.04, 0.025, 0.04);
    let shape = ColliderShape::Cuboid { half_extents: half };
    commands.spawn((
        RigidBody::Dynamic,
        avian_collider(&shape),
        ColliderDensity(400.0),
        FluidCollider::new(shape),
        Mesh3d(meshes.add(Cuboid::from_size(2.0 * half))),
        MeshMaterial3d(materials.add(StandardMaterial { base_color: Color::srgb(0.6, 0.45, 0.25), ..default() })),
        Transform::from_xyz(0.38, 0.05, 0.15),
    ));
}

/// The basin (the fluid's domain), from the origin (m).
const BASIN: Vec3 = Vec3::new(0.5, 0.4, 0.3);

fn setup(mut commands: Commands, mut meshes: ResMut<Assets<Mesh>>, mut materials: ResMut<Assets<StandardMaterial>>) {
    let basin = BASIN;
    commands.spawn(FluidDomain { cell_size: DX / 2.5, ..FluidDomain::new(Vec3::ZERO, basin) });
    // A puddle on the floor, and the nozzle above one corner pouring down and across.
    commands.spawn(FluidBlock::new(Vec3::ZERO, Vec3::new(basin.x, 0.03, basin.z)).with_spacing(DX));
    commands.spawn(FluidEmitter::new(Vec3::new(0.12, 0.3, 0.15), Vec3::new(0.6, -1.2, 0.0), 0.03, DX));
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(basin.x * 1.4, basin.z * 1.4))),
        MeshMaterial3d(materials.add(StandardMaterial { base_color: Color::srgb(0.35, 0.36, 0.38), ..default() })),
        Transform::from_xyz(0.5 * basin.x, 0.0, 0.5 * basin.z),
    ));
    // The ball under the stream: the collider the water flows around, and a mesh to see it by.
    let ball = 0.05;
    commands.spawn((
        FluidCollider::new(ColliderShape::Sphere { radius: ball }),
        Mesh3d(meshes.add(Sphere::new(ball).mesh().uv(32, 16))),
        MeshMaterial3d(materials.add(StandardMaterial { base_color: Color::srgb(0.75, 0.35, 0.2), ..default() })),
        Transform::from_xyz(0.21, 0.04, 0.15),
    ));
    commands.spawn((
        Camera3d::default(),
        // The crate builds Bevy without the tone-mapping lookup tables.
        Tonemapping::None,
        Transform::from_xyz(0.75, 0.55, 0.85).looking_at(Vec3::new(0.25, 0.1, 0.15), Vec3::Y),
    ));
    commands.spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.0).looking_at(Vec3::ZERO, Vec3::Y)));
}

/// `--frames N` on the command line.
fn frames_arg() -> Option<u32> {
    let args: Vec<String> = std::env::args().collect();
    let i = args.iter().position(|a| a == "--frames")?;
    args.get(i + 1).and_then(|n| n.parse().ok())
}
