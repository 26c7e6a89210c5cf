//! The physics validation of the CPU reference, repeated on the GPU engine: conservation through
//! split and merge, the hydrostatic tank, the dam break, and long-run agreement of the statistics.

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::merge::{mass_and_momentum, momentum_scale};
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;

use super::dam_break::{check_front, column_of, front_of, time_scale};
use super::hydrostatic::{check_settled, tank_of, SETTLE_TIME};
use super::common::wcsph;

fn context() -> GpuContext {
    GpuContext::new().unwrap_or_else(|e| panic!("{e}"))
}

fn gpu(ctx: &GpuContext, scene: &SceneDescription, capacity: u32) -> GpuSimulation {
    let particles = scene.spawn_particles().unwrap();
    GpuSimulation::new(ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity).unwrap()
}

#[test]
fn gpu_split_and_merge_conserve_mass_and_momentum() {
    let ctx = context();
    let scene = wcsph(SceneDescription::dam_break(Some(3000)));
    let sim = gpu(&ctx, &scene, 40_000);
    let (mut splits, mut merges, mut worst) = (0u64, 0u64, 0.0f64);
    let mut check = |before: &[Particle], after: &[Particle]| {
        let (m0, p0) = mass_and_momentum(before);
        let (m1, p1) = mass_and_momentum(after);
        let dm = (m1 - m0).abs() / m0;
        let dp = (p1 - p0).length() / momentum_scale(before).max(1e-30);
        assert!(dm <= 1e-6 && dp <= 1e-6, "mass changed by {dm:e}, momentum by {dp:e} of sum m|v|");
        worst = worst.max(dm).max(dp);
    };
    for _ in 0..150 {
        let before = sim.read_particles(&ctx, 0);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        sim.encode_merge_phase(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let state = sim.read_state(&ctx);
        merges += state.merged as u64;
        check(&before, &ctx.read_back::<Particle>(&sim.particles[1], state.live as usize));
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        sim.encode_interact_phase(&mut encoder);
        sim.encode_update_phase(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let before = ctx.read_back::<Particle>(&sim.particles[1], state.live as usize);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        sim.encode_split_phase(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        splits += sim.read_state(&ctx).splits as u64;
        check(&before, &sim.read_particles(&ctx, 0));
    }
    println!("GPU, 150 adaptive steps: {splits} splits, {merges} merges; worst relative change of mass or momentum {worst:e}");
    assert!(splits > 200 && merges > 200, "too few events to test anything: {splits} splits, {merges} merges");
}

#[test]
fn gpu_hydrostatic_tank_settles() {
    // The reference test's tank at half its particles (1,000: lavapipe steps the 2,000-particle
    // tank at about 13 steps/s, 455 s for the 1.2 s), the same settling time and tolerances.
    let ctx = context();
    let (scene, height) = tank_of(1000);
    let sim = gpu(&ctx, &scene, 4096);
    while sim.read_state(&ctx).time() < SETTLE_TIME {
        sim.step(&ctx, 50);
    }
    let mut stats = sim.read_stats(&ctx).to_fluid_stats();
    let state = sim.read_state(&ctx);
    (stats.step, stats.time) = (state.step as u64, state.time());
    let report = check_settled(&sim.read_particles(&ctx, 0), &stats, &scene.sph, height);
    println!("hydrostatic (GPU, {}) {report}", ctx.adapter.name);
}

#[test]
fn gpu_surge_front_follows_martin_and_moyce() {
    // The reference test's column at half its particles (4,000: lavapipe steps 8,000 at about 4
    // steps/s, 670 s for the 0.28 s), the same tolerances.
    let ctx = context();
    let scene = column_of(4000);
    let (dx, t_scale) = (scene.min_spacing(), time_scale(&scene));
    let sim = gpu(&ctx, &scene, 16_384);
    let mut front: Vec<(f32, f32)> = vec![(0.0, 1.0)];
    loop {
        sim.step(&ctx, 10);
        let t = sim.read_state(&ctx).time() as f32 * t_scale;
        front.push((t, front_of(&sim.read_particles(&ctx, 0), dx)));
        if t > 3.2 {
            break;
        }
    }
    println!("dam break (GPU, {}, 4000 particles): {}", ctx.adapter.name, check_front(&front));
}

#[test]
fn gpu_and_reference_statistics_agree_over_a_long_run() {
    let ctx = context();
    let scene = wcsph(SceneDescription::dam_break(Some(2000)));
    let sim = gpu(&ctx, &scene, 32_768);
    let mut cpu = ReferenceSolver::new(&scene).unwrap();
    let steps = 600;
    for _ in 0..steps {
        cpu.step().unwrap();
    }
    sim.step(&ctx, steps);
    let c = cpu.stats();
    let mut g = sim.read_stats(&ctx).to_fluid_stats();
    g.time = sim.read_state(&ctx).time();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-30);
    let (dn, drho, dke, dt) = (
        rel(g.particles as f64, c.particles as f64),
        rel(g.rho_avg as f64, c.rho_avg as f64),
        rel(g.kinetic_energy, c.kinetic_energy),
        rel(g.time, c.time),
    );
    println!(
        "after {steps} adaptive steps: particles GPU {} / CPU {} ({:.2}%), mean density {:.3} / {:.3} ({:.3}%), \
         kinetic energy {:.4e} / {:.4e} ({:.2}%), time {:.5} / {:.5} s ({:.3}%), mass {:.6} / {:.6}",
        g.particles, c.particles, 100.0 * dn, g.rho_avg, c.rho_avg, 100.0 * drho, g.kinetic_energy, c.kinetic_energy,
        100.0 * dke, g.time, c.time, 100.0 * dt, g.mass, c.mass
    );
    assert!(dn < 0.03, "particle counts diverged");
    assert!(drho < 0.002, "mean densities diverged");
    assert!(dke < 0.05, "kinetic energies diverged");
    assert!(dt < 0.01, "simulated times diverged");
    assert!(rel(g.mass, c.mass) < 1e-5);
}
