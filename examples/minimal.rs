//! The shortest integration: the plugin, a domain, a block of water, a camera and a light.
//!
//! ```text
//! cargo run --release --features window --example minimal               # a window
//! cargo run --release --features window --example minimal -- --frames 30 # headless: 30 frames
//! ```

use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::prelude::*;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::windowless_plugins;

fn main() -> AppExit {
    let mut app = App::new();
    match headless_frames() {
        // Without a window: no winit, a plain loop that stops after the frames.
        Some(frames) => {
            app.add_plugins(windowless_plugins())
            .add_plugins(bevy::app::ScheduleRunnerPlugin::run_loop(std::time::Duration::ZERO))
            // A headless run is a check: the same steps every time (windows pace to real time).
            .insert_resource(SimulationControl::fixed(4))
            .add_systems(Last, move |mut n: Local<u32>, stats: Res<FluidStats>, status: Res<SimulationStatus>, mut exit: MessageWriter<AppExit>| {
                *n += 1;
                if *n >= frames {
                    println!("minimal: {frames} frames, {:?}, step {}, {} particles", *status, stats.step, stats.particles);
                    let ok = *status == SimulationStatus::Running && stats.step > 0;
                    exit.write(if ok { AppExit::Success } else { AppExit::error() });
                }
            });
        }
        None => {
            app.add_plugins(DefaultPlugins);
        }
    }
    app.add_plugins(AdaptiveSphPlugins).add_systems(Startup, setup).run()
}

fn setup(mut commands: Commands) {
    // 2 cm between particles, bucket cells 2.5 times finer (the bucket size bounds epsilon_m by
    // Eq 9: this lets surface particles split once).
    let dx = 0.02;
    commands.spawn(FluidDomain { cell_size: dx / 2.5, ..FluidDomain::new(Vec3::ZERO, Vec3::new(0.8, 0.5, 0.3)) });
    commands.spawn(FluidBlock::new(Vec3::ZERO, Vec3::new(0.24, 0.4, 0.3)).with_spacing(dx));
    commands.spawn((
        Camera3d::default(),
        // The crate builds Bevy without the tone-mapping lookup tables.
        Tonemapping::None,
        Transform::from_xyz(0.55, 0.55, 1.3).looking_at(Vec3::new(0.35, 0.15, 0.15), Vec3::Y),
    ));
    commands.spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.0).looking_at(Vec3::ZERO, Vec3::Y)));
}

/// `--frames N` on the command line.
fn headless_frames() -> Option<u32> {
    let args: Vec<String> = std::env::args().collect();
    let i = args.iter().position(|a| a == "--frames")?;
    args.get(i + 1).and_then(|n| n.parse().ok())
}
