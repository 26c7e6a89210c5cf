//! Adaptive sampling keeps still water still, and adaptive runs agree with fixed ones.
//!
//! The still tank is the `hydrostatic` scene with adaptivity on (the crate's default): the surface
//! layer splits in the first step, co-located children merge, and after that the tank must stay at
//! rest. After `SETTLED_AFTER` seconds, at every sampled step:
//! - RMS speed `sqrt(2 KE / M)` below 0.01 m/s and `v_max` below 0.05 m/s;
//! - the largest density within 3% of the hydrostatic value at the floor,
//!   `rho0 (1 + rho0 g H / B)^(1/gamma)`;
//! - the mean density within 0.5% of `rho0`;
//! - splits + merges below 0.5% of the particles per 100 steps.

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;

use super::common::{run_until, wcsph};
use super::dam_break::{check_front, front_of, interpolate, time_scale};
use super::hydrostatic::check_settled;

/// The settling time after which the tank is checked (s).
const SETTLED_AFTER: f64 = 0.5;

/// The adaptive still tank at about `particles` particles and its water height.
fn adaptive_tank(particles: u32) -> (SceneDescription, f32) {
    let scene = wcsph(SceneDescription::hydrostatic(Some(particles)));
    assert!(scene.adaptive.enabled, "adaptivity is the default");
    let height = scene.blocks[0].max.y - scene.blocks[0].min.y;
    (scene, height)
}

/// The neighbour search's cost figure of the last step: candidates examined per real neighbour, and
/// the spread of `h` over the search's levels (`crate::neighbours`).
fn search_cost(solver: &ReferenceSolver) -> String {
    let (c, n) = solver.interactions().iter().fold((0u64, 0u64), |(c, n), i| (c + i.candidates as u64, n + i.neighbours as u64));
    let (lo, hi) = solver.particles().iter().fold((f32::INFINITY, 0.0f32), |(lo, hi), p| (lo.min(p.h), hi.max(p.h)));
    format!("neighbour search: {:.2} candidates per neighbour, h_max / h_min = {:.2}", c as f64 / n.max(1) as f64, hi / lo)
}

/// Running maxima of the still-tank criteria over the checked window.
#[derive(Default, Debug)]
struct StillTank {
    rms: f64,
    v_max: f32,
    rho_max: f32,
    rho_avg_error: f32,
    events: u64,
    steps: u64,
    particles: u32,
}

impl StillTank {
    fn sample(&mut self, stats: &FluidStats, rho0: f32) {
        self.rms = self.rms.max((2.0 * stats.kinetic_energy / stats.mass).sqrt());
        self.v_max = self.v_max.max(stats.v_max);
        self.rho_max = self.rho_max.max(stats.rho_max);
        self.rho_avg_error = self.rho_avg_error.max((stats.rho_avg - rho0).abs() / rho0);
        self.particles = stats.particles;
    }

    /// Asserts the criteria; returns a one-line report.
    fn check(&self, sph: &SphParams, height: f32) -> String {
        let rho0 = sph.rest_density;
        let floor = rho0 * (1.0 + rho0 * sph.gravity.length() * height / sph.tait_b()).powf(1.0 / sph.gamma);
        let per_100 = 100.0 * self.events as f64 / self.steps.max(1) as f64;
        let report = format!(
            "after {SETTLED_AFTER} s ({} steps): RMS speed <= {:.4} m/s, v_max <= {:.4} m/s, rho_max <= {:.2} \
             (floor value {floor:.2}), mean density error <= {:.3}%, {} splits + merges = {per_100:.2} per 100 steps \
             ({} particles)",
            self.steps,
            self.rms,
            self.v_max,
            self.rho_max,
            100.0 * self.rho_avg_error,
            self.events,
            self.particles
        );
        assert!(self.rms < 0.01, "the tank churns (RMS speed); {report}");
        assert!(self.v_max < 0.05, "the tank churns (v_max); {report}");
        assert!((self.rho_max - floor).abs() < 0.03 * floor, "largest density off the hydrostatic value; {report}");
        assert!(self.rho_avg_error < 0.005, "mean density off rho0; {report}");
        assert!(per_100 < 0.005 * self.particles as f64, "the particle count does not settle; {report}");
        report
    }
}

#[test]
fn adaptive_still_tank_stays_still_on_the_reference() {
    // 3,000 particles (6,000 until 2026-12-18: 890 s of the suite's tail for the same criteria).
    let (scene, height) = adaptive_tank(3000);
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let mut check = StillTank::default();
    let (mut splits, mut merges) = (0u64, 0u64);
    run_until(&mut solver, 1.5, |_, stats| {
        splits += stats.splits as u64;
        merges += stats.merges as u64;
        if stats.time >= SETTLED_AFTER {
            check.sample(stats, scene.sph.rest_density);
            check.events += (stats.splits + stats.merges) as u64;
            check.steps += 1;
        }
    });
    let report = check.check(&scene.sph, height);
    println!("adaptive still tank (CPU reference, {splits} splits and {merges} merges in all): {report}; {}", search_cost(&solver));
    assert!(splits > 0 && merges > 0, "the test must exercise adaptivity: {splits} splits, {merges} merges");
    // The pressure-profile check of the fixed-sampling test, with its tolerances, on the scene as
    // shipped (see also hydrostatic::hydrostatic_tank_settles_to_the_hydrostatic_profile_with_adaptivity_on).
    let profile = check_settled(solver.particles(), &solver.stats(), solver.sph(), height);
    println!("adaptive still tank (CPU reference) {profile}");
}

#[test]
fn adaptive_still_tank_stays_still_on_the_gpu() {
    // Smaller than the reference test (lavapipe: 2,000 particles took 830 s): 1,000 particles
    // for 1 s, the same criteria after 0.5 s.
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    let (scene, height) = adaptive_tank(1000);
    let particles = scene.spawn_particles().unwrap();
    let sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 8192).unwrap();
    while sim.read_state(&ctx).time() < SETTLED_AFTER {
        sim.step(&ctx, 25);
    }
    let mut check = StillTank::default();
    let mut last_live = sim.read_state(&ctx).live;
    let totals = |s: &FluidStats| s.total_splits + s.total_merges;
    let start_totals = totals(&sim.read_stats(&ctx).to_fluid_stats());
    while sim.read_state(&ctx).time() < 1.0 {
        // One step at a time: the state holds the last step's split and merge counters.
        for _ in 0..25 {
            sim.step(&ctx, 1);
            let state = sim.read_state(&ctx);
            check.events += (state.splits + state.merged) as u64;
            check.steps += 1;
            assert_eq!(state.live, last_live + 3 * state.splits - state.merged, "live count and counters disagree");
            last_live = state.live;
        }
        check.sample(&sim.read_stats(&ctx).to_fluid_stats(), scene.sph.rest_density);
    }
    // The cumulative counters of the statistics (read by the plugin's oscillation monitor) agree
    // with the per-step ones.
    let end = sim.read_stats(&ctx).to_fluid_stats();
    assert_eq!(totals(&end) - start_totals, check.events, "cumulative counters disagree with the per-step ones");
    assert!(end.total_splits > 0, "the first steps split the surface layer");
    let report = check.check(&scene.sph, height);
    println!("adaptive still tank (GPU, {}, 1000 particles): {report}", ctx.adapter.name);
}

#[test]
fn adaptive_dam_break_keeps_the_kinetic_energy_of_the_fixed_one() {
    let energy_history = |adaptive: bool| {
        let mut scene = wcsph(SceneDescription::dam_break(Some(3000)));
        scene.adaptive.enabled = adaptive;
        let mut solver = ReferenceSolver::new(&scene).unwrap();
        let mut history = vec![(0.0f32, 0.0f32)];
        let mut monitor = AdaptivityMonitor::default();
        let start = std::time::Instant::now();
        run_until(&mut solver, 0.2, |_, stats| {
            history.push((stats.time as f32, stats.kinetic_energy as f32));
            // The default parameters do not cycle: the oscillation warning stays silent.
            if let Some(w) = monitor.observe(stats, &scene.adaptive) {
                panic!("false oscillation warning on the default dam break at step {}: {w}", stats.step);
            }
        });
        println!(
            "dam break, 3000 particles, adaptive {adaptive}: {} steps in {:.1} s, {} particles at 0.2 s; {}",
            solver.step_count(),
            start.elapsed().as_secs_f64(),
            solver.particles().len(),
            search_cost(&solver)
        );
        history
    };
    let fixed = energy_history(false);
    let adaptive = energy_history(true);
    let at = |h: &[(f32, f32)], t: f32| interpolate(h, t).expect("history covers t");
    let mut worst = (0.0f32, 0.0f32);
    let mut table = Vec::new();
    for k in 1..=20 {
        let t = 0.01 * k as f32;
        let (ef, ea) = (at(&fixed, t), at(&adaptive, t));
        let rel = (ea - ef).abs() / ef;
        if rel > worst.1 {
            worst = (t, rel);
        }
        if k % 5 == 0 {
            table.push(format!("t {t:.2}: {ea:.4e} / {ef:.4e} J"));
        }
    }
    println!(
        "dam break, 3000 particles: adaptive / fixed kinetic energy {}; largest difference {:.1}% at t = {:.2} s",
        table.join(", "),
        100.0 * worst.1,
        worst.0
    );
    assert!(worst.1 < 0.10, "the adaptive dam break's kinetic energy is {:.1}% off the fixed one's at t = {:.2} s", 100.0 * worst.1, worst.0);
}

#[test]
fn adaptive_surge_front_follows_martin_and_moyce() {
    // The fixed test's scene and tolerances (dam_break::surge_front_follows_martin_and_moyce) with
    // adaptivity on.
    // 4,000 particles (the fixed test's 8,000 until 2026-12-18: 560 s of the suite's tail).
    let scene = wcsph(SceneDescription::dam_break(Some(4000)));
    assert!(scene.adaptive.enabled);
    let (dx, t_scale) = (scene.min_spacing(), time_scale(&scene));
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let mut front: Vec<(f32, f32)> = vec![(0.0, 1.0)];
    let (mut splits, mut merges) = (0u64, 0u64);
    run_until(&mut solver, (3.2 / t_scale) as f64, |s, stats| {
        splits += stats.splits as u64;
        merges += stats.merges as u64;
        front.push((stats.time as f32 * t_scale, front_of(s.particles(), dx)));
    });
    println!(
        "adaptive dam break (CPU reference, 4000 -> {} particles, {splits} splits, {merges} merges): {}",
        solver.particles().len(),
        check_front(&front)
    );
    assert!(splits > 0 && merges > 0);
}

#[test]
fn thresholds_that_make_the_scheme_cycle_are_reported() {
    // An inner threshold just below the surface threshold: classification noise flips the same
    // particles between surface and inner, and they split and merge again and again.
    let mut scene = wcsph(SceneDescription::dam_break(Some(2000)));
    scene.adaptive.surface_threshold = 0.12;
    scene.adaptive.inner_threshold = 0.11;
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let mut monitor = AdaptivityMonitor::default();
    let mut warning = None;
    while warning.is_none() && solver.time() < 0.15 {
        let stats = solver.step().unwrap();
        warning = monitor.observe(&stats, &scene.adaptive).map(|w| (stats.step, w));
    }
    let (step, w) = warning.expect("the cycling thresholds were not reported within 0.15 s");
    let text = w.to_string();
    println!("cycling thresholds reported at step {step}: {text}");
    assert!(text.contains("surface_threshold = 0.12") && text.contains("inner_threshold = 0.11"), "{text}");
}
