//! Emitters and drains (issue 11 item 5): the GPU against the reference step by step with both
//! (counts exact, removed mass to round-off), and a fountain that runs at a steady count with
//! its mass balanced: `initial + emitted = live + removed`.

use bevy::math::Vec3;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::merge::mass_and_momentum;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;
use super::common::wcsph;

fn context() -> GpuContext {
    GpuContext::new().unwrap_or_else(|e| panic!("{e}"))
}

/// The dam break with a nozzle pouring down beside the column and two drains: a ball cutting the
/// column's top corner (it drains from the first step) and a box on the floor under the nozzle.
fn poured_dam_break(particles: u32) -> SceneDescription {
    let mut scene = wcsph(SceneDescription::dam_break(Some(particles)));
    let a = SceneDescription::DAM_BREAK_A;
    let dx = scene.blocks[0].spacing();
    scene.emitters.push(FluidEmitter::new(Vec3::new(3.0 * a, 2.2 * a, 0.25 * a), Vec3::new(0.0, -1.5, 0.0), 1.6 * dx, dx));
    scene.drains.push(FluidDrain::sphere(Vec3::new(a, 2.0 * a, 0.25 * a), 0.45 * a));
    scene.drains.push(FluidDrain::cuboid(Vec3::new(2.5 * a, 0.0, 0.0), Vec3::new(3.5 * a, 0.6 * a, 0.5 * a)));
    scene
}

#[test]
fn gpu_emitters_and_drains_track_the_reference() {
    let ctx = context();
    let scene = poured_dam_break(2500);
    scene.validate().unwrap();
    let mut cpu = ReferenceSolver::new(&scene).unwrap();
    let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, cpu.particles(), 20_000).unwrap();
    gpu.set_emitters(&ctx, &scene.emitters, &scene.sph).unwrap();
    gpu.set_drains(&ctx, &scene.domain, &scene.drains).unwrap();
    let (m0, _) = mass_and_momentum(cpu.particles());
    let n0 = cpu.particles().len() as u64;
    let mut worst_position = 0.0f32;
    let (mut drained, mut steps_draining) = (0u64, 0);
    for step in 1..=20 {
        let stats = cpu.step().unwrap();
        gpu.step(&ctx, 1);
        let state = gpu.read_state(&ctx);
        assert_eq!(state.live, stats.particles, "step {step}: particle count");
        assert_eq!(state.splits, stats.splits, "step {step}: splits");
        assert_eq!(state.merged, stats.merges, "step {step}: merges");
        assert_eq!(state.drained, stats.drained, "step {step}: drained");
        assert_eq!(state.total_drained as u64, stats.total_drained, "step {step}: total drained");
        let (gm, cm) = (state.removed_mass(), stats.removed_mass);
        assert!((gm - cm).abs() <= 1e-5 * cm.max(1e-12), "step {step}: removed mass {gm} vs {cm}");
        drained = stats.total_drained;
        steps_draining += (stats.drained > 0) as u32;
        let g = gpu.read_particles(&ctx, 0);
        for (a, b) in g.iter().zip(cpu.particles()) {
            worst_position = worst_position.max((a.position - b.position).length() / b.h);
        }
        // Only a child of a split can be inside a drain after a step (the drains act before the
        // split writes; the child goes at the next step).
        let inside = |p: &&Particle| scene.drains.iter().any(|d| d.contains(p.position));
        assert!(g.iter().filter(inside).all(|p| p.flags & ParticleFlags::SPLIT != 0), "step {step}: a particle inside a drain survived");
    }
    let (m_gpu, _) = mass_and_momentum(&gpu.read_particles(&ctx, 0));
    let stats = cpu.stats();
    println!(
        "20 steps with an emitter and two drains: counts agree; {drained} particles ({:.6} kg) drained in {steps_draining} steps; worst position difference {worst_position:e} h; mass {m_gpu} + {} vs start {m0}",
        stats.removed_mass, stats.removed_mass
    );
    assert!(drained > 0 && steps_draining >= 2, "the drains removed nothing");
    // Emitted particles: the count's change not explained by splits, merges and drains.
    let emitted = stats.particles as u64 + drained + stats.total_merges - 3 * stats.total_splits - n0;
    let m_e = (scene.sph.rest_density * scene.emitters[0].spacing.powi(3)) as f64;
    assert!(emitted > 0 && emitted.is_multiple_of(scene.emitters[0].layer_offsets().len() as u64), "emitted {emitted}: whole layers");
    let balance = stats.mass + stats.removed_mass;
    assert!((balance - (m0 + emitted as f64 * m_e)).abs() <= 1e-6 * m0, "mass {balance} vs {m0} + {emitted} x {m_e}");
    assert!(worst_position < 1e-3, "positions drifted apart: {worst_position} h");
    assert!((m_gpu - stats.mass).abs() <= 1e-6 * stats.mass, "live mass {m_gpu} vs {}", stats.mass);
}

/// A fountain: a nozzle pours down onto a drain that covers the floor, into which the dam-break
/// column falls too. Fixed sampling, so the count changes only by emission and drainage: the
/// column drains away and the count levels off at the stream in flight; the live mass plus the
/// removed mass is what was there plus what was poured (the nozzle's particles are heavier than
/// the column's, so the removed mass is not a multiple of one mass).
#[test]
fn a_fountain_runs_at_a_steady_count_with_its_mass_balanced() {
    let ctx = context();
    let mut scene = SceneDescription::dam_break(Some(1500));
    scene.adaptive.enabled = false;
    let a = SceneDescription::DAM_BREAK_A;
    let dx = scene.blocks[0].spacing();
    let nozzle = FluidEmitter::new(Vec3::new(4.5 * a, 2.5 * a, 0.25 * a), Vec3::new(0.0, -1.0, 0.0), 0.12 * a, 1.25 * dx);
    let drain = FluidDrain::cuboid(Vec3::ZERO, Vec3::new(6.0 * a, 0.5 * a, 0.5 * a));
    scene.emitters.push(nozzle);
    scene.drains.push(drain);
    scene.validate().unwrap();
    let particles = scene.spawn_particles().unwrap();
    let n0 = particles.len() as u32;
    let m0: f64 = particles.iter().map(|p| p.mass as f64).sum();
    let m_e = (scene.sph.rest_density * nozzle.spacing.powi(3)) as f64;
    let layer = nozzle.layer_offsets().len() as u32;
    let mut sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 8192).unwrap();
    sim.set_emitters(&ctx, &scene.emitters, &scene.sph).unwrap();
    sim.set_drains(&ctx, &scene.domain, &scene.drains).unwrap();
    let mut counts = Vec::new();
    let mut state = sim.read_state(&ctx);
    while state.time() < 1.0 {
        sim.step(&ctx, 10);
        state = sim.read_state(&ctx);
        counts.push((state.time(), state.live));
    }
    let late: Vec<u32> = counts.iter().filter(|(t, _)| *t > 0.6).map(|&(_, n)| n).collect();
    let (lo, hi) = (*late.iter().min().unwrap(), *late.iter().max().unwrap());
    let emitted = state.live + state.total_drained - n0;
    let mut stats = sim.read_stats(&ctx).to_fluid_stats();
    state.write_solver_stats(&mut stats);
    let balance = stats.mass + stats.removed_mass;
    let expect = m0 + emitted as f64 * m_e;
    println!(
        "fountain over {:.2} s ({} steps): {n0} -> {} particles, {emitted} emitted ({} layers of {layer}), {} drained; \
         count over the last 0.4 s {lo}..{hi}; mass {:.6} + removed {:.6} = {balance:.6} vs {expect:.6}",
        state.time(), state.step, state.live, emitted / layer, state.total_drained, stats.mass, stats.removed_mass
    );
    assert_eq!(state.total_splits + state.total_merged, 0, "fixed sampling");
    assert!(emitted.is_multiple_of(layer), "whole layers");
    assert!(emitted >= 40 * layer, "the nozzle poured too little: {emitted}");
    assert!(state.total_drained > n0, "the column did not drain away: {} drained", state.total_drained);
    assert!(lo >= 3 * layer, "no stream in flight: {lo}");
    assert!(hi - lo <= 3 * layer, "the count does not level off: {lo}..{hi} (layers of {layer})");
    assert!((balance - expect).abs() <= 1e-5 * expect, "mass {balance} vs {expect}");
    let all = sim.read_particles(&ctx, 0);
    assert!(all.iter().all(|p| !drain.contains(p.position) && scene.domain.contains(p.position)), "a particle inside the drain or outside the domain");
}
