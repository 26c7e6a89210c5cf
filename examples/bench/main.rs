//! Benchmark: simulation steps per second for the paper's configurations, on the GPU engine and
//! on the CPU reference, printed beside the paper's figures (8800 GTX, 2008).
//!
//! ```text
//! cargo run --release --example bench [-- --quick] [--json FILE] [--no-cpu] [--million] [--only NAME,...] [--solver wcsph|dfsph] [--set KEY=VALUE]... [--shuffle]
//! cargo run --release --example bench -- --render [--quick]
//! cargo run --release --example bench -- --interactive [--quick] [--json FILE]
//! cargo run --release --example bench -- --sweep [--quick] [--no-gpu]
//! ```
//!
//! `--sweep` runs the default solver at every size (see `sweep.rs`): the dam break and the
//! `obstacle` scene from 1,000 to 40,000 particles, fixed and adaptive, 0.5 s, on the CPU
//! reference (and the GPU path up to 4,000), one row per run; exit status 1 when a run faults or
//! passes 5 m/s.
//!
//! `--render` measures the metaball material instead (see `render.rs`): frame times with and
//! without the fluid for the dam break at 8,000 and 20,000 particles at 640x360 and 1280x720, and
//! a shallow and a deep tank with the same free surface.
//!
//! `--interactive` measures the water as an app shows it (see `interactive.rs`): the adaptive dam
//! break at 8,000 and 20,000 particles in a Bevy app with the default frame-budget pacing, drawn
//! every frame at 1280x720, for 20 s of frames per scene and budget (`--quick`: 6 s); it prints
//! frames per second, steps per frame and the real-time factor (JSON with `--json`).
//!
//! Each configuration is the `paper` scene (a column of water at 1 cm spacing) with the given
//! initial particle count, adaptive (Table 1) or fixed (Table 2). Steps are submitted in batches
//! and timed to the device's completion; the average particle count is sampled after each batch.
//! Phase times come from GPU timestamp queries around each phase where the device supports them
//! (`TIMESTAMP_QUERY_INSIDE_ENCODERS`), otherwise from the wall clock of each phase submitted
//! alone (which includes submission overhead); the output says which. Where the device has
//! timestamp queries, each GPU run also times every compute pass of three steps
//! (`GpuSimulation::profile_step`) and prints the passes that take the most time ("where the
//! time goes"; JSON: `pass_ms`, each pass label's mean GPU milliseconds per step).
//!
//! `--set KEY=VALUE` (repeatable; the keys of the headless runner's `--set`) changes a parameter
//! of every configuration, e.g. `--set adaptive.reorder_fixed=false` to time fixed sampling
//! without its reorder. `--shuffle` starts the GPU runs from the particles in a random memory
//! order (as emitters and long mixing leave them), which the reorder undoes at the first step.
//!
//! `still-tank-1ms`, `still-tank-2ms-accelerated` and `still-tank-4ms-accelerated` are the
//! `hydrostatic` tank (3,456 particles, adaptive) from its lattice with `time_step` 1 ms (the
//! default), and 2 and 4 ms with `solver_acceleration = 0.9` (the Chebyshev weights): the
//! real-time factor that calm water gains under DFSPH.
//!
//! The Table 2 configurations run in both precisions (`sim::precision`: FP32, then FP16 with the
//! half-precision records; `precision` in the JSON), the others in FP32.
//!
//! Every configuration runs with each pressure solver (`SphParams::solver`, `wcsph` and `dfsph`)
//! on the GPU and the CPU (`--solver` keeps one). Each JSON entry names its `solver` and gives `dt_ms`, the
//! mean time step of the GPU run, and `cpu_dt_ms`, that of the CPU run (both simulated
//! milliseconds per step: the real-time factor over steps/s).

mod interactive;
mod render;
mod sweep;

use std::fs;
use std::process::ExitCode;
use std::time::Instant;

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;
use bevy_adaptive_sph::sim::profile::{PassTime, StepProfile};

/// Which scene a configuration runs.
#[derive(Clone, Copy)]
enum Setup {
    /// The paper's column at 1 cm spacing.
    Paper,
    /// The dam break in its tank with every side scaled by this factor (1, 2, 4: the tank, 8x
    /// and 64x its volume; the water block stays the same).
    DamBreak(f32),
    /// A 20 m x 5 m x 20 m box holding a 1 m^3 block at 2 cm spacing (a game level's size).
    Level,
    /// The still `hydrostatic` tank with this `SphParams::time_step` (s) and
    /// `SphParams::solver_acceleration`: what larger steps and the Chebyshev weights buy calm
    /// water (DFSPH; under WCSPH the step is the acoustic CFL bound's whatever `time_step`).
    StillTank { time_step: f32, acceleration: f32 },
}

struct Config {
    name: &'static str,
    setup: Setup,
    adaptive: bool,
    particles: u32,
    /// The paper's steps per second (simulation only).
    paper: Option<f64>,
}

const CONFIGS: [Config; 15] = [
    Config { name: "table1-3003", setup: Setup::Paper, adaptive: true, particles: 3_003, paper: Some(129.71) },
    Config { name: "table1-6992", setup: Setup::Paper, adaptive: true, particles: 6_992, paper: Some(75.61) },
    Config { name: "table1-19964", setup: Setup::Paper, adaptive: true, particles: 19_964, paper: Some(19.34) },
    Config { name: "table2-6992", setup: Setup::Paper, adaptive: false, particles: 6_992, paper: Some(388.00) },
    Config { name: "table2-19964", setup: Setup::Paper, adaptive: false, particles: 19_964, paper: Some(126.69) },
    Config { name: "table2-61336", setup: Setup::Paper, adaptive: false, particles: 61_336, paper: Some(43.16) },
    Config { name: "table2-127452", setup: Setup::Paper, adaptive: false, particles: 127_452, paper: Some(21.18) },
    Config { name: "dam-break-8000", setup: Setup::DamBreak(1.0), adaptive: true, particles: 8_000, paper: None },
    Config { name: "dam-break-20000", setup: Setup::DamBreak(1.0), adaptive: true, particles: 20_000, paper: None },
    Config { name: "dam-break-8000-tank8x", setup: Setup::DamBreak(2.0), adaptive: true, particles: 8_000, paper: None },
    Config { name: "dam-break-8000-tank64x", setup: Setup::DamBreak(4.0), adaptive: true, particles: 8_000, paper: None },
    Config { name: "level-20x5x20-1m3", setup: Setup::Level, adaptive: true, particles: 125_000, paper: None },
    Config { name: "still-tank-1ms", setup: Setup::StillTank { time_step: 1e-3, acceleration: 0.0 }, adaptive: true, particles: 3_456, paper: None },
    Config { name: "still-tank-2ms-accelerated", setup: Setup::StillTank { time_step: 2e-3, acceleration: 0.9 }, adaptive: true, particles: 3_456, paper: None },
    Config { name: "still-tank-4ms-accelerated", setup: Setup::StillTank { time_step: 4e-3, acceleration: 0.9 }, adaptive: true, particles: 3_456, paper: None },
];

struct Row {
    name: String,
    solver: PressureSolver,
    precision: Precision,
    adaptive: bool,
    initial: u32,
    avg: f64,
    steps_per_s: f64,
    cpu_steps_per_s: Option<f64>,
    /// Simulated seconds per wall second, GPU and CPU.
    real_time_factor: f64,
    cpu_real_time_factor: Option<f64>,
    paper: Option<f64>,
    candidates_per_neighbour: f64,
    phases_ms: [f64; 4],
    bytes_per_particle: f64,
    gpu_bytes: u64,
    dispatches_per_step: u64,
    encode_ms: f64,
    plugin: Option<PluginRecording>,
    domain_volume: f64,
    passes: StepProfile,
}

fn scene(config: &Config) -> SceneDescription {
    let mut scene = match config.setup {
        Setup::Paper => SceneDescription::paper(Some(config.particles)),
        Setup::DamBreak(scale) => {
            let mut s = SceneDescription::dam_break(Some(config.particles));
            s.domain.max = s.domain.min + (s.domain.max - s.domain.min) * scale;
            s
        }
        Setup::Level => {
            let mut s = SceneDescription::dam_break(None);
            s.name = "level".into();
            s.domain.max = bevy::math::Vec3::new(20.0, 5.0, 20.0);
            s.domain.cell_size = 0.008;
            s.blocks[0].min = bevy::math::Vec3::ZERO;
            s.blocks[0].max = bevy::math::Vec3::ONE;
            s.blocks[0].sampling = BlockSampling::Spacing(0.02);
            s
        }
        Setup::StillTank { time_step, acceleration } => {
            let mut s = SceneDescription::hydrostatic(Some(config.particles));
            s.sph.time_step = time_step;
            s.sph.solver_acceleration = acceleration;
            s
        }
    };
    scene.adaptive.enabled = config.adaptive;
    let mut metaball = MetaballParams::default();
    let mut set = bevy_adaptive_sph::overrides::ParamSet { sph: &mut scene.sph, adaptive: &mut scene.adaptive, metaball: &mut metaball };
    for (key, value) in SETS.get().map(Vec::as_slice).unwrap_or_default() {
        set.set(key, value).expect("checked in main");
    }
    if let Err(e) = scene.validate() {
        eprintln!("error: --set makes the {} scene invalid: {e}", config.name);
        std::process::exit(2);
    }
    scene
}

/// `--shuffle`: the GPU runs start from the particles in a random memory order.
static SHUFFLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();

/// A deterministic Fisher-Yates shuffle (an LCG): particles in no spatial order, as emitters and
/// long mixing leave them without a reorder.
fn shuffle(particles: &mut [Particle]) {
    let mut s = 7u64;
    for i in (1..particles.len()).rev() {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        particles.swap(i, (s >> 33) as usize % (i + 1));
    }
}

/// `--set KEY=VALUE` overrides (as in the headless runner), applied to every configuration's scene.
static SETS: std::sync::OnceLock<Vec<(String, String)>> = std::sync::OnceLock::new();

/// What one GPU configuration measured.
struct GpuFigures {
    steps_per_s: f64,
    /// Simulated seconds per wall second over the timed steps.
    real_time_factor: f64,
    avg_particles: f64,
    candidates_per_neighbour: f64,
    phases_ms: [f64; 4],
    suppressed: u32,
    timestamped: bool,
    /// Bytes of the simulation's buffers, and per particle of capacity.
    gpu_bytes: u64,
    bytes_per_particle: f64,
    dispatches_per_step: u64,
    /// CPU time to record one step into a command encoder (ms).
    encode_ms: f64,
    /// DFSPH with the plugin's recording.
    plugin: Option<PluginRecording>,
    /// Mean GPU ms per step of each pass label (timestamp queries per pass), in recording order;
    /// empty without timestamp queries.
    passes: StepProfile,
}

/// DFSPH steps recorded as the plugin records them (`GpuDfsph::set_recorded_iterations`).
#[derive(Clone, Copy)]
struct PluginRecording {
    iterations: u32,
    dispatches: u64,
    steps_per_s: f64,
    truncated: u32,
}

fn bench_gpu(ctx: &GpuContext, config: &Config, solver_kind: PressureSolver, steps: u32) -> Result<GpuFigures, String> {
    let mut scene = scene(config);
    scene.sph.solver = solver_kind;
    let mut particles = scene.spawn_particles().map_err(|e| e.to_string())?;
    if SHUFFLE.get().copied().unwrap_or(false) {
        shuffle(&mut particles);
    }
    let capacity = scene.adaptive.particle_capacity.min((6 * particles.len() as u32).max(65_536));
    let allocated = ctx.bytes_allocated();
    let sim = GpuSimulation::new(ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity).map_err(|e| e.to_string())?;
    let gpu_bytes = ctx.bytes_allocated() - allocated;
    let dispatches_per_step = sim.dispatches_per_step(ctx);
    // The CPU cost of recording a step (wgpu's validation and tracking, the backend's command
    // recording; not submitted): on a fast GPU it bounds the steps per frame too.
    let encode_start = Instant::now();
    for _ in 0..20 {
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:bench-encode") });
        sim.encode_step(&mut encoder);
        drop(encoder.finish());
    }
    let encode_ms = encode_start.elapsed().as_secs_f64() * 1e3 / 20.0;
    let wait = || ctx.device.poll(wgpu::PollType::wait_indefinitely()).map(|_| ()).map_err(|e| e.to_string());
    // Warm up (pipelines, the first splits).
    sim.step(ctx, 10);
    wait()?;
    let batch = 10u32;
    let (mut done, mut count_sum, mut samples) = (0u32, 0f64, 0u32);
    let sim_start = sim.read_state(ctx).time();
    let start = Instant::now();
    while done < steps {
        sim.step(ctx, batch);
        done += batch;
        count_sum += sim.read_state(ctx).live as f64; // waits for the batch
        samples += 1;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let real_time_factor = (sim.read_state(ctx).time() - sim_start) / elapsed;
    // Neighbour search efficiency from one interaction pass.
    let inter = sim.read_interactions(ctx);
    let (cand, neigh) = inter.iter().fold((0u64, 0u64), |(c, n), i| (c + i.candidates as u64, n + i.neighbours as u64));
    // Phase times: GPU timestamps around each phase where the device has them, else each phase
    // submitted alone and waited for.
    let mut phases = [0.0f64; 4];
    let reps = 5;
    let timestamped = ctx.device.features().contains(bevy_adaptive_sph::sim::context::TIMESTAMP_FEATURES);
    if timestamped {
        let queries = ctx.device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("sph:query:phases"), ty: wgpu::QueryType::Timestamp, count: 5 });
        let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("sph:buffer:timestamps"),
            size: 40,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let period = ctx.queue.get_timestamp_period() as f64 * 1e-6; // ms per tick
        for _ in 0..reps {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            encoder.write_timestamp(&queries, 0);
            sim.encode_merge_phase(&mut encoder);
            encoder.write_timestamp(&queries, 1);
            sim.encode_interact_phase(&mut encoder);
            encoder.write_timestamp(&queries, 2);
            sim.encode_update_phase(&mut encoder);
            encoder.write_timestamp(&queries, 3);
            sim.encode_split_phase(&mut encoder);
            encoder.write_timestamp(&queries, 4);
            encoder.resolve_query_set(&queries, 0..5, &resolve, 0);
            ctx.queue.submit([encoder.finish()]);
            let ticks: Vec<u64> = ctx.read_back(&resolve, 5);
            for (k, phase) in phases.iter_mut().enumerate() {
                *phase += ticks[k + 1].wrapping_sub(ticks[k]) as f64 * period / reps as f64;
            }
        }
    } else {
        for _ in 0..reps {
            for (k, phase) in phases.iter_mut().enumerate() {
                let mut encoder = ctx.device.create_command_encoder(&Default::default());
                match k {
                    0 => sim.encode_merge_phase(&mut encoder),
                    1 => sim.encode_interact_phase(&mut encoder),
                    2 => sim.encode_update_phase(&mut encoder),
                    _ => sim.encode_split_phase(&mut encoder),
                }
                let t = Instant::now();
                ctx.queue.submit([encoder.finish()]);
                wait()?;
                *phase += t.elapsed().as_secs_f64() * 1e3 / reps as f64;
            }
        }
    }
    // Where the time goes: every pass of a few steps timed on its own (the steps are real).
    let mut passes = StepProfile::default();
    if timestamped {
        let profiles = 3;
        for _ in 0..profiles {
            for p in sim.profile_step(ctx).map_err(|e| e.to_string())?.passes {
                let ms = p.ms / profiles as f64;
                match passes.passes.iter_mut().find(|q| q.label == p.label) {
                    Some(q) => q.ms += ms,
                    None => passes.passes.push(PassTime { ms, ..p }),
                }
            }
        }
    }
    // DFSPH as the plugin records it: about twice the iterations the solves take (at least 8)
    // instead of the cap; the same number of steps again, timed the same way.
    let plugin = if solver_kind == PressureSolver::Dfsph {
        let state = sim.read_state(ctx);
        let k = bevy_adaptive_sph::sim::dfsph::adapted_recording(0, state.solver_iterations.max(state.divergence_iterations), false);
        sim.dfsph().set_recorded_iterations(k);
        let dispatches = sim.dispatches_per_step(ctx);
        let truncated = state.truncated_solves;
        let start = Instant::now();
        let mut taken = 0;
        while taken < steps {
            sim.step(ctx, batch);
            taken += batch;
            let _ = sim.read_state(ctx); // waits for the batch
        }
        let steps_per_s = taken as f64 / start.elapsed().as_secs_f64();
        Some(PluginRecording { iterations: k, dispatches, steps_per_s, truncated: sim.read_state(ctx).truncated_solves - truncated })
    } else {
        None
    };
    Ok(GpuFigures {
        plugin,
        steps_per_s: done as f64 / elapsed,
        real_time_factor,
        avg_particles: count_sum / samples as f64,
        candidates_per_neighbour: cand as f64 / neigh.max(1) as f64,
        phases_ms: phases,
        suppressed: sim.read_state(ctx).suppressed,
        timestamped,
        gpu_bytes,
        bytes_per_particle: gpu_bytes as f64 / sim.capacity as f64,
        dispatches_per_step,
        encode_ms,
        passes,
    })
}

/// steps/s and the real-time factor of the CPU reference.
fn bench_cpu(config: &Config, solver_kind: PressureSolver, steps: u32) -> Result<(f64, f64), String> {
    let mut scene = scene(config);
    scene.sph.solver = solver_kind;
    let mut solver = ReferenceSolver::new(&scene).map_err(|e| e.to_string())?;
    for _ in 0..3 {
        solver.step().map_err(|e| e.to_string())?;
    }
    let (sim_start, start) = (solver.time(), Instant::now());
    for _ in 0..steps {
        solver.step().map_err(|e| e.to_string())?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    Ok((steps as f64 / elapsed, (solver.time() - sim_start) / elapsed))
}

/// `--interactive [--quick] [--json FILE]`.
fn interactive_main(args: &[String], quick: bool) -> ExitCode {
    let json = match args.iter().position(|a| a == "--json") {
        Some(i) => match args.get(i + 1) {
            Some(path) if !path.starts_with("--") => Some(path.clone()),
            _ => {
                eprintln!("error: --json needs a file name");
                return ExitCode::from(2);
            }
        },
        None => None,
    };
    let unknown = args.iter().enumerate().find(|(i, a)| !["--interactive", "--quick", "--json"].contains(&a.as_str()) && (*i == 0 || args[i - 1] != "--json"));
    if let Some((_, other)) = unknown {
        eprintln!("error: --interactive takes only --quick and --json FILE, got '{other}'");
        return ExitCode::from(2);
    }
    match interactive::run(if quick { 6.0 } else { 20.0 }, json.as_deref()) {
        Ok(_) => {
            if let Some(path) = json {
                println!("\nwrote {path}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    let no_cpu = args.iter().any(|a| a == "--no-cpu");
    let million = args.iter().any(|a| a == "--million");
    if args.iter().any(|a| a == "--interactive") {
        return interactive_main(&args, quick);
    }
    if args.iter().any(|a| a == "--sweep") {
        if let Some(other) = args.iter().find(|a| !["--sweep", "--quick", "--no-gpu"].contains(&a.as_str())) {
            eprintln!("error: --sweep takes only --quick and --no-gpu, got '{other}'");
            return ExitCode::from(2);
        }
        return match sweep::run(quick, !args.iter().any(|a| a == "--no-gpu")) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(1)
            }
        };
    }
    if args.iter().any(|a| a == "--render") {
        if let Some(other) = args.iter().find(|a| *a != "--render" && *a != "--quick") {
            eprintln!("error: --render takes only --quick, got '{other}'");
            return ExitCode::from(2);
        }
        return match render::run(quick) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(1)
            }
        };
    }
    let json = args.iter().position(|a| a == "--json").map(|i| args.get(i + 1).cloned());
    let only: Option<Vec<String>> = args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1)).map(|v| v.split(',').map(str::to_string).collect());
    let takes_value = |a: &str| a == "--json" || a == "--only" || a == "--set" || a == "--solver";
    if let Some(unknown) = args.iter().enumerate().find(|(i, a)| {
        !["--quick", "--no-cpu", "--million", "--json", "--only", "--solver", "--set", "--shuffle"].contains(&a.as_str()) && (*i == 0 || !takes_value(&args[i - 1]))
    }) {
        eprintln!("error: unknown argument '{}' (use --quick, --json FILE, --no-cpu, --million, --only NAME[,NAME], --solver wcsph|dfsph, --set KEY=VALUE, --shuffle)", unknown.1);
        return ExitCode::from(2);
    }
    let solvers: Vec<PressureSolver> = match args.iter().position(|a| a == "--solver").map(|i| args.get(i + 1).map(String::as_str)) {
        None => vec![PressureSolver::Wcsph, PressureSolver::Dfsph],
        Some(Some("wcsph")) => vec![PressureSolver::Wcsph],
        Some(Some("dfsph")) => vec![PressureSolver::Dfsph],
        Some(other) => {
            eprintln!("error: --solver takes wcsph or dfsph, got '{}'", other.unwrap_or(""));
            return ExitCode::from(2);
        }
    };
    let mut sets = Vec::new();
    for (i, a) in args.iter().enumerate() {
        if a != "--set" {
            continue;
        }
        let Some((key, value)) = args.get(i + 1).and_then(|v| v.split_once('=')) else {
            eprintln!("error: --set needs KEY=VALUE (for example --set adaptive.reorder_fixed=false)");
            return ExitCode::from(2);
        };
        // The configuration decides these (its name, row and JSON say which).
        if ["enabled", "adaptive.enabled", "solver", "sph.solver"].contains(&key) {
            eprintln!("error: --set {key}: the bench's configurations set this themselves (use --only to choose them)");
            return ExitCode::from(2);
        }
        // Checked here on the paper scene; scene() applies it to every setup.
        let mut probe = SceneDescription::paper(Some(1000));
        let mut metaball = MetaballParams::default();
        let mut set = bevy_adaptive_sph::overrides::ParamSet { sph: &mut probe.sph, adaptive: &mut probe.adaptive, metaball: &mut metaball };
        if let Err(e) = set.set(key, value).and_then(|_| probe.validate().map_err(|e| e.to_string())) {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
        sets.push((key.to_string(), value.to_string()));
    }
    if !sets.is_empty() {
        println!("overrides: {}", sets.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" "));
    }
    SETS.set(sets).expect("set once");
    SHUFFLE.set(args.iter().any(|a| a == "--shuffle")).expect("set once");
    let json = match json {
        Some(Some(path)) => Some(path),
        Some(None) => {
            eprintln!("error: --json needs a file name");
            return ExitCode::from(2);
        }
        None => None,
    };
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    // The FP16 runs share the device; their context compiles the FP16 pipeline set.
    let ctx16 = GpuContext::from_device(ctx.device.clone(), ctx.queue.clone(), ctx.adapter.clone()).with_precision(Precision::Fp16);
    let device = ctx.adapter.to_string();
    println!("device: {device}");
    let (gpu_steps, cpu_steps) = if quick { (20, 3) } else { (100, 10) };
    let mut configs: Vec<Config> = CONFIGS.into_iter().collect();
    if quick {
        configs.retain(|c| c.particles <= 20_000);
    }
    if million {
        configs.push(Config { name: "fixed-1M", setup: Setup::Paper, adaptive: false, particles: 1_000_000, paper: None });
    }
    if let Some(only) = &only {
        configs = CONFIGS.into_iter().filter(|c| only.iter().any(|o| o == c.name)).collect();
        if configs.is_empty() {
            eprintln!("error: --only names no configuration ({})", CONFIGS.iter().map(|c| c.name).collect::<Vec<_>>().join(", "));
            return ExitCode::from(2);
        }
    }
    let mut rows = Vec::new();
    let mut timestamped = false;
    for config in &configs {
        eprintln!("  {} ...", config.name);
        // The level's 125,000 particles take about a second per step on a software device.
        let steps = if matches!(config.setup, Setup::Level) { 10 } else { gpu_steps };
        let domain_volume = {
            let e = scene(config).domain.extent();
            e.x as f64 * e.y as f64 * e.z as f64
        };
        // The paper's Table 2 sizes run in both precisions (FP32 first), the others in FP32.
        let precisions: &[Precision] = if config.name.starts_with("table2-") { &[Precision::Fp32, Precision::Fp16] } else { &[Precision::Fp32] };
        for (solver, &precision) in solvers.iter().copied().flat_map(|s| precisions.iter().map(move |p| (s, p))) {
            let on = if precision == Precision::Fp16 { &ctx16 } else { &ctx };
            let gpu = match bench_gpu(on, config, solver, steps) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("error: {} with {solver} in {precision}: {e}", config.name);
                    return ExitCode::from(1);
                }
            };
            if gpu.suppressed > 0 {
                eprintln!("  note: {} splits suppressed by the capacity in {} with {solver}", gpu.suppressed, config.name);
            }
            // The CPU reference computes in f32 only: FP16 rows have no CPU figures.
            let cpu = if no_cpu || precision == Precision::Fp16 || (quick && config.particles > 7_000) || matches!(config.setup, Setup::Level) {
                None
            } else {
                match bench_cpu(config, solver, cpu_steps) {
                    Ok(s) => Some(s),
                    Err(e) => {
                        eprintln!("error: {} on the CPU with {solver}: {e}", config.name);
                        return ExitCode::from(1);
                    }
                }
            };
            timestamped = gpu.timestamped;
            rows.push(Row {
                name: config.name.to_string(),
                solver,
                precision,
                adaptive: config.adaptive,
                initial: config.particles,
                avg: gpu.avg_particles,
                steps_per_s: gpu.steps_per_s,
                cpu_steps_per_s: cpu.map(|c| c.0),
                real_time_factor: gpu.real_time_factor,
                cpu_real_time_factor: cpu.map(|c| c.1),
                paper: config.paper,
                candidates_per_neighbour: gpu.candidates_per_neighbour,
                phases_ms: gpu.phases_ms,
                bytes_per_particle: gpu.bytes_per_particle,
                gpu_bytes: gpu.gpu_bytes,
                dispatches_per_step: gpu.dispatches_per_step,
                encode_ms: gpu.encode_ms,
                plugin: gpu.plugin,
                domain_volume,
                passes: gpu.passes,
            });
        }
    }
    println!();
    println!(
        "phase times: {}",
        if timestamped { "GPU timestamps around each phase" } else { "wall clock of each phase submitted alone (no timestamp queries)" }
    );
    println!("| configuration | solver | precision | adaptive | initial | avg particles | GPU steps/s | CPU steps/s | GPU/CPU | paper steps/s | GPU real time x | CPU real time x | candidates/neighbour | merge / interact / update / split ms | GPU MiB | bytes/particle | dispatches/step | record ms/step | domain m^3 |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // A figure the row does not have (the GPU columns of a dfsph row): `-`.
    let cell = |v: f64, digits: usize| if v.is_nan() { "-".to_string() } else { format!("{v:.digits$}") };
    for r in &rows {
        let cpu = r.cpu_steps_per_s.map_or("-".to_string(), |c| format!("{c:.2}"));
        let ratio = r.cpu_steps_per_s.map_or("-".to_string(), |c| cell(r.steps_per_s / c, 2));
        let paper = r.paper.map_or("-".to_string(), |p| format!("{p:.2}"));
        let cpu_rtf = r.cpu_real_time_factor.map_or("-".to_string(), |c| format!("{c:.5}"));
        let gpu_mib = if r.gpu_bytes > 0 { format!("{:.1}", r.gpu_bytes as f64 / (1 << 20) as f64) } else { "-".to_string() };
        let dispatches = if r.dispatches_per_step > 0 { r.dispatches_per_step.to_string() } else { "-".to_string() };
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {cpu} | {ratio} | {paper} | {} | {cpu_rtf} | {} | {} / {} / {} / {} | {gpu_mib} | {} | {dispatches} | {} | {:.4} |",
            r.name,
            r.solver,
            r.precision,
            if r.adaptive { "yes" } else { "no" },
            r.initial,
            cell(r.avg, 0),
            cell(r.steps_per_s, 2),
            cell(r.real_time_factor, 5),
            cell(r.candidates_per_neighbour, 2),
            cell(r.phases_ms[0], 2),
            cell(r.phases_ms[1], 2),
            cell(r.phases_ms[2], 2),
            cell(r.phases_ms[3], 2),
            cell(r.bytes_per_particle, 0),
            cell(r.encode_ms, 3),
            r.domain_volume
        );
    }
    for r in rows.iter().filter(|r| r.precision == Precision::Fp16) {
        if let Some(f32_row) = rows.iter().find(|o| o.name == r.name && o.solver == r.solver && o.precision == Precision::Fp32) {
            println!(
                "{} {}: FP16 / FP32 steps/s {:.2}, bytes/particle {:.0} / {:.0}",
                r.name,
                r.solver,
                r.steps_per_s / f32_row.steps_per_s,
                r.bytes_per_particle,
                f32_row.bytes_per_particle
            );
        }
    }
    for r in &rows {
        if let Some(p) = r.plugin {
            println!(
                "{} {} {}, recorded as the plugin does ({} iterations per solve instead of the cap): {} dispatches/step (cap: {}), {:.2} GPU steps/s (cap: {:.2}), {} truncated solves",
                r.name, r.solver, r.precision, p.iterations, p.dispatches, r.dispatches_per_step, p.steps_per_s, r.steps_per_s, p.truncated
            );
        }
    }
    if rows.iter().any(|r| !r.passes.passes.is_empty()) {
        println!("\nwhere the time goes (GPU timestamps around every pass, mean of three steps; the passes with the most time):");
        for r in rows.iter().filter(|r| !r.passes.passes.is_empty()) {
            let total = r.passes.total_ms();
            let top: Vec<String> = r
                .passes
                .by_time()
                .iter()
                .take(6)
                .map(|p| format!("{} {:.2} ms ({:.0}%)", p.label.trim_start_matches("sph:pass:"), p.ms, 100.0 * p.ms / total.max(1e-12)))
                .collect();
            println!("  {} {} {}: {total:.2} ms in {} pass labels; {}", r.name, r.solver, r.precision, r.passes.passes.len(), top.join(", "));
        }
    }
    if let Some(path) = json {
        let entries: Vec<String> = rows
            .iter()
            .map(|r| {
                // null for what the row does not have (the GPU figures of a dfsph row).
                let num = |v: f64, digits: usize| if v.is_nan() { "null".to_string() } else { format!("{v:.digits$}") };
                let dt_ms = |rtf: f64, steps: f64| num(1e3 * rtf / steps, 5);
                format!(
                    "  {{\"name\": \"{}\", \"solver\": \"{}\", \"adaptive\": {}, \"initial_particles\": {}, \"avg_particles\": {}, \"steps_per_s\": {}, \"cpu_steps_per_s\": {}, \"device\": \"{}\", \"paper_steps_per_s\": {}, \"candidates_per_neighbour\": {}, \"real_time_factor\": {}, \"cpu_real_time_factor\": {}, \"dt_ms\": {}, \"cpu_dt_ms\": {}, \"precision\": \"{}\", \"bytes_per_particle\": {}, \"gpu_bytes\": {}, \"dispatches_per_step\": {}, \"encode_ms_per_step\": {}, \"plugin_recorded_iterations\": {}, \"plugin_dispatches_per_step\": {}, \"plugin_steps_per_s\": {}, \"domain_volume\": {:.6}, \"pass_ms\": {}}}",
                    r.name,
                    r.solver,
                    r.adaptive,
                    r.initial,
                    num(r.avg, 1),
                    num(r.steps_per_s, 4),
                    r.cpu_steps_per_s.map_or("null".to_string(), |c| format!("{c:.4}")),
                    device.replace('"', "'"),
                    r.paper.map_or("null".to_string(), |p| format!("{p}")),
                    num(r.candidates_per_neighbour, 3),
                    num(r.real_time_factor, 6),
                    r.cpu_real_time_factor.map_or("null".to_string(), |c| format!("{c:.6}")),
                    dt_ms(r.real_time_factor, r.steps_per_s),
                    match (r.cpu_real_time_factor, r.cpu_steps_per_s) {
                        (Some(rtf), Some(steps)) => dt_ms(rtf, steps),
                        _ => "null".to_string(),
                    },
                    r.precision,
                    num(r.bytes_per_particle, 1),
                    r.gpu_bytes,
                    r.dispatches_per_step,
                    num(r.encode_ms, 4),
                    r.plugin.map_or("null".to_string(), |p| p.iterations.to_string()),
                    r.plugin.map_or("null".to_string(), |p| p.dispatches.to_string()),
                    r.plugin.map_or("null".to_string(), |p| format!("{:.4}", p.steps_per_s)),
                    r.domain_volume,
                    if r.passes.passes.is_empty() {
                        "null".to_string()
                    } else {
                        format!("{{{}}}", r.passes.passes.iter().map(|p| format!("\"{}\": {:.4}", p.label.replace('"', "'"), p.ms)).collect::<Vec<_>>().join(", "))
                    }
                )
            })
            .collect();
        if let Err(e) = fs::write(&path, format!("[\n{}\n]\n", entries.join(",\n"))) {
            eprintln!("error: cannot write {path}: {e}");
            return ExitCode::from(1);
        }
        println!("\nwrote {path}");
    }
    ExitCode::SUCCESS
}
