//! Headless runner: runs a scene without a window and writes statistics and particle snapshots.
//!
//! ```text
//! cargo run --release --example headless -- --scene <name|file.ron> --backend <gpu|cpu>
//!     --particles N --adaptive <on|off> (--time SECONDS | --steps N) --out DIR
//!     [--snapshot-every K] [--stats-every K] [--set key=value ...]
//! ```
//!
//! Outputs in `DIR`: `stats.csv` (one row per `--stats-every` steps, step 0 included),
//! `particles_<step>.ply` (every `--snapshot-every` steps, and always the first and last state),
//! and `scene.ron` (the scene with every parameter as run). Bad arguments end the program with exit
//! code 2 and a one-line reason; a failed run with exit code 1.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use bevy_adaptive_sph::output::{write_ply, write_stats_row, STATS_HEADER};
use bevy_adaptive_sph::overrides::ParamSet;
use bevy_adaptive_sph::params::MetaballParams;
use bevy_adaptive_sph::prelude::*;

const USAGE: &str = "usage: headless --scene <name|file.ron> [--backend gpu|cpu] [--particles N] [--adaptive on|off] \
(--time SECONDS | --steps N) [--out DIR] [--snapshot-every K] [--stats-every K] [--set key=value ...]";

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
    particles: Option<u32>,
    adaptive: Option<bool>,
    duration: Duration,
    out: Option<PathBuf>,
    snapshot_every: u64,
    stats_every: u64,
    sets: Vec<(String, String)>,
}

fn parse_args(raw: Vec<String>) -> Result<Args, String> {
    let mut args = Args {
        scene: "dam_break".into(),
        backend: Backend::Cpu,
        particles: None,
        adaptive: None,
        duration: Duration::Steps(100),
        out: None,
        snapshot_every: 0,
        stats_every: 1,
        sets: Vec::new(),
    };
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
    Ok(args)
}

/// The scene with the command line applied, validated.
fn build_scene(args: &Args) -> Result<SceneDescription, String> {
    let mut scene = SceneDescription::resolve(&args.scene, args.particles).map_err(|e| e.to_string())?;
    if let Some(on) = args.adaptive {
        scene.adaptive.enabled = on;
    }
    let mut metaball = MetaballParams::default();
    let mut set = ParamSet { sph: &mut scene.sph, adaptive: &mut scene.adaptive, metaball: &mut metaball };
    for (k, v) in &args.sets {
        set.set(k, v)?;
    }
    metaball.validate().map_err(|e| e.to_string())?;
    scene.validate().map_err(|e| e.to_string())?;
    Ok(scene)
}

fn main() -> ExitCode {
    let args = match parse_args(std::env::args().skip(1).collect()) {
        Ok(a) => a,
        Err(msg) => {
            eprintln!("error: {}", msg.lines().next().unwrap_or(&msg));
            return ExitCode::from(2);
        }
    };
    let scene = match build_scene(&args) {
        Ok(s) => s,
        Err(msg) => {
            eprintln!("error: {msg}");
            return ExitCode::from(2);
        }
    };
    if args.backend == Backend::Gpu {
        let adapter = match bevy_adaptive_sph::gpu::probe_adapter() {
            Ok(a) => format!("adapter found: {a}"),
            Err(e) => e.to_string(),
        };
        eprintln!("error: the GPU backend is not built yet; use --backend cpu (the CPU reference solver); {adapter}");
        return ExitCode::from(2);
    }
    match run_cpu(&args, &scene) {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::from(1)
        }
    }
}

fn snapshot(dir: &std::path::Path, step: u64, particles: &[Particle]) -> Result<(), String> {
    let path = dir.join(format!("particles_{step:06}.ply"));
    let mut w = BufWriter::new(File::create(&path).map_err(|e| format!("cannot create {}: {e}", path.display()))?);
    write_ply(&mut w, particles).and_then(|_| w.flush()).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn run_cpu(args: &Args, scene: &SceneDescription) -> Result<(), String> {
    let dir = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(&scene.name));
    fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    fs::write(dir.join("scene.ron"), scene.to_ron()).map_err(|e| format!("cannot write scene.ron: {e}"))?;
    let mut solver = ReferenceSolver::new(scene).map_err(|e| e.to_string())?;
    for w in solver.warnings() {
        eprintln!("warning: {w}");
    }
    let stats_path = dir.join("stats.csv");
    let mut csv = BufWriter::new(File::create(&stats_path).map_err(|e| format!("cannot create {}: {e}", stats_path.display()))?);
    let io = |e: std::io::Error| format!("cannot write {}: {e}", stats_path.display());
    writeln!(csv, "{STATS_HEADER}").map_err(io)?;
    let initial = solver.stats();
    write_stats_row(&mut csv, &initial).map_err(io)?;
    snapshot(&dir, 0, solver.particles())?;

    eprintln!(
        "running '{}' on the CPU reference: {} particles, adaptive {}, {}",
        scene.name,
        initial.particles,
        if scene.adaptive.enabled { "on" } else { "off" },
        match args.duration {
            Duration::Time(t) => format!("{t} s simulated"),
            Duration::Steps(n) => format!("{n} steps"),
        }
    );
    let start = Instant::now();
    let mut last_report = Instant::now();
    let (mut min_n, mut max_n) = (initial.particles, initial.particles);
    let (mut total_splits, mut total_merges, mut total_suppressed) = (0u64, 0u64, 0u64);
    let mut last = initial;
    loop {
        let done = match args.duration {
            Duration::Time(t) => solver.time() >= t - 1e-12,
            Duration::Steps(n) => solver.step_count() >= n,
        };
        if done {
            break;
        }
        let stats = solver.step().map_err(|e| e.to_string())?;
        min_n = min_n.min(stats.particles);
        max_n = max_n.max(stats.particles);
        total_splits += stats.splits as u64;
        total_merges += stats.merges as u64;
        total_suppressed += stats.suppressed_splits as u64;
        if stats.step % args.stats_every == 0 {
            write_stats_row(&mut csv, &stats).map_err(io)?;
        }
        if args.snapshot_every > 0 && stats.step % args.snapshot_every == 0 {
            snapshot(&dir, stats.step, solver.particles())?;
        }
        if last_report.elapsed().as_secs_f64() > 2.0 {
            last_report = Instant::now();
            let fraction = match args.duration {
                Duration::Time(t) => stats.time / t,
                Duration::Steps(n) => stats.step as f64 / n as f64,
            };
            eprintln!(
                "  {:5.1}%  step {}  t = {:.4} s  {} particles  {:.1} steps/s",
                100.0 * fraction.min(1.0),
                stats.step,
                stats.time,
                stats.particles,
                stats.step as f64 / start.elapsed().as_secs_f64()
            );
        }
        last = stats;
    }
    if last.step % args.stats_every != 0 {
        write_stats_row(&mut csv, &last).map_err(io)?;
    }
    csv.flush().map_err(io)?;
    if args.snapshot_every == 0 || last.step % args.snapshot_every != 0 {
        snapshot(&dir, last.step, solver.particles())?;
    }
    let wall = start.elapsed().as_secs_f64();
    let drift = (last.mass - initial.mass) / initial.mass;
    println!(
        "done: {} steps, {:.4} s simulated, {:.2} s wall ({:.1} steps/s); particles {} -> {} (min {}, max {}); \
         splits {}, merges {}, suppressed {}; mass drift {:.2e}; output in {}",
        last.step,
        last.time,
        wall,
        last.step as f64 / wall.max(1e-9),
        initial.particles,
        last.particles,
        min_n,
        max_n,
        total_splits,
        total_merges,
        total_suppressed,
        drift,
        dir.display()
    );
    Ok(())
}
