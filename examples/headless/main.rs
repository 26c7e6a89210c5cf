//! Headless runner: runs a scene without a window and writes statistics and particle snapshots.
//!
//! ```text
//! cargo run --release --example headless -- --scene <name|file.ron> --backend <gpu|cpu>
//!     [--solver wcsph|dfsph] [--precision fp32|fp16] --particles N --adaptive <on|off> (--time SECONDS | --steps N) --out DIR
//!     [--snapshot-every K] [--stats-every K] [--set key=value ...]
//!     [--render-every K [--size WxH] [--camera EX,EY,EZ,TX,TY,TZ] [--debug-view]]
//! ```
//!
//! Outputs in `DIR`: `stats.csv` (one row per `--stats-every` steps, step 0 included),
//! `particles_<step>.ply` (every `--snapshot-every` steps, and always the first and last state),
//! `frame_<step>.png` (every `--render-every` steps: the metaball material seen from a fixed
//! camera that frames the domain, or from `--camera` eye and target; `--debug-view` draws the
//! particles coloured like the paper's Fig. 9 instead; default size 640x360), and `scene.ron` (the
//! scene with every parameter as run). `stats.csv` is written row by row and each snapshot appears
//! only once complete, so an interrupted run keeps what it measured. Bad arguments end the program with exit code 2 and a
//! one-line reason; a failed run with exit code 1. `--backend gpu` (the default) runs the GPU
//! engine (`bevy_adaptive_sph::sim`) directly on a wgpu device, or, when rendering, inside a
//! headless Bevy app with `AdaptiveSphPlugins` (one frame per step); `--backend cpu` the reference
//! solver. `--solver` picks the pressure solver (`SphParams::solver`; default: the crate's
//! default, `dfsph`) on either backend. `--precision fp16` stores the GPU particle records in
//! half precision where it is safe (`sim::precision`; the default `fp32`); the CPU reference
//! computes in `f32` only.

mod app;

use std::fs::{self, File};
use std::io::{BufWriter, LineWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// The GPU backend's loop-limit warning was printed (once per run).
static LOOP_LIMIT_WARNED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

use bevy_adaptive_sph::output::{write_ply, write_stats_row, STATS_HEADER};
use bevy_adaptive_sph::overrides::ParamSet;
use bevy_adaptive_sph::params::MetaballParams;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::{GpuSimulation, GpuStepState};

const USAGE: &str = "usage: headless --scene <name|file.ron> [--backend gpu|cpu] [--solver wcsph|dfsph] [--precision fp32|fp16] [--particles N] [--adaptive on|off] \
(--time SECONDS | --steps N) [--out DIR] [--snapshot-every K] [--stats-every K] [--set key=value ...] \
[--render-every K [--size WxH] [--camera EX,EY,EZ,TX,TY,TZ] [--debug-view]]";

#[derive(Debug, Clone, Copy, PartialEq)]
enum Backend {
    Gpu,
    Cpu,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Duration {
    Time(f64),
    Steps(u64),
}

#[derive(Debug)]
struct Args {
    scene: String,
    backend: Backend,
    solver: Option<PressureSolver>,
    precision: Precision,
    particles: Option<u32>,
    adaptive: Option<bool>,
    duration: Duration,
    out: Option<PathBuf>,
    snapshot_every: u64,
    stats_every: u64,
    sets: Vec<(String, String)>,
    render: Option<Render>,
}

/// `--render-every` and its options.
#[derive(Debug, Clone, Copy)]
struct Render {
    every: u64,
    size: (u32, u32),
    /// Eye and target.
    camera: Option<([f32; 3], [f32; 3])>,
    debug_view: bool,
}

fn parse_args(raw: Vec<String>) -> Result<Args, String> {
    let mut args = Args {
        scene: "dam_break".into(),
        backend: Backend::Gpu,
        solver: None,
        precision: Precision::Fp32,
        particles: None,
        adaptive: None,
        duration: Duration::Steps(100),
        out: None,
        snapshot_every: 0,
        stats_every: 1,
        sets: Vec::new(),
        render: None,
    };
    let (mut render_every, mut size, mut camera, mut debug_view) = (None, None, None, false);
    let (mut time, mut steps) = (None, None);
    let mut it = raw.into_iter();
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            return Err(USAGE.to_string());
        }
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--scene" => args.scene = value()?,
            "--backend" => {
                args.backend = match value()?.as_str() {
                    "gpu" => Backend::Gpu,
                    "cpu" => Backend::Cpu,
                    other => return Err(format!("--backend must be gpu or cpu, got '{other}'")),
                }
            }
            "--solver" => {
                let v = value()?;
                args.solver = Some(v.parse::<PressureSolver>().map_err(|e| format!("--solver: {e}"))?);
            }
            "--precision" => {
                let v = value()?;
                args.precision = v.parse::<Precision>().map_err(|e| format!("--precision: {e}"))?;
            }
            "--particles" => {
                let v = value()?;
                let n: u32 = v.parse().map_err(|_| format!("--particles must be a positive integer, got '{v}'"))?;
                if n == 0 {
                    return Err("--particles must be a positive integer, got '0'".into());
                }
                args.particles = Some(n);
            }
            "--adaptive" => {
                args.adaptive = Some(match value()?.as_str() {
                    "on" => true,
                    "off" => false,
                    other => return Err(format!("--adaptive must be on or off, got '{other}'")),
                })
            }
            "--time" => {
                let v = value()?;
                let t: f64 = v.parse().map_err(|_| format!("--time must be a number of seconds, got '{v}'"))?;
                if !(t.is_finite() && t > 0.0) {
                    return Err(format!("--time must be a positive number of seconds, got '{v}'"));
                }
                time = Some(t);
            }
            "--steps" => {
                let v = value()?;
                let n: u64 = v.parse().map_err(|_| format!("--steps must be a positive integer, got '{v}'"))?;
                if n == 0 {
                    return Err("--steps must be a positive integer, got '0'".into());
                }
                steps = Some(n);
            }
            "--out" => args.out = Some(PathBuf::from(value()?)),
            "--snapshot-every" => {
                let v = value()?;
                args.snapshot_every = v.parse().map_err(|_| format!("--snapshot-every must be an integer, got '{v}'"))?;
            }
            "--stats-every" => {
                let v = value()?;
                let k: u64 = v.parse().map_err(|_| format!("--stats-every must be a positive integer, got '{v}'"))?;
                if k == 0 {
                    return Err("--stats-every must be a positive integer, got '0'".into());
                }
                args.stats_every = k;
            }
            "--render-every" => {
                let v = value()?;
                let k: u64 = v.parse().map_err(|_| format!("--render-every must be a positive integer, got '{v}'"))?;
                if k == 0 {
                    return Err("--render-every must be a positive integer, got '0'".into());
                }
                render_every = Some(k);
            }
            "--size" => {
                let v = value()?;
                let parsed = v.split_once('x').and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)));
                match parsed {
                    Some((w, h)) if (16..=8192).contains(&w) && (16..=8192).contains(&h) => size = Some((w, h)),
                    _ => return Err(format!("--size must be WxH with each side in 16..=8192, got '{v}'")),
                }
            }
            "--camera" => {
                let v = value()?;
                let n: Vec<f32> = v.split(',').filter_map(|x| x.trim().parse().ok()).filter(|x: &f32| x.is_finite()).collect();
                if n.len() != 6 || n[..3] == n[3..] {
                    return Err(format!("--camera must be six numbers EX,EY,EZ,TX,TY,TZ (eye and a different target), got '{v}'"));
                }
                camera = Some(([n[0], n[1], n[2]], [n[3], n[4], n[5]]));
            }
            "--debug-view" => debug_view = true,
            "--set" => {
                let v = value()?;
                let (k, val) = v.split_once('=').ok_or_else(|| format!("--set expects key=value, got '{v}'"))?;
                args.sets.push((k.to_string(), val.to_string()));
            }
            other => return Err(format!("unknown argument '{other}'\n{USAGE}")),
        }
    }
    args.duration = match (time, steps) {
        (Some(_), Some(_)) => return Err("give either --time or --steps, not both".into()),
        (Some(t), None) => Duration::Time(t),
        (None, Some(n)) => Duration::Steps(n),
        (None, None) => Duration::Steps(100),
    };
    if args.precision == Precision::Fp16 && args.backend == Backend::Cpu {
        return Err("--precision fp16 stores the GPU's particle records in half precision; the CPU reference computes in f32: use --backend gpu".into());
    }
    match render_every {
        Some(every) => {
            if args.backend == Backend::Cpu {
                return Err("--render-every draws with the GPU material: use --backend gpu".into());
            }
            args.render = Some(Render { every, size: size.unwrap_or((640, 360)), camera, debug_view });
        }
        None if size.is_some() || camera.is_some() || debug_view => {
            return Err("--size, --camera and --debug-view need --render-every K".into());
        }
        None => {}
    }
    Ok(args)
}

/// The scene and the metaball parameters with the command line applied, validated.
fn build_scene(args: &Args) -> Result<(SceneDescription, MetaballParams), String> {
    let mut scene = SceneDescription::resolve(&args.scene, args.particles).map_err(|e| e.to_string())?;
    if let Some(on) = args.adaptive {
        scene.adaptive.enabled = on;
    }
    if let Some(solver) = args.solver {
        scene.sph.solver = solver;
    }
    let mut metaball = MetaballParams::default();
    let mut set = ParamSet { sph: &mut scene.sph, adaptive: &mut scene.adaptive, metaball: &mut metaball };
    for (k, v) in &args.sets {
        set.set(k, v)?;
    }
    if let Some(render) = &args.render {
        metaball.debug_view |= render.debug_view;
    }
    metaball.validate().map_err(|e| e.to_string())?;
    scene.validate().map_err(|e| e.to_string())?;
    Ok((scene, metaball))
}

/// The GPU's statistics reduction and the step state's solver counters.
fn gpu_stats(ctx: &GpuContext, sim: &GpuSimulation) -> FluidStats {
    let mut stats = sim.read_stats(ctx).to_fluid_stats();
    sim.read_state(ctx).write_solver_stats(&mut stats);
    stats
}

fn main() -> ExitCode {
    let args = match parse_args(std::env::args().skip(1).collect()) {
        Ok(a) => a,
        Err(msg) => {
            eprintln!("error: {}", msg.lines().next().unwrap_or(&msg));
            return ExitCode::from(2);
        }
    };
    let (scene, metaball) = match build_scene(&args) {
        Ok(s) => s,
        Err(msg) => {
            eprintln!("error: {msg}");
            return ExitCode::from(2);
        }
    };
    match run(&args, &scene, &metaball) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::from(1)
        }
    }
}

/// Writes `particles_<step>.ply` whole or not at all: into a temporary file, renamed when complete,
/// so that an interrupted run never leaves a truncated snapshot.
fn snapshot(dir: &std::path::Path, step: u64, particles: &[Particle]) -> Result<(), String> {
    let path = dir.join(format!("particles_{step:06}.ply"));
    let partial = dir.join(format!(".particles_{step:06}.ply.partial"));
    let mut w = BufWriter::new(File::create(&partial).map_err(|e| format!("cannot create {}: {e}", partial.display()))?);
    write_ply(&mut w, particles).and_then(|_| w.flush()).map_err(|e| format!("cannot write {}: {e}", partial.display()))?;
    drop(w);
    fs::rename(&partial, &path).map_err(|e| format!("cannot rename {} to {}: {e}", partial.display(), path.display()))
}

/// The simulation behind the runner: the CPU reference, the GPU engine, or the GPU engine inside
/// a Bevy app that also renders.
enum Simulation {
    Cpu(Box<ReferenceSolver>),
    Gpu { ctx: Box<GpuContext>, sim: Box<GpuSimulation>, time: f64, step: u64, adapter: String },
    App { app: Box<app::AppBackend>, time: f64, step: u64 },
}

/// What one step reports (the GPU reads back only its 64-byte step state here).
struct StepReport {
    step: u64,
    time: f64,
    particles: u32,
    splits: u32,
    merges: u32,
    suppressed: u32,
    wall_ms: f64,
}

impl StepReport {
    /// The report of one GPU step from its step state; advances the runner's time and step count.
    fn after_gpu_step(state: &GpuStepState, time: &mut f64, step: &mut u64, start: Instant) -> Self {
        *time += state.dt() as f64;
        *step += 1;
        Self {
            step: *step,
            time: *time,
            particles: state.live,
            splits: state.splits,
            merges: state.merged,
            suppressed: state.suppressed,
            wall_ms: start.elapsed().as_secs_f64() * 1e3,
        }
    }
}

impl Simulation {
    fn new(args: &Args, scene: &SceneDescription, metaball: &MetaballParams, dir: &std::path::Path) -> Result<Self, String> {
        // Refused before any device is opened (its drivers may print to stderr): one line.
        if scene.solids().next().is_some() && scene.sph.solver != PressureSolver::Dfsph {
            return Err(SolverError::CollidersNeedDfsph.to_string());
        }
        if let Some(render) = &args.render {
            let options = app::RenderOptions { every: render.every, size: render.size, camera: render.camera, precision: args.precision };
            let app = app::AppBackend::new(scene, metaball, &options, dir)?;
            return Ok(Simulation::App { app: Box::new(app), time: 0.0, step: 0 });
        }
        match args.backend {
            Backend::Cpu => Ok(Simulation::Cpu(Box::new(ReferenceSolver::new(scene).map_err(|e| e.to_string())?))),
            Backend::Gpu => {
                let ctx = GpuContext::new().map_err(|e| e.to_string())?.with_precision(args.precision);
                let particles = scene.spawn_particles().map_err(|e| e.to_string())?;
                // Room for the splits of the first steps; splits beyond it are suppressed and counted.
                let capacity = scene.adaptive.particle_capacity.min((8 * particles.len() as u32).max(65_536));
                let mut sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity)
                    .map_err(|e| e.to_string())?;
                let solids: Vec<_> = scene.solids().cloned().collect();
                sim.set_colliders(&ctx, &solids).map_err(|e| e.to_string())?;
                sim.set_emitters(&ctx, &scene.emitters, &scene.sph).map_err(|e| e.to_string())?;
                sim.set_drains(&ctx, &scene.domain, &scene.drains).map_err(|e| e.to_string())?;
                let adapter = ctx.adapter.to_string();
                Ok(Simulation::Gpu { ctx: Box::new(ctx), sim: Box::new(sim), time: 0.0, step: 0, adapter })
            }
        }
    }

    fn describe(&self) -> String {
        match self {
            Simulation::Cpu(_) => "the CPU reference".to_string(),
            Simulation::Gpu { adapter, ctx, .. } if ctx.precision() == Precision::Fp16 => format!("the GPU ({adapter}; fp16 records)"),
            Simulation::Gpu { adapter, .. } => format!("the GPU ({adapter})"),
            Simulation::App { app, .. } if app.precision == Precision::Fp16 => format!("the GPU in a Bevy app, rendering ({}; fp16 records)", app.adapter),
            Simulation::App { app, .. } => format!("the GPU in a Bevy app, rendering ({})", app.adapter),
        }
    }

    fn time(&self) -> f64 {
        match self {
            Simulation::Cpu(s) => s.time(),
            Simulation::Gpu { time, .. } | Simulation::App { time, .. } => *time,
        }
    }

    fn step_count(&self) -> u64 {
        match self {
            Simulation::Cpu(s) => s.step_count(),
            Simulation::Gpu { step, .. } | Simulation::App { step, .. } => *step,
        }
    }

    fn step(&mut self) -> Result<StepReport, String> {
        let start = Instant::now();
        match self {
            Simulation::Cpu(s) => {
                let st = s.step().map_err(|e| e.to_string())?;
                Ok(StepReport { step: st.step, time: st.time, particles: st.particles, splits: st.splits, merges: st.merges, suppressed: st.suppressed_splits, wall_ms: st.wall_ms })
            }
            Simulation::Gpu { ctx, sim, time, step, .. } => {
                sim.step(ctx, 1);
                let state = sim.read_state(ctx);
                if let Some(warning) = state.loop_limit_warning(ctx)
                    && !LOOP_LIMIT_WARNED.swap(true, std::sync::atomic::Ordering::Relaxed)
                {
                    eprintln!("warning: {warning}");
                }
                Ok(StepReport::after_gpu_step(&state, time, step, start))
            }
            Simulation::App { app, time, step } => {
                let state = app.step(*step + 1)?;
                Ok(StepReport::after_gpu_step(&state, time, step, start))
            }
        }
    }

    /// Full statistics of the current state; an error (the run stops) when they show a
    /// non-finite value or a particle faster than `max_speed` (`FluidStats::fault`). The CPU
    /// reference refuses such a step itself; the GPU backends find it here, from the statistics
    /// reduction.
    fn stats(&self, report: Option<&StepReport>, max_speed: f32) -> Result<FluidStats, String> {
        let mut stats = match self {
            Simulation::Cpu(s) => s.stats(),
            Simulation::Gpu { ctx, sim, .. } => gpu_stats(ctx, sim),
            Simulation::App { app, .. } => app.with_sim(gpu_stats)?,
        };
        stats.step = self.step_count();
        if let Some(reason) = stats.fault(max_speed) {
            return Err(reason);
        }
        stats.time = self.time();
        if let Some(r) = report {
            stats.wall_ms = r.wall_ms;
        }
        Ok(stats)
    }

    fn particles(&self) -> Vec<Particle> {
        match self {
            Simulation::Cpu(s) => s.particles().to_vec(),
            Simulation::Gpu { ctx, sim, .. } => sim.read_particles(ctx, 0),
            Simulation::App { app, .. } => app.with_sim(|ctx, sim| sim.read_particles(ctx, 0)).unwrap_or_default(),
        }
    }

    /// Poses the scene's moving colliders at simulated time `t` and the floating bodies where
    /// `bodies` are (before a step; the App backend holds its bodies still).
    fn pose_colliders(&mut self, scene: &SceneDescription, bodies: &[FloatingBody], t: f64) -> Result<(), String> {
        let posed: Vec<_> = scene.colliders.iter().map(|c| c.at_time(t)).chain(bodies.iter().map(|b| b.collider.clone())).collect();
        match self {
            Simulation::Cpu(s) => s.set_colliders(posed).map_err(|e| e.to_string()),
            Simulation::Gpu { ctx, sim, .. } => sim.set_colliders(ctx, &posed).map_err(|e| e.to_string()),
            Simulation::App { app, .. } => {
                app.pose_colliders(t);
                Ok(())
            }
        }
    }

    /// The fluid's force on each collider over the last step (the CPU and GPU backends; none for
    /// the App backend, which holds its bodies still).
    fn collider_forces(&self) -> Vec<bevy_adaptive_sph::collider::ColliderForce> {
        match self {
            Simulation::Cpu(s) => s.collider_forces().to_vec(),
            Simulation::Gpu { ctx, sim, .. } => sim.read_collider_forces(ctx),
            Simulation::App { .. } => Vec::new(),
        }
    }

    /// The mass each emitter has poured (kg).
    fn poured_mass(&self) -> Vec<f64> {
        match self {
            Simulation::Cpu(s) => s.emitters().iter().map(|e| e.poured_mass()).collect(),
            Simulation::Gpu { ctx, sim, .. } => sim.poured_mass(ctx),
            Simulation::App { app, .. } => app.with_sim(|ctx, sim| sim.poured_mass(ctx)).unwrap_or_default(),
        }
    }

    /// Writes what is still pending (rendered frames); returns the number of frames written.
    fn finish(&mut self) -> Result<u64, String> {
        match self {
            Simulation::App { app, .. } => {
                app.finish()?;
                Ok(app.frames_written)
            }
            _ => Ok(0),
        }
    }
}

fn run(args: &Args, scene: &SceneDescription, metaball: &MetaballParams) -> Result<(), String> {
    let dir = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(&scene.name));
    fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    fs::write(dir.join("scene.ron"), scene.to_ron()).map_err(|e| format!("cannot write scene.ron: {e}"))?;
    let mut sim = Simulation::new(args, scene, metaball, &dir)?;
    if let Simulation::Cpu(solver) = &sim {
        for w in solver.warnings() {
            eprintln!("warning: {w}");
        }
    }
    let stats_path = dir.join("stats.csv");
    // Row by row (a line-buffered writer): an interrupted run keeps every row it measured.
    let mut csv = LineWriter::new(File::create(&stats_path).map_err(|e| format!("cannot create {}: {e}", stats_path.display()))?);
    let io = |e: std::io::Error| format!("cannot write {}: {e}", stats_path.display());
    writeln!(csv, "{STATS_HEADER}").map_err(io)?;
    let initial = sim.stats(None, scene.sph.max_speed)?;
    write_stats_row(&mut csv, &initial).map_err(io)?;
    snapshot(&dir, 0, &sim.particles())?;

    eprintln!(
        "running '{}' on {}: {} particles, solver {}, adaptive {}, {}",
        scene.name,
        sim.describe(),
        initial.particles,
        scene.sph.solver,
        if scene.adaptive.enabled { "on" } else { "off" },
        match args.duration {
            Duration::Time(t) => format!("{t} s simulated"),
            Duration::Steps(n) => format!("{n} steps"),
        }
    );
    let start = Instant::now();
    let mut last_report = Instant::now();
    let mut warned_unconverged = false;
    let (mut min_n, mut max_n) = (initial.particles, initial.particles);
    let (mut total_splits, mut total_merges, mut total_suppressed) = (0u64, 0u64, 0u64);
    let mut last: Option<StepReport> = None;
    let mut monitor = AdaptivityMonitor::default();
    let moving = scene.colliders.iter().any(|c| c.motion.is_some());
    // The floating bodies, integrated here after every step from the fluid's force on them (the
    // App backend holds them still: it does not read the forces back); their track goes to
    // bodies.csv.
    let mut bodies = if matches!(sim, Simulation::App { .. }) { Vec::new() } else { scene.bodies.clone() };
    let mut bodies_csv = if bodies.is_empty() {
        None
    } else {
        let path = dir.join("bodies.csv");
        let mut w = LineWriter::new(File::create(&path).map_err(|e| format!("cannot create {}: {e}", path.display()))?);
        writeln!(w, "step,time,body,x,y,z,vx,vy,vz,fx,fy,fz").map_err(|e| format!("cannot write bodies.csv: {e}"))?;
        Some(w)
    };
    let mut body_forces = vec![bevy_adaptive_sph::collider::ColliderForce::default(); bodies.len()];
    loop {
        let done = match args.duration {
            Duration::Time(t) => sim.time() >= t - 1e-12,
            Duration::Steps(n) => sim.step_count() >= n,
        };
        if done {
            break;
        }
        if moving || !bodies.is_empty() {
            sim.pose_colliders(scene, &bodies, sim.time())?;
        }
        let before = sim.time();
        let report = sim.step()?;
        if !bodies.is_empty() {
            let forces = sim.collider_forces();
            let dt = (report.time - before) as f32;
            for (k, body) in bodies.iter_mut().enumerate() {
                body_forces[k] = forces.get(scene.colliders.len() + k).copied().unwrap_or_default();
                body.integrate(&body_forces[k], scene.sph.gravity, dt, &scene.domain);
            }
        }
        if let Some(w) = bodies_csv.as_mut()
            && report.step % args.stats_every == 0
        {
            for (k, (b, f)) in bodies.iter().zip(&body_forces).enumerate() {
                let (x, v, f) = (b.collider.translation, b.collider.linear_velocity, f.force);
                writeln!(w, "{},{},{k},{},{},{},{},{},{},{},{},{}", report.step, report.time, x.x, x.y, x.z, v.x, v.y, v.z, f.x, f.y, f.z)
                    .map_err(|e| format!("cannot write bodies.csv: {e}"))?;
            }
        }
        min_n = min_n.min(report.particles);
        max_n = max_n.max(report.particles);
        total_splits += report.splits as u64;
        total_merges += report.merges as u64;
        total_suppressed += report.suppressed as u64;
        let counters = FluidStats { step: report.step, particles: report.particles, total_splits, total_merges, ..Default::default() };
        if let Some(warning) = monitor.observe(&counters, &scene.adaptive) {
            eprintln!("warning: {warning}");
        }
        if report.step % args.stats_every == 0 {
            let mut stats = sim.stats(Some(&report), scene.sph.max_speed)?;
            stats.real_time_factor = stats.time / start.elapsed().as_secs_f64().max(1e-9);
            if stats.unconverged_solves > 0 && !warned_unconverged {
                warned_unconverged = true;
                eprintln!(
                    "warning: a DFSPH solve reached SphParams.solver_max_iterations = {} without converging by step {}                      (density error {:.2e}); counted in FluidStats.unconverged_solves, the step was kept",
                    scene.sph.solver_max_iterations, stats.step, stats.density_error
                );
            }
            write_stats_row(&mut csv, &stats).map_err(io)?;
        }
        if args.snapshot_every > 0 && report.step % args.snapshot_every == 0 {
            snapshot(&dir, report.step, &sim.particles())?;
        }
        if last_report.elapsed().as_secs_f64() > 2.0 {
            last_report = Instant::now();
            let fraction = match args.duration {
                Duration::Time(t) => report.time / t,
                Duration::Steps(n) => report.step as f64 / n as f64,
            };
            let filled = (fraction.clamp(0.0, 1.0) * 30.0).round() as usize;
            eprintln!(
                "  [{}{}] {:5.1}%  step {}  t = {:.4} s  {} particles  {:.1} steps/s  real time x {:.5}",
                "#".repeat(filled),
                ".".repeat(30 - filled),
                100.0 * fraction.min(1.0),
                report.step,
                report.time,
                report.particles,
                report.step as f64 / start.elapsed().as_secs_f64(),
                report.time / start.elapsed().as_secs_f64()
            );
        }
        last = Some(report);
    }
    let mut final_stats = sim.stats(last.as_ref(), scene.sph.max_speed)?;
    final_stats.real_time_factor = final_stats.time / start.elapsed().as_secs_f64().max(1e-9);
    if final_stats.step % args.stats_every != 0 {
        write_stats_row(&mut csv, &final_stats).map_err(io)?;
    }
    csv.flush().map_err(io)?;
    if args.snapshot_every == 0 || final_stats.step % args.snapshot_every != 0 {
        snapshot(&dir, final_stats.step, &sim.particles())?;
    }
    let frames = sim.finish()?;
    let wall = start.elapsed().as_secs_f64();
    // With emitters and drains: what is there plus what was drained, less what was poured.
    let poured: f64 = sim.poured_mass().iter().sum();
    let drift = (final_stats.mass + final_stats.removed_mass - poured - initial.mass) / initial.mass;
    let sources = if scene.emitters.is_empty() && scene.drains.is_empty() {
        String::new()
    } else {
        format!(" ({poured:.4e} kg poured, {:.4e} kg drained: {} particles)", final_stats.removed_mass, final_stats.total_drained)
    };
    let frames = if args.render.is_some() { format!("; {frames} frames") } else { String::new() };
    println!(
        "done: {} steps, {:.4} s simulated, {:.2} s wall ({:.1} steps/s, real time x {:.5}); particles {} -> {} (min {}, max {}); \
         splits {}, merges {}, suppressed {}; mass drift {:.2e}{sources}{frames}; solver {}{}; output in {}",
        final_stats.step,
        final_stats.time,
        wall,
        final_stats.step as f64 / wall.max(1e-9),
        final_stats.time / wall.max(1e-9),
        initial.particles,
        final_stats.particles,
        min_n,
        max_n,
        total_splits,
        total_merges,
        total_suppressed,
        drift,
        scene.sph.solver,
        if scene.sph.solver == PressureSolver::Dfsph {
            format!(" (last step: {} density and {} divergence iterations, density error {:.2e}; {} unconverged solves)",
                final_stats.solver_iterations, final_stats.divergence_iterations, final_stats.density_error, final_stats.unconverged_solves)
        } else {
            String::new()
        },
        dir.display()
    );
    Ok(())
}
