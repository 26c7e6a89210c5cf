//! Tests of the CPU reference's DFSPH step (`super`): momentum, the capped solve, the factor,
//! the warm start, the Chebyshev weights and the relaxation's stability.

use super::*;
use crate::scene::FluidDomain;

/// A cube of particles on a lattice at rest density, with mirror walls at its faces.
fn block(n: u32, dx: f32) -> (FluidDomain, Vec<Particle>) {
    let l = n as f32 * dx;
    let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::splat(l), cell_size: dx / 4.0 };
    let m = 1000.0 * dx * dx * dx;
    let mut ps = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let x = (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * dx;
                ps.push(Particle::new(x, Vec3::ZERO, m, 1000.0, kernel::smoothing_length(m, 1000.0, 1.3)));
            }
        }
    }
    (domain, ps)
}

fn constants(sph: &SphParams) -> DfsphConstants {
    DfsphConstants::new(sph, &AdaptiveParams { enabled: false, ..Default::default() })
}

#[test]
fn a_free_cloud_keeps_its_momentum() {
    // No wall within reach, no gravity: the pressure and viscous impulses come in equal and
    // opposite pairs, so the total momentum of a squeezed, sheared cloud of mixed masses is
    // kept to round-off while its velocities change.
    let dx = 0.01;
    let (small, mut ps) = block(10, dx);
    let centre = small.max * 0.5;
    for (n, p) in ps.iter_mut().enumerate() {
        if n % 4 == 0 {
            p.mass *= 2.0;
            p.h = kernel::smoothing_length(p.mass, 1000.0, 1.3);
        }
        p.velocity = -(p.position - centre) * 3.0 + Vec3::new(0.2 * (p.position.y - centre.y) / dx, 0.1, 0.0);
    }
    let domain = FluidDomain { min: Vec3::splat(-1.0), max: Vec3::splat(1.0), cell_size: dx / 4.0 };
    let sph = SphParams { gravity: Vec3::ZERO, viscosity: 0.2, ..Default::default() };
    let momentum = |ps: &[Particle]| ps.iter().map(|p| (p.mass * p.velocity).as_dvec3()).sum::<bevy::math::DVec3>();
    let scale: f64 = ps.iter().map(|p| (p.mass * p.velocity.length()) as f64).sum();
    let before = momentum(&ps);
    let original = ps.clone();
    let grid = NeighbourGrid::build(&ps, &domain);
    let report = step(&mut ps, &grid, &BoxBoundary::new(&domain, &sph), &constants(&sph), &AdaptiveParams::default(), 1e-3, &mut DfsphScratch::default(), &mut Vec::new());
    let changed: f64 = ps.iter().zip(&original).map(|(a, b)| (a.mass * (a.velocity - b.velocity).length()) as f64).sum();
    assert!(changed > 0.05 * scale, "the solve should act: {changed} of {scale} ({report:?})");
    let drift = (momentum(&ps) - before).length();
    assert!(drift < 1e-5 * scale, "momentum changed by {drift} (scale {scale})");
}

#[test]
fn a_solve_cut_off_by_the_iteration_cap_is_reported_and_stays_finite() {
    let dx = 0.01;
    let (small, mut ps) = block(10, dx);
    let centre = small.max * 0.5;
    for p in &mut ps {
        p.velocity = -(p.position - centre) * 20.0;
    }
    let domain = FluidDomain { min: Vec3::splat(-1.0), max: Vec3::splat(1.0), cell_size: dx / 4.0 };
    let sph = SphParams { gravity: Vec3::ZERO, solver_max_iterations: 1, solver_tolerance: 1e-6, divergence_tolerance: 1e-6, ..Default::default() };
    let grid = NeighbourGrid::build(&ps, &domain);
    let report = step(&mut ps, &grid, &BoxBoundary::new(&domain, &sph), &constants(&sph), &AdaptiveParams::default(), 1e-3, &mut DfsphScratch::default(), &mut Vec::new());
    assert!(!report.density.converged && report.density.iterations == 1, "{report:?}");
    assert!(report.density.error > 1e-6 && report.density.error.is_finite(), "{report:?}");
    assert!(ps.iter().all(|p| p.is_finite()), "a cut-off solve must not produce NaN");
}

#[test]
fn a_compressing_flow_is_stopped_and_an_expanding_one_left_alone() {
    // A free cube (no wall within reach), squeezed towards its centre: the solves must remove
    // the compression the velocity would cause; pulled apart, no tension appears.
    let dx = 0.01;
    let (small, mut ps) = block(12, dx);
    let centre = small.max * 0.5;
    let domain = FluidDomain { min: Vec3::splat(-1.0), max: Vec3::splat(1.0), cell_size: dx / 4.0 };
    for p in &mut ps {
        p.velocity = -(p.position - centre) * 2.0; // 2 /s convergence: 6 rho0 / s of compression
    }
    let sph = SphParams { gravity: Vec3::ZERO, viscosity: 0.0, solver_tolerance: 1e-4, time_step: 1e-3, ..Default::default() };
    let boundary = BoxBoundary::new(&domain, &sph);
    let grid = NeighbourGrid::build(&ps, &domain);
    let mut inter = Vec::new();
    let mut squeezed = ps.clone();
    let report = step(&mut squeezed, &grid, &boundary, &constants(&sph), &AdaptiveParams::default(), 1e-3, &mut DfsphScratch::default(), &mut inter);
    assert!(report.density.converged && report.divergence.converged, "{report:?}");
    // The velocity field left is (nearly) divergence free: the mean speed of the interior
    // (full neighbourhoods, more than two supports from the free surface) drops.
    let inner: Vec<usize> = (0..ps.len()).filter(|&i| (ps[i].position - centre).abs().max_element() < 3.0 * dx).collect();
    let speed = |ps: &[Particle]| inner.iter().map(|&i| ps[i].velocity.length()).sum::<f32>() / inner.len() as f32;
    assert!(speed(&squeezed) < 0.25 * speed(&ps), "squeezing survived the solve: {} -> {}", speed(&ps), speed(&squeezed));
    assert!(squeezed.iter().all(|p| p.warm_start[0] >= 0.0 && p.warm_start[1] >= 0.0));
    // Pulled apart: nothing pulls back.
    let mut pulled: Vec<Particle> = ps.iter().map(|p| Particle { velocity: -p.velocity, ..*p }).collect();
    let before = pulled.clone();
    step(&mut pulled, &grid, &boundary, &constants(&sph), &AdaptiveParams::default(), 1e-3, &mut DfsphScratch::default(), &mut inter);
    let kept = pulled.iter().zip(&before).map(|(a, b)| a.velocity.dot(b.velocity) / b.velocity.length_squared().max(1e-12)).sum::<f32>() / ps.len() as f32;
    assert!(kept > 0.99, "an expanding flow was braked (kept {kept} of its velocity)");
}

#[test]
fn the_factor_predicts_one_particles_correction_exactly_with_unequal_masses() {
    // alpha is exact for a single stiffness acting alone: moving a's neighbours by its
    // stiffness alone cancels a's predicted density error to first order.
    let dx = 0.01;
    let (domain, mut ps) = block(8, dx);
    for (n, p) in ps.iter_mut().enumerate() {
        if n % 3 == 0 {
            p.mass *= 2.0;
            p.h = kernel::smoothing_length(p.mass, 1000.0, 1.3);
        }
    }
    let sph = SphParams::default();
    let boundary = BoxBoundary::new(&domain, &sph);
    let grid = NeighbourGrid::build(&ps, &domain);
    let mut inter = Vec::new();
    let fields = gather(&ps, &grid, &boundary, &[], &constants(&sph).interaction, 1.3, &mut DfsphScratch::default(), &mut inter);
    let a = 4 * 64 + 4 * 8 + 4; // an interior particle
    let dt = 1e-3;
    let error = 5.0; // rho* - rho0, kg/m^3
    let mut dk = vec![0.0f32; ps.len()];
    dk[a] = fields.alpha[a] * error / (dt * dt);
    let mut v = vec![Vec3::ZERO; ps.len()];
    apply_stiffness(&fields, &dk, dt, &mut v);
    let mut rates = vec![0.0; ps.len()];
    density_rates(&fields, &v, &mut rates);
    let change = dt * rates[a];
    assert!((change + error).abs() < 1e-3 * error, "predicted change {change} for an error {error}");
}

#[test]
fn a_resting_block_on_the_floor_keeps_its_hydrostatic_stiffness() {
    // A 1-step check of the warm start: a settled column's stiffness reproduces P = rho g depth
    // within the discretisation, and the step leaves it nearly at rest.
    let dx = 0.01;
    let (mut domain, ps) = block(10, dx);
    domain.max.y = 0.3; // room above the water
    let sph = SphParams { viscosity: 0.05, time_step: 2e-3, ..Default::default() };
    let boundary = BoxBoundary::new(&domain, &sph);
    let adaptive = AdaptiveParams { enabled: false, ..Default::default() };
    let k = DfsphConstants::new(&sph, &adaptive);
    let mut ps = ps;
    let mut inter = Vec::new();
    let mut last = DfsphReport::default();
    for _ in 0..200 {
        let grid = NeighbourGrid::build(&ps, &domain);
        last = step(&mut ps, &grid, &boundary, &k, &adaptive, last.dt.max(1e-4), &mut DfsphScratch::default(), &mut inter);
    }
    let v_max = ps.iter().map(|p| p.velocity.length()).fold(0.0, f32::max);
    assert!(v_max < 0.05, "the block still moves at {v_max} m/s after 200 steps ({last:?})");
    assert!(last.density.iterations <= 10, "a resting block should need few iterations: {last:?}");
    // Bottom layer: P = kappa rho against rho0 g H (H = 0.1 m).
    let bottom: Vec<f32> = ps.iter().filter(|p| p.position.y < 0.02).map(|p| p.warm_start[0] * p.density).collect();
    let mean = bottom.iter().sum::<f32>() / bottom.len() as f32;
    let expected = 1000.0 * 9.81 * 0.1 * 0.9; // the bottom layer's mean depth is ~0.9 H
    assert!((mean - expected).abs() < 0.15 * expected, "bottom pressure {mean} Pa vs {expected} Pa");
}
#[test]
fn the_chebyshev_weights_fall_to_the_optimum_and_are_one_without_acceleration() {
    let mut omega = 1.0;
    for n in 0..50 {
        omega = chebyshev_weight(n, omega, 0.0);
        assert_eq!(omega, 1.0, "iteration {n}");
    }
    // With rho = 0.9: 1, then 2 / (2 - 0.81), then falling towards 2 / (1 + sqrt(1 - 0.81)).
    let optimum = 2.0 / (1.0 + (1.0f32 - 0.81).sqrt());
    assert_eq!(chebyshev_weight(0, 1.0, 0.9), 1.0);
    let mut omega = chebyshev_weight(1, 1.0, 0.9);
    assert_eq!(omega, 2.0 / (2.0 - 0.9f32 * 0.9));
    for n in 2..50 {
        let last = omega;
        omega = chebyshev_weight(n, omega, 0.9);
        assert!(omega <= last && omega > optimum - 1e-5, "iteration {n}: {omega} after {last}");
    }
    assert!((omega - optimum).abs() < 1e-4, "{omega} against {optimum}");
    // At a weight of 1 the update is the plain one, bit for bit; above it, it extrapolates.
    for (k, target, previous) in [(3.0f32, 0.7f32, -0.2f32), (1.0, -5.0, 0.3), (0.0, 1e-3, 0.0)] {
        assert_eq!(jacobi_update(k, target, RELAXATION, 1.0, previous), (k + RELAXATION * target).max(0.0));
    }
    assert_eq!(jacobi_update(1.0, 1.0, RELAXATION, 1.5, 0.2), 1.0 + 1.5 * RELAXATION + 0.5 * 0.2);
    assert_eq!(jacobi_update(1.0, -10.0, RELAXATION, 1.5, 0.2), 0.0, "projected");
}

#[test]
fn chebyshev_acceleration_settles_a_block_in_fewer_iterations() {
    // The resting block of the warm-start test with 4 ms steps, where the constant-density
    // solve takes many iterations: accelerated, it takes far fewer and ends as still, with the
    // same hydrostatic pressure.
    let run = |acceleration: f32| {
        let dx = 0.01;
        let (mut domain, mut ps) = block(10, dx);
        domain.max.y = 0.3;
        let sph = SphParams { time_step: 4e-3, solver_acceleration: acceleration, ..Default::default() };
        let boundary = BoxBoundary::new(&domain, &sph);
        let adaptive = AdaptiveParams { enabled: false, ..Default::default() };
        let k = DfsphConstants::new(&sph, &adaptive);
        let (mut inter, mut last, mut iterations) = (Vec::new(), DfsphReport::default(), 0);
        for _ in 0..100 {
            let grid = NeighbourGrid::build(&ps, &domain);
            last = step(&mut ps, &grid, &boundary, &k, &adaptive, last.dt.max(1e-4), &mut DfsphScratch::default(), &mut inter);
            assert!(last.density.converged, "{last:?}");
            iterations += last.density.iterations;
        }
        let v_max = ps.iter().map(|p| p.velocity.length()).fold(0.0, f32::max);
        let bottom: Vec<f32> = ps.iter().filter(|p| p.position.y < 0.02).map(|p| p.warm_start[0] * p.density).collect();
        (iterations, v_max, bottom.iter().sum::<f32>() / bottom.len() as f32)
    };
    let (plain, accelerated) = (run(0.0), run(0.9));
    println!("100 steps of 4 ms: plain {plain:?}, accelerated {accelerated:?} (iterations, v_max, bottom pressure)");
    assert!((accelerated.0 as f32) < 0.7 * plain.0 as f32, "iterations {} against {}", accelerated.0, plain.0);
    assert!(plain.1 < 0.05 && accelerated.1 < 0.05, "still: {} and {} m/s", plain.1, accelerated.1);
    assert!((accelerated.2 - plain.2).abs() < 0.05 * plain.2, "bottom pressure {} against {} Pa", accelerated.2, plain.2);
}

#[test]
fn the_relaxation_keeps_the_jacobi_iteration_stable() {
    // Power iteration for the largest eigenvalue of D^-1 A (A: stiffness -> density change,
    // D its diagonal, the factor's denominator) on the interior of a lattice block.
    let dx = 0.01;
    let n = 14;
    let domain = FluidDomain { min: Vec3::splat(-1.0), max: Vec3::splat(1.0), cell_size: dx / 4.0 };
    let m = 1000.0 * dx * dx * dx;
    let mut ps = Vec::new();
    for k in 0..n { for j in 0..n { for i in 0..n {
        let x = Vec3::new(i as f32, j as f32, k as f32) * dx;
        ps.push(Particle::new(x, Vec3::ZERO, m, 1000.0, kernel::smoothing_length(m, 1000.0, 1.3)));
    }}}
    let sph = SphParams::default();
    let boundary = BoxBoundary::new(&domain, &sph);
    let grid = NeighbourGrid::build(&ps, &domain);
    let mut inter = Vec::new();
    let f = gather(&ps, &grid, &boundary, &[], &InteractionConstants::new(&sph, &AdaptiveParams::default()), 1.3, &mut DfsphScratch::default(), &mut inter);
    // power iteration on D^-1 A restricted to interior: A k = -(rate change)/dt^2*... use dt=1
    let np = ps.len();
    let interior = |i: usize| { let p = ps[i].position / dx; p.min_element() > 3.5 && p.max_element() < (n as f32 - 4.5) };
    let mut k: Vec<f32> = (0..np).map(|i| if interior(i) { ((i * 7919) % 13) as f32 - 6.0 } else { 0.0 }).collect();
    let mut lambda = 0.0;
    for _ in 0..200 {
        let mut v = vec![Vec3::ZERO; np];
        apply_stiffness(&f, &k, 1.0, &mut v);
        let mut rates = vec![0.0; np];
        density_rates(&f, &v, &mut rates);
        // (D^-1 A k)_i = -rate_i * alpha_i
        let next: Vec<f32> = (0..np).map(|i| if interior(i) { -rates[i] * f.alpha[i] } else { 0.0 }).collect();
        let nk: f32 = k.iter().map(|x| x * x).sum::<f32>().sqrt();
        let nn: f32 = next.iter().map(|x| x * x).sum::<f32>().sqrt();
        lambda = nn / nk;
        k = next.iter().map(|x| x / nn).collect();
    }
    println!("largest eigenvalue of D^-1 A: {lambda}");
    assert!(lambda > 2.0, "the unrelaxed iteration would be stable ({lambda}): the relaxation costs iterations for nothing");
    assert!(RELAXATION * lambda < 1.9, "the relaxed iteration is not stable: {RELAXATION} * {lambda}");
}

/// The safeguard cuts the relaxation when the zigzagging error grows from one same-phase
/// iteration to the next (the divergence of the dam break's step 112, issue 37), and never while
/// it falls; after a cut it watches two more errors before the next.
#[test]
fn the_safeguard_cuts_the_relaxation_only_when_the_error_grows() {
    // The measured zigzag of the diverging solve (x 1e-3): the cut comes at the 8th error, 1.105 >
    // 1.084 two iterations before.
    let diverging = [1.150, 1.121, 1.079, 1.090, 1.045, 1.084, 1.035, 1.105, 1.058, 1.160];
    let mut guard = Safeguard::default();
    let mut cuts = Vec::new();
    for (k, e) in diverging.iter().enumerate() {
        let before = guard.relaxation;
        guard.observe(e * 1e-3);
        if guard.relaxation < before {
            cuts.push(k);
        }
    }
    assert_eq!(cuts, vec![7, 9], "{cuts:?}");
    assert_eq!(guard.relaxation, RELAXATION * SAFEGUARD_FACTOR * SAFEGUARD_FACTOR);
    // A converging zigzag (each error below the one two before) is left alone.
    let mut guard = Safeguard::default();
    for k in 0..60 {
        let e = 1e-2 * 0.9f32.powi(k) * if k % 2 == 0 { 1.0 } else { 1.08 };
        guard.observe(e);
    }
    assert_eq!(guard.relaxation, RELAXATION);
}
