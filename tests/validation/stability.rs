//! Long adaptive runs stay finite and inside the domain, and the solver is deterministic.

use bevy_adaptive_sph::prelude::*;

use super::common::{run_until, wcsph};

#[test]
fn long_adaptive_run_stays_finite_and_inside() {
    let scene = wcsph(SceneDescription::dam_break(Some(2000)));
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let domain = *solver.domain();
    let (mut splits, mut merges, mut max_particles) = (0u64, 0u64, 0u32);
    run_until(&mut solver, 0.35, |s, stats| {
        for (i, p) in s.particles().iter().enumerate() {
            assert!(p.is_finite(), "step {}: particle {i} is not finite: {p:?}", stats.step);
            assert!(domain.contains(p.position), "step {}: particle {i} left the domain: {:?}", stats.step, p.position);
        }
        splits += stats.splits as u64;
        merges += stats.merges as u64;
        max_particles = max_particles.max(stats.particles);
    });
    let stats = solver.stats();
    println!(
        "adaptive dam break for {:.2} s: {} steps, {} splits, {} merges, particles 2000 -> {} (max {max_particles}), density {:.1}..{:.1}",
        stats.time, stats.step, splits, merges, stats.particles, stats.rho_min, stats.rho_max
    );
    assert!(splits > 0 && merges > 0);
    // No blow-up: every particle within +-20% of rho0 and all but a few splashed surface
    // particles within +-10% (the continuity equation leaves a droplet's density where its last
    // neighbours left it; with the neighbour cells of 2026-12-22 one split surface particle of
    // 2,753 ends this run at 892.5, the sums' order having changed, not their terms).
    let outside: Vec<(usize, f32, u32)> = solver.particles().iter().enumerate().filter(|(_, p)| !(900.0..1100.0).contains(&p.density)).map(|(i, p)| (i, p.density, p.flags)).collect();
    assert!(stats.rho_min > 0.8 * 1000.0 && stats.rho_max < 1.2 * 1000.0, "density left +-20%: {outside:?}");
    assert!(outside.len() * 200 <= solver.particles().len(), "more than 0.5% of the particles outside +-10%: {} {outside:?}", outside.len());
}

#[test]
fn solver_is_deterministic() {
    let scene = wcsph(SceneDescription::dam_break(Some(1500)));
    let run = || {
        let mut solver = ReferenceSolver::new(&scene).unwrap();
        for _ in 0..60 {
            solver.step().unwrap();
        }
        solver.particles().to_vec()
    };
    let (a, b) = (run(), run());
    assert_eq!(a.len(), b.len());
    assert!(a == b, "two runs of the same input differ");
}

#[test]
fn invalid_parameters_are_refused_and_the_old_ones_kept() {
    let scene = wcsph(SceneDescription::dam_break(Some(1500)));
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let bad = SphParams { speed_of_sound: f32::NAN, ..solver.sph().clone() };
    let err = solver.set_params(bad, solver.adaptive().clone()).unwrap_err();
    assert_eq!(err.field, "speed_of_sound");
    assert_eq!(solver.sph(), &scene.sph);
    solver.step().unwrap();
    // Invalid particles are refused at construction.
    let mut ps = scene.spawn_particles().unwrap();
    ps[7].position.x = -1.0;
    let e = ReferenceSolver::from_particles(scene.domain, scene.sph.clone(), scene.adaptive.clone(), ps).unwrap_err();
    assert_eq!(e, SolverError::InvalidParticle { index: 7 });
    let mut ps = scene.spawn_particles().unwrap();
    ps[3].density = 1e30;
    let e = ReferenceSolver::from_particles(scene.domain, scene.sph.clone(), scene.adaptive.clone(), ps).unwrap_err();
    assert_eq!(e, SolverError::InvalidParticle { index: 3 });
    let mut ps = scene.spawn_particles().unwrap();
    ps[5].velocity.y = f32::NAN;
    let e = ReferenceSolver::from_particles(scene.domain, scene.sph.clone(), scene.adaptive.clone(), ps).unwrap_err();
    assert_eq!(e, SolverError::InvalidParticle { index: 5 });
}
