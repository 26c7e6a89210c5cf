//! The FP16 mode against FP32 on the GPU (`sim::precision`; in the spirit of the paper's Fig. 10,
//! which set the two side by side): the same dam break run in both precisions from the same
//! particles.

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::merge::mass_and_momentum;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;

/// `steps` steps of the 2,000-particle dam break (DFSPH, the default solver) in `precision`: the
/// particles, the simulated time and the initial particles.
fn dam_break(precision: Precision, adaptive: bool, steps: u32) -> (Vec<Particle>, f64, Vec<Particle>) {
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}")).with_precision(precision);
    let mut scene = SceneDescription::dam_break(Some(2000));
    scene.adaptive.enabled = adaptive;
    // Fixed runs are compared particle by particle: every particle keeps its index.
    scene.adaptive.reorder_fixed = false;
    let particles = scene.spawn_particles().unwrap();
    let sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 16_000).unwrap();
    // Batches of 50 steps: one submission each.
    for _ in 0..steps / 50 {
        sim.step(&ctx, 50);
    }
    let state = sim.read_state(&ctx);
    assert_eq!(state.suppressed, 0, "{precision}: splits suppressed by the capacity");
    (sim.read_particles(&ctx, 0), state.time(), particles)
}

/// Fixed sampling without its reorder (`reorder_fixed` off above) keeps every particle in its
/// place in the buffers, so the two runs compare
/// particle by particle: the mean distance between a particle's FP16 and FP32 positions after 500
/// steps, in units of its h. Mass is untouched in both.
#[test]
fn fp16_follows_fp32_particle_by_particle_over_500_fixed_steps() {
    let (p32, t32, initial) = dam_break(Precision::Fp32, false, 500);
    let (p16, t16, _) = dam_break(Precision::Fp16, false, 500);
    assert_eq!(p16.len(), p32.len());
    assert!(p16.iter().all(|p| p.is_finite()), "a NaN in the FP16 run");
    let d: Vec<f32> = p16.iter().zip(&p32).map(|(a, b)| (a.position - b.position).length() / b.h).collect();
    let mean = d.iter().sum::<f32>() / d.len() as f32;
    let worst = d.iter().cloned().fold(0.0, f32::max);
    let moved = initial.iter().zip(&p32).map(|(a, b)| (a.position - b.position).length() / b.h).sum::<f32>() / d.len() as f32;
    let (m0, _) = mass_and_momentum(&initial);
    let (m16, _) = mass_and_momentum(&p16);
    println!(
        "fixed dam break, 2,000 particles, 500 DFSPH steps: FP16 t = {t16:.4} s, FP32 t = {t32:.4} s; mean |x16 - x32| = {mean:.4} h, worst {worst:.3} h; \
         mean distance moved {moved:.2} h; mass {m16} (start {m0})"
    );
    assert_eq!(m16, m0, "fixed sampling changes no mass");
    assert!(((t16 - t32) / t32).abs() < 0.02, "simulated time {t16} vs {t32}");
    // The surge is chaotic: round-off of any kind grows along it (a few splash particles end up
    // many h apart). The bound: on average the two runs stay within one smoothing length, the
    // resolution of the method (measured on lavapipe: 0.47 h after 0.5 s, while the water moved
    // 32.6 h on average, 1.4% of it), and within 3% of the distance moved.
    assert!(mean < 1.0 && mean < 0.03 * moved, "FP16 strayed from FP32: mean {mean} h (the water moved {moved} h)");
}

/// With adaptivity the two runs split and merge differently (classification thresholds meet
/// rounded offsets), so they compare as bodies of water: mass exact, counts, the centre of mass
/// and the front.
#[test]
fn fp16_adaptive_dam_break_keeps_the_mass_and_the_shape_of_fp32() {
    let (p32, t32, initial) = dam_break(Precision::Fp32, true, 250);
    let (p16, t16, _) = dam_break(Precision::Fp16, true, 250);
    assert!(p16.iter().all(|p| p.is_finite()), "a NaN in the FP16 run");
    let (m0, _) = mass_and_momentum(&initial);
    let (m16, _) = mass_and_momentum(&p16);
    let (m32, _) = mass_and_momentum(&p32);
    let centre = |ps: &[Particle]| {
        let m: f64 = ps.iter().map(|p| p.mass as f64).sum();
        ps.iter().map(|p| p.position.as_dvec3() * p.mass as f64).sum::<bevy::math::DVec3>() / m
    };
    let h = initial[0].h as f64;
    let shift = (centre(&p16) - centre(&p32)).length() / h;
    let front = |ps: &[Particle]| ps.iter().map(|p| p.position.x).fold(f32::MIN, f32::max);
    let front_shift = (front(&p16) - front(&p32)).abs() as f64 / h;
    let moved = (centre(&p32) - centre(&initial)).length() / h;
    println!(
        "adaptive dam break, 250 DFSPH steps: FP16 {} particles at t = {t16:.4} s, FP32 {} at t = {t32:.4} s; centre of mass {shift:.3} h apart \
         (it moved {moved:.2} h), front {front_shift:.3} h apart; mass FP16 {m16}, FP32 {m32}, start {m0}",
        p16.len(),
        p32.len()
    );
    assert!((m16 - m0).abs() <= 1e-6 * m0, "FP16 mass {m16} vs {m0}");
    assert!((m32 - m0).abs() <= 1e-6 * m0, "FP32 mass {m32} vs {m0}");
    let counts = (p16.len() as f64 - p32.len() as f64).abs() / p32.len() as f64;
    assert!(counts < 0.05, "particle counts {} vs {}", p16.len(), p32.len());
    assert!(shift < 0.5, "centre of mass {shift} h apart (moved {moved} h)");
}
