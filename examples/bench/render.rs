//! `bench --render`: the cost of the fluid's draw (issue 4). For each scene the simulation runs,
//! pauses, and frames are timed with the fluid's proxy visible and hidden (each frame waits for the
//! device); the difference is the metaball pass. The render grid is built in both, so it is not in
//! the difference: its GPU time is measured separately on the same state.

use std::time::Instant;

use bevy::prelude::*;
use bevy::render::RenderApp;
use bevy_adaptive_sph::params::MetaballParams;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::{capture_frame, framing_camera, headless_app, rgba8, spawn_offscreen_camera};
use bevy_adaptive_sph::render::plugin::RenderFluid;
use bevy_adaptive_sph::sim::render::RenderSph;

const FRAMES: u32 = 6;
const SIZES: [(u32, u32); 2] = [(640, 360), (1280, 720)];

struct Measured {
    scene: String,
    size: (u32, u32),
    particles: u32,
    surface: u32,
    items: u32,
    covered: f64,
    visible_ms: f64,
    hidden_ms: f64,
    grid_ms: f64,
    grid_bytes: u64,
    cell: f32,
}

struct Bench {
    app: App,
    cameras: Vec<(Entity, Handle<Image>)>,
}

impl Bench {
    fn new(scene: &SceneDescription, metaball: MetaballParams, camera: Transform) -> Result<Self, String> {
        let (mut app, _) = headless_app(bevy::log::Level::WARN).map_err(|e| e.to_string())?;
        app.insert_resource(scene.sph.clone())
            .insert_resource(scene.adaptive.clone())
            .insert_resource(metaball)
            .insert_resource(SimulationControl { stats_interval: 1, ..SimulationControl::fixed(10) });
        app.world_mut().spawn(scene.domain);
        for block in &scene.blocks {
            app.world_mut().spawn(*block);
        }
        app.world_mut().spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
        let cameras = SIZES
            .iter()
            .map(|&(w, h)| {
                let (e, image) = spawn_offscreen_camera(app.world_mut(), UVec2::new(w, h), camera, Color::BLACK);
                app.world_mut().get_mut::<Camera>(e).expect("camera").is_active = false;
                (e, image)
            })
            .collect();
        app.finish();
        app.cleanup();
        Ok(Self { app, cameras })
    }

    /// Runs until `steps` steps are done, then pauses.
    fn simulate(&mut self, steps: u64) {
        while self.app.world().resource::<FluidStats>().step < steps {
            self.app.update();
        }
        self.app.world_mut().resource_mut::<SimulationControl>().paused = true;
        for _ in 0..3 {
            self.app.update();
        }
    }

    fn wait(&self) {
        let render = self.app.sub_app(RenderApp).world();
        if let Some(ctx) = render.resource::<RenderSph>().context() {
            let _ = ctx.device.poll(wgpu::PollType::wait_indefinitely());
        }
    }

    /// Average milliseconds per frame, each frame waited for.
    fn frame_ms(&mut self) -> f64 {
        for _ in 0..2 {
            self.app.update();
            self.wait();
        }
        let start = Instant::now();
        for _ in 0..FRAMES {
            self.app.update();
            self.wait();
        }
        start.elapsed().as_secs_f64() * 1e3 / FRAMES as f64
    }

    fn set_fluid_visible(&mut self, visible: bool) {
        let world = self.app.world_mut();
        let surface = world.query_filtered::<Entity, With<FluidSurface>>().single(world).expect("fluid surface");
        world.entity_mut(surface).insert(if visible { Visibility::Inherited } else { Visibility::Hidden });
    }

    /// The render grid's build alone, on the device, waited for: milliseconds per build, items,
    /// the grid's bytes and its cell edge (m).
    fn grid_ms(&self) -> (f64, u32, u64, f32) {
        let render = self.app.sub_app(RenderApp).world();
        let ctx = render.resource::<RenderSph>().context().expect("context");
        let grid = render.resource::<RenderFluid>().grid().expect("render grid");
        let start = Instant::now();
        for _ in 0..FRAMES {
            let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:bench:render-grid") });
            grid.encode(&mut encoder);
            ctx.queue.submit([encoder.finish()]);
            let _ = ctx.device.poll(wgpu::PollType::wait_indefinitely());
        }
        (start.elapsed().as_secs_f64() * 1e3 / FRAMES as f64, grid.read_counts(ctx).0, grid.bytes(), grid.uniform.cell)
    }

    fn measure(&mut self, name: &str) -> Vec<Measured> {
        let stats = *self.app.world().resource::<FluidStats>();
        let (grid_ms, items, grid_bytes, cell) = self.grid_ms();
        let mut rows = Vec::new();
        for (k, &size) in SIZES.iter().enumerate() {
            let (camera, image) = self.cameras[k].clone();
            self.app.world_mut().get_mut::<Camera>(camera).expect("camera").is_active = true;
            self.set_fluid_visible(true);
            let covered = capture_frame(&mut self.app, image.clone(), 20)
                .and_then(|i| rgba8(&i))
                .map(|(w, h, px)| px.chunks(4).filter(|p| p[0] > 3 || p[1] > 3 || p[2] > 3).count() as f64 / (w * h) as f64)
                .unwrap_or(f64::NAN);
            let visible_ms = self.frame_ms();
            self.set_fluid_visible(false);
            let hidden_ms = self.frame_ms();
            self.app.world_mut().get_mut::<Camera>(camera).expect("camera").is_active = false;
            eprintln!("    {name} {}x{}: {visible_ms:.1} ms with the fluid, {hidden_ms:.1} ms without", size.0, size.1);
            rows.push(Measured {
                scene: name.to_string(),
                size,
                particles: stats.particles,
                surface: stats.surface,
                items,
                covered,
                visible_ms,
                hidden_ms,
                grid_ms,
                grid_bytes,
                cell,
            });
        }
        self.set_fluid_visible(true);
        rows
    }
}

/// A tank filled to `depth` over its whole floor, fixed sampling at `dx`.
fn tank(depth: f32, dx: f32) -> SceneDescription {
    let mut scene = SceneDescription::hydrostatic(Some(1000));
    scene.name = format!("tank-{:.0}cm", depth * 100.0);
    scene.domain = FluidDomain { min: Vec3::ZERO, max: Vec3::new(0.3, 0.45, 0.3), cell_size: dx / 2.5 };
    scene.blocks[0].min = Vec3::ZERO;
    scene.blocks[0].max = Vec3::new(0.3, depth, 0.3);
    scene.blocks[0] = scene.blocks[0].with_spacing(dx);
    scene.adaptive.enabled = false;
    scene
}

pub fn run(quick: bool) -> Result<(), String> {
    let mut rows = Vec::new();
    let steps = if quick { 40 } else { 200 };
    for particles in [8_000u32, 20_000] {
        let scene = SceneDescription::dam_break(Some(particles));
        let camera = framing_camera(&FluidDomain { min: Vec3::ZERO, max: scene.blocks[0].max * Vec3::new(2.0, 1.1, 1.0), cell_size: 1.0 }, 16.0 / 9.0);
        eprintln!("  render: dam break {particles}, {steps} steps ...");
        let mut bench = Bench::new(&scene, MetaballParams::default(), camera)?;
        bench.simulate(steps);
        rows.extend(bench.measure(&format!("dam_break-{particles}")));
    }
    // The 8,000-particle dam break in a box 16 times as long along each axis (a level 4,096 times
    // the tank's volume), seen from the same place: the render grid's memory and build follow the
    // particles, and its cells keep their size (its table is hashed, not dense over the box).
    {
        let mut scene = SceneDescription::dam_break(Some(8_000));
        let tank = scene.domain;
        scene.domain.max = scene.domain.min + scene.domain.extent() * 16.0;
        let camera = framing_camera(&FluidDomain { min: Vec3::ZERO, max: scene.blocks[0].max * Vec3::new(2.0, 1.1, 1.0), cell_size: 1.0 }, 16.0 / 9.0);
        eprintln!("  render: dam break 8000 in a box 4096 times the tank ({:?} m instead of {:?}), {steps} steps ...", scene.domain.extent(), tank.extent());
        let mut bench = Bench::new(&scene, MetaballParams::default(), camera)?;
        bench.simulate(steps);
        rows.extend(bench.measure("dam_break-8000-in-4096x").into_iter().take(1));
    }
    // The same free surface over 6x the inner particles: a shallow and a deep tank, each seen from
    // the same place relative to its surface.
    for wall_contact in [false, true] {
        for depth in [0.05f32, 0.3] {
            let above = Transform::from_xyz(0.15, depth + 0.4, 0.62).looking_at(Vec3::new(0.15, depth - 0.1, 0.12), Vec3::Y);
            let scene = tank(depth, 0.006);
            eprintln!("  render: {} ({} particles), wall contact {wall_contact} ...", scene.name, scene.particle_count());
            let metaball = MetaballParams { draw_wall_contact: wall_contact, ..default() };
            let mut bench = Bench::new(&scene, metaball, above)?;
            bench.simulate(2);
            let name = format!("{}{}", scene.name, if wall_contact { "+walls" } else { "" });
            rows.extend(bench.measure(&name).into_iter().take(1));
        }
    }
    println!();
    println!("| scene | size | particles | surface | drawn metaballs | covered | frame with fluid (ms) | without (ms) | metaball pass (ms) | render grid (ms) | render grid (MiB) | render cell (mm) |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {}x{} | {} | {} | {} | {:.1}% | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} | {:.1} |",
            r.scene,
            r.size.0,
            r.size.1,
            r.particles,
            r.surface,
            r.items,
            100.0 * r.covered,
            r.visible_ms,
            r.hidden_ms,
            r.visible_ms - r.hidden_ms,
            r.grid_ms,
            r.grid_bytes as f64 / (1u64 << 20) as f64,
            1e3 * r.cell
        );
    }
    Ok(())
}
