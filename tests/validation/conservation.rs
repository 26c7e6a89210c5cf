//! Split and merge conserve total mass and linear momentum to round-off, over hundreds of adaptive
//! steps in which both happen many times.

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::merge::{mass_and_momentum, momentum_scale};
use super::common::wcsph;

#[test]
fn split_and_merge_conserve_mass_and_momentum() {
    let scene = wcsph(SceneDescription::dam_break(Some(3000)));
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let (mut splits, mut merges) = (0u64, 0u64);
    let (mut worst_mass, mut worst_momentum) = (0.0f64, 0.0f64);
    let check = |before: &[Particle], after: &[Particle]| {
        let (m0, p0) = mass_and_momentum(before);
        let (m1, p1) = mass_and_momentum(after);
        let scale = momentum_scale(before).max(1e-30);
        let dm = (m1 - m0).abs() / m0;
        let dp = (p1 - p0).length() / scale;
        assert!(dm <= 1e-6, "mass changed by {dm:e} (relative)");
        assert!(dp <= 1e-6, "momentum changed by {dp:e} of sum m|v|");
        (dm, dp)
    };
    for _ in 0..400 {
        let before = solver.particles().to_vec();
        let m = solver.merge_phase();
        let (dm, dp) = check(&before, solver.particles());
        worst_mass = worst_mass.max(dm);
        worst_momentum = worst_momentum.max(dp);
        merges += m.removed as u64;
        solver.interact_phase();
        solver.update_phase();
        let before = solver.particles().to_vec();
        let s = solver.split_phase();
        let (dm, dp) = check(&before, solver.particles());
        worst_mass = worst_mass.max(dm);
        worst_momentum = worst_momentum.max(dp);
        splits += s.splits as u64;
    }
    println!("400 adaptive steps: {splits} splits, {merges} merges; worst relative change: mass {worst_mass:e}, momentum {worst_momentum:e}");
    assert!(splits > 200, "too few splits to test anything: {splits}");
    assert!(merges > 200, "too few merges to test anything: {merges}");
}

#[test]
fn capacity_suppresses_splits_without_losing_particles() {
    let mut scene = wcsph(SceneDescription::dam_break(Some(2000)));
    scene.adaptive.particle_capacity = 2300;
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let (m0, _) = mass_and_momentum(solver.particles());
    let mut suppressed = 0u64;
    for _ in 0..20 {
        let s = solver.step().unwrap();
        assert!(s.particles <= 2300, "capacity exceeded: {}", s.particles);
        suppressed += s.suppressed_splits as u64;
    }
    let (m1, _) = mass_and_momentum(solver.particles());
    println!("capacity 2300: {suppressed} splits suppressed, {} particles", solver.particles().len());
    assert!(suppressed > 0, "the capacity never bound");
    assert!((m1 - m0).abs() <= 1e-6 * m0);
}
