//! The metaball material in a headless app, rendered to an image on lavapipe (tier 4 of docs/architecture.md,
//! issue 4): fluid pixels where the particles are, depth against the scene's objects, the debug
//! view's colours. Every test prints its measured fractions next to its thresholds.

use bevy::prelude::*;
use bevy::render::RenderApp;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::render::offscreen::{capture_frame, framing_camera, rgba8, spawn_offscreen_camera};
use bevy_adaptive_sph::render::plugin::RenderFluid;
use bevy_adaptive_sph::sim::render::RenderSph;

use super::app::headless_app;
use super::common::wcsph;

const W: u32 = 320;
const H: u32 = 180;

/// A captured frame.
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Frame {
    fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = ((y * self.width + x) * 4) as usize;
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2], self.rgba[i + 3]]
    }

    /// Fraction of the pixels of `rect` (x0, y0, x1, y1; clamped) that satisfy `test`.
    fn fraction(&self, rect: [f32; 4], test: impl Fn([u8; 4]) -> bool) -> (f64, u32) {
        let x0 = rect[0].max(0.0) as u32;
        let y0 = rect[1].max(0.0) as u32;
        let x1 = (rect[2].min(self.width as f32 - 1.0)).max(0.0) as u32;
        let y1 = (rect[3].min(self.height as f32 - 1.0)).max(0.0) as u32;
        let (mut hit, mut all) = (0u32, 0u32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                all += 1;
                hit += test(self.pixel(x, y)) as u32;
            }
        }
        (hit as f64 / all.max(1) as f64, all)
    }

    fn count(&self, test: impl Fn(u32, u32, [u8; 4]) -> bool) -> u32 {
        let mut n = 0;
        for y in 0..self.height {
            for x in 0..self.width {
                n += test(x, y, self.pixel(x, y)) as u32;
            }
        }
        n
    }

    /// Writes the frame as a PNG under the target directory, for a person to look at.
    fn save(&self, name: &str) {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
        let path = dir.join(format!("{name}.png"));
        let file = std::fs::File::create(&path).expect("create png");
        let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), self.width, self.height);
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.write_header().and_then(|mut w| w.write_image_data(&self.rgba)).expect("write png");
        println!("  frame written to {}", path.display());
    }
}

/// The background is black; test cubes are pure unlit green; everything else drawn is fluid.
fn is_background(p: [u8; 4]) -> bool {
    p[0] < 4 && p[1] < 4 && p[2] < 4
}

fn is_cube(p: [u8; 4]) -> bool {
    p[0] < 8 && p[1] > 200 && p[2] < 8
}

fn is_fluid(p: [u8; 4]) -> bool {
    !is_background(p) && !is_cube(p)
}

/// A dam break of `particles` in a headless app with an offscreen camera framing the domain.
pub struct Scene {
    pub app: App,
    pub camera: Entity,
    pub image: Handle<Image>,
    pub scene: SceneDescription,
}

pub fn dam_break_scene(particles: u32, metaball: MetaballParams) -> Scene {
    let mut app = headless_app();
    let scene = wcsph(SceneDescription::dam_break(Some(particles)));
    app.insert_resource(scene.sph.clone())
        .insert_resource(scene.adaptive.clone())
        .insert_resource(metaball)
        .insert_resource(SimulationControl { stats_interval: 1, ..SimulationControl::fixed(5) });
    app.world_mut().spawn(scene.domain);
    app.world_mut().spawn(scene.blocks[0]);
    app.world_mut().spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
    let transform = framing_camera(&scene.domain, W as f32 / H as f32);
    let (camera, image) = spawn_offscreen_camera(app.world_mut(), UVec2::new(W, H), transform, Color::BLACK);
    app.finish();
    app.cleanup();
    Scene { app, camera, image, scene }
}

impl Scene {
    /// Runs `frames` frames of simulation, then pauses (so the particles stay where the frame
    /// shows them).
    pub fn run(&mut self, frames: u32) {
        for _ in 0..frames {
            self.app.update();
        }
        self.app.world_mut().resource_mut::<SimulationControl>().paused = true;
        for _ in 0..3 {
            self.app.update();
        }
        let status = self.app.world().resource::<SimulationStatus>().clone();
        assert_eq!(status, SimulationStatus::Running, "{status:?}");
    }

    pub fn capture(&mut self) -> Frame {
        let image = capture_frame(&mut self.app, self.image.clone(), 20).expect("no frame was captured in 20 frames");
        let (width, height, rgba) = rgba8(&image).expect("an RGBA8 frame");
        Frame { width, height, rgba }
    }

    /// The live particles, read from the render world's simulation.
    pub fn particles(&self) -> Vec<Particle> {
        let render = self.app.sub_app(RenderApp).world();
        let sph = render.resource::<RenderSph>();
        let (Some(ctx), Some(sim)) = (sph.context(), sph.simulation()) else { panic!("no simulation in the render world") };
        sim.read_particles(ctx, 0)
    }

    /// Items in the render grid and dropped entries of the last build.
    pub fn grid_counts(&self) -> (u32, u32, u32) {
        let render = self.app.sub_app(RenderApp).world();
        let sph = render.resource::<RenderSph>();
        let grid = render.resource::<RenderFluid>().grid().expect("a render grid");
        grid.read_counts(sph.context().expect("context"))
    }

    /// Viewport position of a world point (pixels, y down).
    pub fn project(&mut self, x: Vec3) -> Option<Vec2> {
        let world = self.app.world_mut();
        let mut q = world.query::<(&Camera, &GlobalTransform)>();
        let (camera, transform) = q.get(world, self.camera).expect("camera");
        camera.world_to_viewport(transform, x).ok()
    }

    /// Screen-space bounds of points (x0, y0, x1, y1).
    pub fn bounds(&mut self, points: impl Iterator<Item = Vec3>) -> [f32; 4] {
        let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
        for p in points {
            if let Some(v) = self.project(p) {
                b = [b[0].min(v.x), b[1].min(v.y), b[2].max(v.x), b[3].max(v.y)];
            }
        }
        b
    }

    /// Spawns an unlit pure-green cube.
    pub fn spawn_cube(&mut self, centre: Vec3, size: f32) -> Entity {
        let world = self.app.world_mut();
        let mesh = world.resource_mut::<Assets<Mesh>>().add(Cuboid::from_length(size));
        let material = world.resource_mut::<Assets<StandardMaterial>>().add(StandardMaterial { base_color: Color::srgb(0.0, 1.0, 0.0), unlit: true, ..default() });
        world.spawn((Mesh3d(mesh), MeshMaterial3d(material), Transform::from_translation(centre))).id()
    }
}

/// The box without `f` of its width and height on each side.
fn shrink(b: [f32; 4], f: f32) -> [f32; 4] {
    let (w, h) = (b[2] - b[0], b[3] - b[1]);
    [b[0] + f * w, b[1] + f * h, b[2] - f * w, b[3] - f * h]
}

fn expand(b: [f32; 4], m: f32) -> [f32; 4] {
    [b[0] - m, b[1] - m, b[2] + m, b[3] + m]
}

#[test]
fn the_fluid_is_drawn_where_its_particles_are() {
    let mut s = dam_break_scene(3000, MetaballParams::default());
    s.run(30);
    let frame = s.capture();
    frame.save("render-dam-break");
    let particles = s.particles();
    let stats = *s.app.world().resource::<FluidStats>();
    let (items, dropped, wall) = s.grid_counts();
    println!("dam break after {} steps: {} particles, {} surface, render grid {items} items ({wall} at walls), {dropped} dropped entries", stats.step, particles.len(), stats.surface);
    assert!(stats.step >= 100, "the simulation did not run: {stats:?}");
    assert_eq!(items, stats.surface + wall, "the render grid holds the surface and wall-contact particles");
    assert_eq!(dropped, 0);
    let bounds = s.bounds(particles.iter().map(|p| p.position));
    // A metaball reaches c1 h beyond its centre: a few pixels at this distance.
    let margin = 0.03 * W as f32;
    let (inside, area) = frame.fraction(bounds, is_fluid);
    let fluid_total = frame.count(|_, _, p| is_fluid(p));
    let wide = expand(bounds, margin);
    let outside = frame.count(|x, y, p| {
        is_fluid(p) && ((x as f32) < wide[0] || (x as f32) > wide[2] || (y as f32) < wide[1] || (y as f32) > wide[3])
    });
    let outside_fraction = outside as f64 / fluid_total.max(1) as f64;
    println!(
        "particle bounds {bounds:?}: {:.1}% of its {area} pixels are fluid (threshold 50%); {fluid_total} fluid pixels, {outside} ({:.2}%) more than {margin} px outside the bounds (threshold 0.5%)",
        100.0 * inside,
        100.0 * outside_fraction
    );
    assert!(inside > 0.5, "too few fluid pixels inside the particles' bounds: {inside}");
    assert!(outside_fraction < 0.005, "fluid drawn far from every particle: {outside_fraction}");
}

/// Screen bounds of a cube's corners.
fn cube_bounds(s: &mut Scene, centre: Vec3, size: f32) -> [f32; 4] {
    let h = 0.5 * size;
    let corners = (0..8).map(move |k| centre + Vec3::new(if k & 1 == 0 { -h } else { h }, if k & 2 == 0 { -h } else { h }, if k & 4 == 0 { -h } else { h }));
    s.bounds(corners)
}

#[test]
fn scene_objects_and_the_fluid_hide_each_other() {
    let mut s = dam_break_scene(3000, MetaballParams::default());
    let a = SceneDescription::DAM_BREAK_A;
    // Inside the water column (its lower middle), and between the camera and the column's top.
    let inner = (Vec3::new(0.5 * a, 0.4 * a, 0.25 * a), 0.16 * a);
    // A close-up of the column, so the cubes cover hundreds of pixels.
    *s.app.world_mut().get_mut::<Transform>(s.camera).expect("camera") =
        Transform::from_xyz(0.16, 0.13, 0.2).looking_at(Vec3::new(0.03, 0.06, 0.014), Vec3::Y);
    let camera = s.app.world().get::<Transform>(s.camera).expect("camera").translation;
    let top = Vec3::new(0.5 * a, 1.2 * a, 0.25 * a);
    let front = (top + 0.45 * (camera - top), 0.1 * a);
    s.spawn_cube(inner.0, inner.1);
    s.spawn_cube(front.0, front.1);
    s.run(20);
    let frame = s.capture();
    frame.save("render-occlusion");
    // The middle of each cube's screen box (the corners' box is larger than the cube's outline).
    let front_box = shrink(cube_bounds(&mut s, front.0, front.1), 0.3);
    let inner_box = shrink(cube_bounds(&mut s, inner.0, inner.1), 0.3);
    let (front_cube, front_area) = frame.fraction(front_box, is_cube);
    let (inner_cube, inner_area) = frame.fraction(inner_box, is_cube);
    let (inner_fluid, _) = frame.fraction(inner_box, is_fluid);

    // Control: without the fluid the inner cube shows.
    let surface = s.app.world_mut().query_filtered::<Entity, With<FluidSurface>>().single(s.app.world()).expect("one fluid surface");
    s.app.world_mut().entity_mut(surface).insert(Visibility::Hidden);
    let bare = s.capture();
    bare.save("render-occlusion-no-fluid");
    let (bare_inner_cube, _) = bare.fraction(inner_box, is_cube);
    println!(
        "front cube: {:.1}% of its {front_area} pixels show the cube (threshold 95%); cube inside the water: {:.1}% of its {inner_area} pixels show it (threshold 2%), {:.1}% show water (threshold 90%); with the fluid hidden {:.1}% show it (threshold 90%)",
        100.0 * front_cube,
        100.0 * inner_cube,
        100.0 * inner_fluid,
        100.0 * bare_inner_cube
    );
    assert!(front_area >= 50 && inner_area >= 50, "the cubes are too small on screen");
    assert!(front_cube > 0.95, "the fluid covers a cube in front of it");
    assert!(inner_cube < 0.02, "a cube inside the fluid shows through");
    assert!(inner_fluid > 0.9, "the water in front of the inner cube is missing");
    assert!(bare_inner_cube > 0.9, "control: the inner cube is not where the test expects it");
}

#[test]
fn the_debug_view_shows_surface_and_inner_particles() {
    let mut s = dam_break_scene(3000, MetaballParams::default());
    s.run(30);
    let before = s.capture();
    // Switched on live, like the panel does.
    s.app.world_mut().resource_mut::<MetaballParams>().debug_view = true;
    s.app.update();
    let frame = s.capture();
    frame.save("render-debug-view");
    let drawn = frame.count(|_, _, p| !is_background(p)) as f64;
    // Fig. 9 colours (metaball.wgsl debug_color), lit by 0.35..1: red-dominant or green-dominant
    // (the water is blue-dominant).
    let dominant = |p: [u8; 4], c: usize| (0..3).all(|k| k == c || p[c] as i32 > p[k] as i32 + 30);
    let red_of = |f: &Frame| f.count(|_, _, p| dominant(p, 0)) as f64 / drawn.max(1.0);
    let green_of = |f: &Frame| f.count(|_, _, p| dominant(p, 1)) as f64 / drawn.max(1.0);
    let (red, green) = (red_of(&frame), green_of(&frame));
    let (red_before, green_before) = (red_of(&before), green_of(&before));
    println!(
        "debug view: {drawn} particle pixels, {:.1}% red (surface), {:.1}% green (inner), thresholds 5% each; before the switch {:.1}% / {:.1}% (threshold 1%)",
        100.0 * red,
        100.0 * green,
        100.0 * red_before,
        100.0 * green_before
    );
    assert!(red_before < 0.01 && green_before < 0.01, "the water already looks like the debug view");
    assert!(red > 0.05 && green > 0.05, "the debug view lacks a colour: red {red}, green {green}");

    // An invalid change is refused and reported; the view stays as it was.
    s.app.world_mut().resource_mut::<MetaballParams>().c2 = 1.5;
    s.app.update();
    assert_eq!(s.app.world().resource::<MetaballParams>().c2, MetaballParams::default().c2);
    let rejection = s.app.world().resource::<ParamRejection>().metaball.clone().unwrap_or_default();
    assert!(rejection.contains("c2"), "{rejection}");
}

#[test]
fn a_camera_inside_the_domain_sees_the_surface() {
    let mut s = dam_break_scene(3000, MetaballParams::default());
    let a = SceneDescription::DAM_BREAK_A;
    // Inside the tank, above and in front of the column, looking at it.
    let eye = Vec3::new(2.0 * a, 2.4 * a, 0.45 * a);
    assert!(s.scene.domain.contains(eye), "the camera must be inside the domain");
    *s.app.world_mut().get_mut::<Transform>(s.camera).expect("camera") = Transform::from_translation(eye).looking_at(Vec3::new(0.5 * a, a, 0.25 * a), Vec3::Y);
    s.run(20);
    let frame = s.capture();
    frame.save("render-camera-inside");
    let fluid = frame.count(|_, _, p| is_fluid(p)) as f64 / (W * H) as f64;
    println!("camera inside the domain: {:.1}% of the frame is water (threshold 10%)", 100.0 * fluid);
    assert!(fluid > 0.1, "a camera inside the domain sees no water");
}

/// The GPU render grid against its CPU twin (same cell lists), and every pixel of the frame
/// against the CPU ray cast on that grid.
fn check_against_cpu_twin(c1: f32) {
    use bevy_adaptive_sph::render::material::GpuMetaballParams;
    use bevy_adaptive_sph::render::reference::CpuRenderGrid;
    let metaball = MetaballParams { c1, ..default() };
    let mut s = dam_break_scene(3000, metaball.clone());
    // The runner's close-up view (a camera whose proxy box shows one face: it exposed a lost
    // triangle when front_facing decided which fragment casts).
    *s.app.world_mut().get_mut::<Transform>(s.camera).expect("camera") =
        Transform::from_xyz(0.16, 0.13, 0.2).looking_at(Vec3::new(0.05, 0.05, 0.014), Vec3::Y);
    s.run(10);
    let frame = s.capture();
    frame.save(&format!("render-twin-c1-{c1}"));
    let (cpu, gpu_lists) = {
        let render = s.app.sub_app(RenderApp).world();
        let ctx = render.resource::<RenderSph>().context().expect("context");
        let grid = render.resource::<RenderFluid>().grid().expect("grid");
        let cpu = CpuRenderGrid::build(grid.uniform, grid.read_items(ctx));
        // The items' box that clips every ray: the same min and max on both sides.
        assert_eq!(grid.read_bounds(ctx), cpu.bounds, "the items' bounding box differs from the CPU twin's");
        (cpu, grid.read_cells(ctx))
    };
    let (starts, entries) = gpu_lists;
    assert_eq!(starts, cpu.starts, "bucket starts differ from the CPU twin");
    for k in 0..cpu.grid.buckets as usize {
        let mut g = entries[starts[k] as usize..starts[k + 1] as usize].to_vec();
        g.sort_unstable();
        let mut c = cpu.entries[cpu.starts[k] as usize..cpu.starts[k + 1] as usize].to_vec();
        c.sort_unstable();
        assert_eq!(g, c, "bucket {k} lists other items than the CPU twin");
    }
    let m = GpuMetaballParams::from(&metaball);
    let (camera, transform) = {
        let world = s.app.world_mut();
        let mut q = world.query::<(&Camera, &GlobalTransform)>();
        let (c, t) = q.get(world, s.camera).expect("camera");
        (c.clone(), *t)
    };
    let (mut agree, mut cpu_hits, mut gpu_hits) = (0u32, 0u32, 0u32);
    let mut first_disagreement = None;
    for y in 0..frame.height {
        for x in 0..frame.width {
            let ray = camera.viewport_to_world(&transform, Vec2::new(x as f32 + 0.5, y as f32 + 0.5)).expect("ray");
            let cpu_hit = cpu.cast_through_box(&m, ray.origin, *ray.direction).is_some();
            let gpu_hit = is_fluid(frame.pixel(x, y));
            cpu_hits += cpu_hit as u32;
            gpu_hits += gpu_hit as u32;
            if cpu_hit == gpu_hit {
                agree += 1;
            } else if first_disagreement.is_none() {
                first_disagreement = Some((x, y, cpu_hit));
            }
        }
    }
    let fraction = agree as f64 / (frame.width * frame.height) as f64;
    println!(
        "c1 = {c1}: render grid {} buckets, {} entries equal to the CPU twin; pixels: CPU {cpu_hits} hits, GPU {gpu_hits}, agreement {:.2}% (threshold 99%), first disagreement {first_disagreement:?}",
        cpu.grid.buckets,
        cpu.entries.len(),
        100.0 * fraction
    );
    assert!(cpu_hits > 500, "the twin sees too little fluid to compare");
    assert!(fraction > 0.99, "the GPU frame and the CPU ray cast disagree");
}

#[test]
fn the_render_grid_and_the_ray_cast_match_their_cpu_twin() {
    check_against_cpu_twin(MetaballParams::default().c1);
    check_against_cpu_twin(2.0);
}
