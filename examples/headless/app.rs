//! The runner's rendering backend: the scene in a headless Bevy app with `AdaptiveSphPlugins`
//! (one step per frame), the tank (floor, walls) against a sky-blue backdrop, an offscreen camera
//! that is switched on only for the frames written to `frame_<step>.png`, and the statistics read
//! from the render world's simulation.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use bevy::prelude::*;
use bevy::render::RenderApp;
use bevy_adaptive_sph::params::MetaballParams;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::{framing_camera, headless_app, request_frame, rgba8, spawn_offscreen_camera, FrameSlot};
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::{GpuSimulation, GpuStepState};
use bevy_adaptive_sph::sim::render::RenderSph;

/// What to draw.
pub struct RenderOptions {
    pub every: u64,
    pub size: (u32, u32),
    pub camera: Option<([f32; 3], [f32; 3])>,
    pub precision: Precision,
}

pub struct AppBackend {
    app: App,
    camera: Entity,
    image: Handle<Image>,
    every: u64,
    dir: PathBuf,
    pending: Vec<(u64, FrameSlot)>,
    pub frames_written: u64,
    pub adapter: String,
    pub precision: Precision,
}

impl AppBackend {
    pub fn new(scene: &SceneDescription, metaball: &MetaballParams, options: &RenderOptions, dir: &Path) -> Result<Self, String> {
        let (mut app, adapter) = headless_app(bevy::log::Level::WARN).map_err(|e| e.to_string())?;
        app.insert_resource(scene.sph.clone())
        .insert_resource(scene.adaptive.clone())
        .insert_resource(metaball.clone())
        // Read when the plugin is finished (below): the pipeline set is compiled for it.
        .insert_resource(options.precision)
        // Paused until the first statistics row (step 0) is written.
        .insert_resource(SimulationControl { paused: true, stats: false, adaptive_recording: false, ..SimulationControl::fixed(1) });
        // The domain, blocks, colliders, emitters and drains as entities.
        scene.spawn(&mut app.world_mut().commands());
        app.world_mut().flush();
        // The runner poses moving colliders itself, at its own time before each step (the
        // plugin's FluidColliderPath follows FluidStats::time, which this backend does not read
        // back).
        let world = app.world_mut();
        let paths: Vec<(Entity, FluidColliderPath)> = world.query::<(Entity, &FluidColliderPath)>().iter(world).map(|(e, p)| (e, *p)).collect();
        for (entity, path) in paths {
            world.entity_mut(entity).remove::<FluidColliderPath>().insert(RunnerPath(path));
        }
        // Floating bodies need the fluid's forces, which this backend does not read back (its
        // statistics are the runner's): they are held still, and said so.
        let bodies: Vec<Entity> = world.query_filtered::<Entity, With<FluidFloatingBody>>().iter(world).collect();
        if !bodies.is_empty() {
            eprintln!("warning: rendered runs (--render-every) hold the scene's {} floating bodies still (their forces are not read back); run without --render-every to move them (bodies.csv)", bodies.len());
        }
        for entity in bodies {
            world.entity_mut(entity).remove::<FluidFloatingBody>();
        }
        app.world_mut().spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
        spawn_tank(app.world_mut(), &scene.domain);
        let (w, h) = options.size;
        let transform = match options.camera {
            Some((eye, target)) => Transform::from_translation(Vec3::from(eye)).looking_at(Vec3::from(target), Vec3::Y),
            None => framing_camera(&scene.domain, w as f32 / h as f32),
        };
        // A sky-blue backdrop.
        let (camera, image) = spawn_offscreen_camera(app.world_mut(), UVec2::new(w, h), transform, Color::srgb(0.56, 0.70, 0.84));
        app.world_mut().get_mut::<Camera>(camera).expect("camera").is_active = false;
        app.finish();
        app.cleanup();
        let mut backend = Self { app, camera, image, every: options.every, dir: dir.to_path_buf(), pending: Vec::new(), frames_written: 0, adapter: adapter.to_string(), precision: options.precision };
        // The first frames upload the scene and create the simulation.
        for _ in 0..3 {
            backend.app.update();
        }
        backend.check_status()?;
        backend.with_sim(|_, _| ())?;
        backend.app.world_mut().resource_mut::<SimulationControl>().paused = false;
        Ok(backend)
    }

    fn check_status(&self) -> Result<(), String> {
        match self.app.world().resource::<SimulationStatus>() {
            SimulationStatus::Running => Ok(()),
            SimulationStatus::Diverged(reason) => Err(format!("{reason}; the plugin stopped and put its last good state back")),
            other => Err(format!("the simulation is not running: {other:?}")),
        }
    }

    /// Calls `f` with the render world's simulation.
    pub fn with_sim<T>(&self, f: impl FnOnce(&GpuContext, &GpuSimulation) -> T) -> Result<T, String> {
        let sph = self.app.sub_app(RenderApp).world().resource::<RenderSph>();
        match (sph.context(), sph.simulation()) {
            (Some(ctx), Some(sim)) => Ok(f(ctx, sim)),
            _ => Err("no simulation in the render world".into()),
        }
    }

    pub fn state(&self) -> Result<GpuStepState, String> {
        self.with_sim(|ctx, sim| sim.read_state(ctx))
    }

    /// Puts the moving colliders at their pose at simulated time `t`.
    pub fn pose_colliders(&mut self, t: f64) {
        let world = self.app.world_mut();
        for (path, mut transform, mut velocity) in world.query::<(&RunnerPath, &mut Transform, &mut FluidColliderVelocity)>().iter_mut(world) {
            let (offset, linear) = path.0.motion.at(t);
            transform.translation = path.0.rest + offset;
            velocity.linear = linear;
        }
    }

    /// One frame: one step, and the frame written when the step is a multiple of `every`.
    pub fn step(&mut self, step: u64) -> Result<GpuStepState, String> {
        let capture = step.is_multiple_of(self.every);
        if capture {
            self.set_camera(true);
            let slot = request_frame(self.app.world_mut(), self.image.clone());
            self.pending.push((step, slot));
        }
        self.app.update();
        if capture {
            self.set_camera(false);
        }
        self.check_status()?;
        let state = self.state()?;
        if (state.step as u64) < step {
            // The plugin put its last good state back (a readback found a fault): its status says
            // why a frame or two later.
            self.app.world_mut().resource_mut::<SimulationControl>().paused = true;
            for _ in 0..8 {
                self.app.update();
                self.check_status()?;
            }
        }
        if state.step as u64 != step {
            return Err(format!("the app was expected at step {step}, it is at step {}", state.step));
        }
        self.write_frames()?;
        Ok(state)
    }

    /// Pauses and runs frames until every requested frame is written.
    pub fn finish(&mut self) -> Result<(), String> {
        self.app.world_mut().resource_mut::<SimulationControl>().paused = true;
        for _ in 0..20 {
            if self.pending.is_empty() {
                return Ok(());
            }
            self.app.update();
            self.write_frames()?;
        }
        Err(format!("{} frames were requested but never captured", self.pending.len()))
    }

    fn set_camera(&mut self, active: bool) {
        self.app.world_mut().get_mut::<Camera>(self.camera).expect("camera").is_active = active;
    }

    fn write_frames(&mut self) -> Result<(), String> {
        let mut still = Vec::new();
        for (step, slot) in self.pending.drain(..) {
            match slot.take() {
                Some(image) => {
                    let (w, h, rgba) = rgba8(&image).ok_or("a captured frame is not RGBA8")?;
                    let path = self.dir.join(format!("frame_{step:06}.png"));
                    write_png(&path, w, h, &rgba)?;
                    self.frames_written += 1;
                }
                None => still.push((step, slot)),
            }
        }
        self.pending = still;
        Ok(())
    }
}

/// The tank as a person would show it: a grey floor under the domain (a little larger than it),
/// the back and far side walls opaque, the near side wall as faint glass (the camera looks in
/// from the front, above the +x end), so the frames show where the water is held.
fn spawn_tank(world: &mut World, domain: &FluidDomain) {
    use std::f32::consts::FRAC_PI_2;
    let size = domain.max - domain.min;
    let centre = 0.5 * (domain.min + domain.max);
    let mut meshes = world.resource_mut::<Assets<Mesh>>();
    let floor = meshes.add(Plane3d::default().mesh().size(1.2 * size.x, 1.2 * size.z));
    let back = meshes.add(Plane3d::default().mesh().size(size.x, size.y));
    let side = meshes.add(Plane3d::default().mesh().size(size.y, size.z));
    let mut materials = world.resource_mut::<Assets<StandardMaterial>>();
    let floor_material = materials.add(StandardMaterial { base_color: Color::srgb(0.35, 0.36, 0.38), perceptual_roughness: 0.9, ..default() });
    let wall = materials.add(StandardMaterial { base_color: Color::srgb(0.48, 0.52, 0.56), perceptual_roughness: 0.8, ..default() });
    let glass = materials.add(StandardMaterial {
        base_color: Color::srgba(0.75, 0.85, 0.95, 0.18),
        alpha_mode: AlphaMode::Blend,
        cull_mode: None,
        double_sided: true,
        perceptual_roughness: 0.1,
        ..default()
    });
    world.spawn((Mesh3d(floor), MeshMaterial3d(floor_material), Transform::from_xyz(centre.x, domain.min.y, centre.z)));
    // Plane3d faces +y: turned to face +z (back wall), +x (far side) and -x (near side).
    world.spawn((
        Mesh3d(back),
        MeshMaterial3d(wall.clone()),
        Transform::from_xyz(centre.x, centre.y, domain.min.z).with_rotation(Quat::from_rotation_x(FRAC_PI_2)),
    ));
    world.spawn((
        Mesh3d(side.clone()),
        MeshMaterial3d(wall),
        Transform::from_xyz(domain.min.x, centre.y, centre.z).with_rotation(Quat::from_rotation_z(-FRAC_PI_2)),
    ));
    world.spawn((Mesh3d(side), MeshMaterial3d(glass), Transform::from_xyz(domain.max.x, centre.y, centre.z).with_rotation(Quat::from_rotation_z(FRAC_PI_2))));
}

fn write_png(path: &Path, w: u32, h: u32, rgba: &[u8]) -> Result<(), String> {
    let file = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), w, h);
    encoder.set_color(png::ColorType::Rgba);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut writer| writer.write_image_data(rgba))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// A moving collider the runner poses (see [`AppBackend::new`]).
#[derive(Component)]
struct RunnerPath(FluidColliderPath);
