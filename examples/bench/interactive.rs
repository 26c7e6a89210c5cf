//! `bench --interactive`: the water as an interactive app shows it (issue 12, "with a window on a
//! GPU it runs in real time"). The adaptive dam break at 8,000 and 20,000 particles runs in a Bevy
//! app with `AdaptiveSphPlugins` and the default `SimulationControl` (frame-budget pacing, real
//! time), its surface drawn every frame by a 1280x720 camera, for a fixed span of wall time. Each
//! frame waits for the device before the next one starts, as a window's present does when the GPU
//! is the bottleneck. Printed per scene and frame budget: frames per second (mean and the slowest
//! frame), steps per frame, the GPU time of a step, the mean time step and the real-time factor
//! (simulated seconds per wall second over the measured frames: 1 is real speed).
//!
//! The image is an offscreen texture, not a swapchain: the machines this project is lent a GPU on
//! have no display, and a window there runs only through GLX, which wgpu does not use. What the
//! present itself adds (a copy to the swapchain, vsync) is not measured. Pipelined rendering is
//! off (`headless_app`), so the main world and the render world do not overlap here as they do
//! in a windowed app: the frame times are, if anything, long.
//!
//! Two frame budgets run: the default (`SimulationControl::frame_budget_ms`, 4 ms, a quarter of a
//! 60 Hz frame) and 14 ms (most of a 60 Hz frame for the water), to tell a budget that holds the
//! water back from a device that cannot keep up.

use std::time::Instant;

use bevy::prelude::*;
use bevy::render::RenderApp;
use bevy_adaptive_sph::params::MetaballParams;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::{framing_camera, headless_app, spawn_offscreen_camera};
use bevy_adaptive_sph::sim::context::TIMESTAMP_FEATURES;
use bevy_adaptive_sph::sim::render::RenderSph;

/// The camera's image, a common window size.
const SIZE: (u32, u32) = (1280, 720);
/// The budgets compared (ms of GPU time per frame for the steps).
const BUDGETS_MS: [f32; 2] = [4.0, 14.0];
/// Wall time before the measurement (the pipelines are built, the pacing has settled).
const WARM_UP_S: f64 = 2.0;

pub struct Measured {
    pub scene: String,
    pub budget_ms: f32,
    pub timestamps: bool,
    pub frames: u64,
    pub wall_s: f64,
    pub slowest_frame_ms: f64,
    pub steps: u64,
    pub simulated_s: f64,
    pub particles: u32,
    /// The plugin's smoothed GPU time of one step at the end of the measured frames
    /// (`FluidStats::gpu_ms_per_step`, what the budget is spent against).
    pub gpu_ms_per_step: f32,
    pub solver: PressureSolver,
}

impl Measured {
    pub fn fps(&self) -> f64 {
        self.frames as f64 / self.wall_s
    }
    pub fn real_time_factor(&self) -> f64 {
        self.simulated_s / self.wall_s
    }
    pub fn steps_per_frame(&self) -> f64 {
        self.steps as f64 / self.frames.max(1) as f64
    }
    pub fn dt_ms(&self) -> f64 {
        1e3 * self.simulated_s / self.steps.max(1) as f64
    }
}

struct Interactive {
    app: App,
    device: String,
}

impl Interactive {
    fn new(scene: &SceneDescription, budget_ms: f32) -> Result<Self, String> {
        let (mut app, adapter) = headless_app(bevy::log::Level::WARN).map_err(|e| e.to_string())?;
        app.insert_resource(scene.sph.clone())
            .insert_resource(scene.adaptive.clone())
            .insert_resource(MetaballParams::default())
            .insert_resource(SimulationControl { frame_budget_ms: budget_ms, ..default() });
        scene.spawn(&mut app.world_mut().commands());
        app.world_mut().flush();
        app.world_mut().spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
        let aspect = SIZE.0 as f32 / SIZE.1 as f32;
        spawn_offscreen_camera(app.world_mut(), UVec2::new(SIZE.0, SIZE.1), framing_camera(&scene.domain, aspect), Color::srgb(0.56, 0.70, 0.84));
        app.finish();
        app.cleanup();
        Ok(Self { app, device: adapter.to_string() })
    }

    /// An error unless the simulation runs (or, before its first step, is still to be created).
    fn status(&self) -> Result<(), String> {
        let started = self.app.world().resource::<FluidStats>().step > 0;
        match self.app.world().resource::<SimulationStatus>() {
            SimulationStatus::Running => Ok(()),
            SimulationStatus::NoScene if !started => Ok(()),
            other => Err(format!("the simulation is not running: {other:?}")),
        }
    }

    /// Whether the plugin times its steps with timestamp queries (else the pacing reads the frame
    /// time).
    fn timestamps(&self) -> bool {
        let render = self.app.sub_app(RenderApp).world();
        render.resource::<RenderSph>().context().is_some_and(|ctx| ctx.device.features().contains(TIMESTAMP_FEATURES))
    }

    /// One frame, waited for on the device.
    fn frame(&mut self) -> Result<(), String> {
        self.app.update();
        let render = self.app.sub_app(RenderApp).world();
        if let Some(ctx) = render.resource::<RenderSph>().context() {
            ctx.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| format!("waiting for the device: {e}"))?;
        }
        self.status()
    }

    /// Pauses and runs frames until the statistics show the paused state (they are read back a
    /// frame or two late), so that the step and the time they give are those of now.
    /// Statistics are read back every frame meanwhile; the interval is restored for the
    /// measured frames.
    fn settle(&mut self) -> Result<FluidStats, String> {
        let interval = {
            let mut control = self.app.world_mut().resource_mut::<SimulationControl>();
            control.paused = true;
            std::mem::replace(&mut control.stats_interval, 1)
        };
        let mut last = u64::MAX;
        let mut same = 0;
        for _ in 0..60 {
            self.frame()?;
            let step = self.app.world().resource::<FluidStats>().step;
            same = if step == last { same + 1 } else { 0 };
            last = step;
            if same >= 4 {
                self.app.world_mut().resource_mut::<SimulationControl>().stats_interval = interval;
                return Ok(*self.app.world().resource::<FluidStats>());
            }
        }
        Err("the statistics did not settle after pausing".into())
    }

    fn measure(&mut self, name: &str, budget_ms: f32, wall_s: f64, solver: PressureSolver) -> Result<Measured, String> {
        // The scene is uploaded and the first steps taken.
        let start = Instant::now();
        while self.app.world().resource::<FluidStats>().step == 0 {
            if start.elapsed().as_secs_f64() > 300.0 {
                return Err("no step within 300 s".into());
            }
            self.frame()?;
        }
        let warm = Instant::now();
        while warm.elapsed().as_secs_f64() < WARM_UP_S {
            self.frame()?;
        }
        let before = self.settle()?;
        self.app.world_mut().resource_mut::<SimulationControl>().paused = false;
        let mut frames = 0u64;
        let mut slowest = 0.0f64;
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < wall_s {
            let t = Instant::now();
            self.frame()?;
            slowest = slowest.max(t.elapsed().as_secs_f64());
            frames += 1;
        }
        let wall = start.elapsed().as_secs_f64();
        let after = self.settle()?;
        Ok(Measured {
            scene: name.to_string(),
            budget_ms,
            timestamps: self.timestamps(),
            frames,
            wall_s: wall,
            slowest_frame_ms: 1e3 * slowest,
            steps: after.step - before.step,
            simulated_s: after.time - before.time,
            particles: after.particles,
            gpu_ms_per_step: after.gpu_ms_per_step,
            solver,
        })
    }
}

/// The measurements, `wall_s` seconds of frames each, and the device. With `json`, the file is
/// rewritten after each run (a run cut short keeps the rows before it).
pub fn run(wall_s: f64, json: Option<&str>) -> Result<(Vec<Measured>, String), String> {
    let mut rows = Vec::new();
    let mut device = String::new();
    for particles in [8_000u32, 20_000] {
        let scene = SceneDescription::dam_break(Some(particles));
        for budget in BUDGETS_MS {
            eprintln!("  interactive: dam break {particles}, {} solver, frame budget {budget} ms, {wall_s} s of {}x{} frames ...", scene.sph.solver, SIZE.0, SIZE.1);
            let mut app = Interactive::new(&scene, budget)?;
            if device.is_empty() {
                println!("device: {}", app.device);
                device = app.device.clone();
            }
            let row = app.measure(&format!("dam-break-{particles}"), budget, wall_s, scene.sph.solver)?;
            eprintln!(
                "    {:.1} frames/s (slowest {:.0} ms), {:.1} steps/frame, {:.3} GPU ms/step, dt {:.3} ms, {} particles, real time x {:.5}",
                row.fps(),
                row.slowest_frame_ms,
                row.steps_per_frame(),
                row.gpu_ms_per_step,
                row.dt_ms(),
                row.particles,
                row.real_time_factor()
            );
            rows.push(row);
            if let Some(path) = json {
                std::fs::write(path, self::json(&rows, &device)).map_err(|e| format!("cannot write {path}: {e}"))?;
            }
        }
    }
    println!();
    println!("| scene | solver | frame budget (ms) | timestamps | frames/s | slowest frame (ms) | steps/frame | GPU ms/step | dt (ms) | particles | real time x |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {:.1} | {:.0} | {:.1} | {:.3} | {:.3} | {} | {:.5} |",
            r.scene,
            r.solver,
            r.budget_ms,
            if r.timestamps { "yes" } else { "no" },
            r.fps(),
            r.slowest_frame_ms,
            r.steps_per_frame(),
            r.gpu_ms_per_step,
            r.dt_ms(),
            r.particles,
            r.real_time_factor()
        );
    }
    Ok((rows, device))
}

/// The rows as JSON (the bench's style: one object per row).
pub fn json(rows: &[Measured], device: &str) -> String {
    let entries: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "  {{\"name\": \"{}\", \"solver\": \"{}\", \"device\": \"{}\", \"width\": {}, \"height\": {}, \"frame_budget_ms\": {}, \"timestamps\": {}, \"frames\": {}, \"wall_s\": {:.3}, \"frames_per_s\": {:.3}, \"slowest_frame_ms\": {:.2}, \"steps\": {}, \"steps_per_frame\": {:.3}, \"gpu_ms_per_step\": {:.4}, \"dt_ms\": {:.5}, \"particles\": {}, \"simulated_s\": {:.5}, \"real_time_factor\": {:.5}}}",
                r.scene,
                r.solver,
                device.replace('"', "'"),
                SIZE.0,
                SIZE.1,
                r.budget_ms,
                r.timestamps,
                r.frames,
                r.wall_s,
                r.fps(),
                r.slowest_frame_ms,
                r.steps,
                r.steps_per_frame(),
                r.gpu_ms_per_step,
                r.dt_ms(),
                r.particles,
                r.simulated_s,
                r.real_time_factor()
            )
        })
        .collect();
    format!("[\n{}\n]\n", entries.join(",\n"))
}
