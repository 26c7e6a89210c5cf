//! `bench --sweep [--quick] [--no-gpu]`: the default solver at every size (issue 37). The dam break
//! and the `obstacle` scene over particle counts from 1,000 to 40,000, fixed and adaptive, 0.5 s
//! each: the CPU reference at every count, the GPU path up to 4,000 (lavapipe is slow). One row per run: the
//! fastest particle and the densest over every step, the
//! unconverged solves and the real-time factor; a run passes with no fault (non-finite value or
//! runaway, `FluidStats::fault`) and v_max below [`BOUND_OVER_RITTER`] times the scene's ideal
//! front speed `2 sqrt(g H)` (Ritter's, for a column of height `H`): 5 m/s for the dam break
//! (`H` = 0.2 m, 2.8 m/s; issue 37's bound), 8.3 m/s for the `obstacle` scene (`H` = 0.55 m,
//! 4.65 m/s: its surge is that much faster).

use std::time::Instant;

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;

/// The bound on v_max over the ideal front speed `2 sqrt(g H)`: 5 m/s in the dam break.
const BOUND_OVER_RITTER: f32 = 5.0 / 2.8014;

/// Ritter's front speed `2 sqrt(g H)` of a scene's water column (m/s), `H` its block's height.
fn ritter_speed(scene: &SceneDescription) -> f32 {
    let height = scene.blocks.iter().map(|b| b.max.y - b.min.y).fold(0.0, f32::max);
    2.0 * (scene.sph.gravity.length() * height).sqrt()
}

/// What one run measured.
struct Row {
    particles: (u32, u32),
    steps: u64,
    v_max: f32,
    rho_max: f32,
    unconverged: u64,
    real_time_factor: f64,
    fault: Option<String>,
}

fn cpu_run(scene: &SceneDescription, t_end: f64) -> Result<Row, String> {
    let mut solver = ReferenceSolver::new(scene).map_err(|e| e.to_string())?;
    let first = solver.particles().len() as u32;
    let mut row = Row { particles: (first, first), steps: 0, v_max: 0.0, rho_max: 0.0, unconverged: 0, real_time_factor: 0.0, fault: None };
    let start = Instant::now();
    while solver.time() < t_end {
        match solver.step() {
            Ok(s) => {
                row.v_max = row.v_max.max(s.v_max);
                row.rho_max = row.rho_max.max(s.rho_max);
                row.unconverged = s.unconverged_solves;
                row.steps = s.step;
                row.particles.1 = s.particles;
            }
            Err(e) => {
                row.fault = Some(e.to_string());
                break;
            }
        }
    }
    row.real_time_factor = solver.time() / start.elapsed().as_secs_f64().max(1e-9);
    Ok(row)
}

fn gpu_run(ctx: &GpuContext, scene: &SceneDescription, t_end: f64) -> Result<Row, String> {
    let particles = scene.spawn_particles().map_err(|e| e.to_string())?;
    let capacity = scene.adaptive.particle_capacity.min((6 * particles.len() as u32).max(65_536));
    let sim = GpuSimulation::new(ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity).map_err(|e| e.to_string())?;
    let first = particles.len() as u32;
    let mut row = Row { particles: (first, first), steps: 0, v_max: 0.0, rho_max: 0.0, unconverged: 0, real_time_factor: 0.0, fault: None };
    let start = Instant::now();
    loop {
        sim.step(ctx, 1);
        let state = sim.read_state(ctx);
        let mut stats = sim.read_stats(ctx).to_fluid_stats();
        stats.step = state.step as u64;
        row.steps = stats.step;
        row.particles.1 = stats.particles;
        row.unconverged = state.unconverged_solves as u64;
        if let Some(fault) = stats.fault(scene.sph.max_speed) {
            row.fault = Some(fault);
            break;
        }
        row.v_max = row.v_max.max(stats.v_max);
        row.rho_max = row.rho_max.max(stats.rho_max);
        if state.time() >= t_end {
            row.real_time_factor = state.time() / start.elapsed().as_secs_f64().max(1e-9);
            break;
        }
    }
    Ok(row)
}

/// Runs the sweep; returns whether every run passed.
pub fn run(quick: bool, gpu: bool) -> Result<bool, String> {
    let counts: &[u32] = if quick { &[1000, 4000, 16000] } else { &[1000, 2000, 3000, 4000, 6000, 8000, 12000, 16000, 24000, 40000] };
    let gpu_limit = if quick { 2000 } else { 4000 };
    let t_end = 0.5;
    let ctx = if gpu { Some(GpuContext::new().map_err(|e| e.to_string())?) } else { None };
    if let Some(ctx) = &ctx {
        println!("sweep: GPU {} ({})", ctx.adapter.name, ctx.adapter.backend);
    }
    println!("sweep: {t_end} s each; bound v_max < {BOUND_OVER_RITTER:.3} x 2 sqrt(g H) (5 m/s in the dam break); v_max and rho_max over every step");
    println!("{:<10} {:<4} {:>6} {:<8} {:>15} {:>6} {:>8} {:>8} {:>13} {:>11} {:>9}  verdict", "scene", "on", "n", "sampling", "particles", "steps", "v_max", "/ritter", "rho_max/rho0", "unconverged", "rtf");
    let (mut runs, mut passed) = (0, 0);
    for name in ["dam_break", "obstacle"] {
        for &n in counts {
            for adaptive in [false, true] {
                let mut scene = SceneDescription::resolve(name, Some(n)).map_err(|e| e.to_string())?;
                scene.adaptive.enabled = adaptive;
                let mut backends: Vec<&str> = vec!["cpu"];
                if ctx.is_some() && n <= gpu_limit {
                    backends.push("gpu");
                }
                for backend in backends {
                    let row = match (backend, &ctx) {
                        ("gpu", Some(ctx)) => gpu_run(ctx, &scene, t_end)?,
                        _ => cpu_run(&scene, t_end)?,
                    };
                    let ritter = ritter_speed(&scene);
                    let bound = BOUND_OVER_RITTER * ritter;
                    let ok = row.fault.is_none() && row.v_max < bound;
                    runs += 1;
                    passed += ok as u32;
                    let verdict = match (&row.fault, ok) {
                        (Some(f), _) => format!("FAULT: {f}"),
                        (None, true) => "ok".to_string(),
                        (None, false) => format!("v_max above {bound:.2} m/s"),
                    };
                    println!(
                        "{:<10} {:<4} {:>6} {:<8} {:>7}->{:<7} {:>6} {:>8.3} {:>8.3} {:>13.4} {:>11} {:>9.5}  {verdict}",
                        name,
                        backend,
                        n,
                        if adaptive { "adaptive" } else { "fixed" },
                        row.particles.0,
                        row.particles.1,
                        row.steps,
                        row.v_max,
                        row.v_max / ritter,
                        row.rho_max / scene.sph.rest_density,
                        row.unconverged,
                        row.real_time_factor,
                    );
                }
            }
        }
    }
    println!("sweep: {passed} of {runs} runs within the bounds");
    Ok(passed == runs)
}
