//! Dam break against Martin & Moyce (1952), `n^2 = 2`: surge front `Z = z / a` against
//! `T = t sqrt(2 g / a)`.
//!
//! The simulated front leads the measured one by a nearly constant time: the experiment's front
//! needs a moment to start (the column is released by removing a barrier, and the floor is rough),
//! while the simulation releases the column instantaneously and slides without friction. We
//! therefore assert (1) the raw front within 25% of the data for T in [1, 3], and (2) the shape:
//! after the best time shift in [0, 0.4] the front is within 5% of every data point in [1, 3].

use bevy_adaptive_sph::prelude::*;

use super::common::{run_until, wcsph};

/// Martin & Moyce (1952), n^2 = 2: (T, Z).
const MARTIN_MOYCE: [(f32, f32); 15] = [
    (0.41, 1.11), (0.84, 1.22), (1.19, 1.44), (1.43, 1.67), (1.63, 1.89), (1.83, 2.11), (1.98, 2.33), (2.20, 2.56),
    (2.32, 2.78), (2.51, 3.00), (2.65, 3.22), (2.83, 3.44), (2.98, 3.67), (3.11, 3.89), (3.33, 4.11),
];

/// Linear interpolation of a curve of (t, value) points sorted by t; `None` outside it.
pub fn interpolate(curve: &[(f32, f32)], t: f32) -> Option<f32> {
    curve.windows(2).find(|w| w[0].0 <= t && t <= w[1].0).map(|w| {
        let f = (t - w[0].0) / (w[1].0 - w[0].0);
        w[0].1 + f * (w[1].1 - w[0].1)
    })
}

/// The dam-break scene of the test (fixed sampling, 8,000 particles).
pub fn column() -> SceneDescription {
    column_of(8000)
}

/// [`column`] at about `particles` particles.
pub fn column_of(particles: u32) -> SceneDescription {
    let mut scene = wcsph(SceneDescription::dam_break(Some(particles)));
    scene.adaptive.enabled = false;
    scene
}

/// `sqrt(2 g / a)`: T = t * this.
pub fn time_scale(scene: &SceneDescription) -> f32 {
    (2.0 * scene.sph.gravity.length() / SceneDescription::DAM_BREAK_A).sqrt()
}

/// The front `Z = (max x + dx / 2) / a` of a particle set.
pub fn front_of(particles: &[Particle], dx: f32) -> f32 {
    let x = particles.iter().map(|p| p.position.x).fold(f32::MIN, f32::max);
    (x + 0.5 * dx) / SceneDescription::DAM_BREAK_A
}

/// Compares a front history (T, Z) with Martin & Moyce and asserts the tolerances; returns a
/// one-line report.
pub fn check_front(front: &[(f32, f32)]) -> String {
    let in_range: Vec<(f32, f32)> = MARTIN_MOYCE.iter().copied().filter(|(t, _)| (1.0..=3.0).contains(t)).collect();
    let worst = |shift: f32| {
        in_range
            .iter()
            .map(|&(t, z)| (interpolate(front, t - shift).expect("front recorded") - z).abs() / z)
            .fold(0.0f32, f32::max)
    };
    let raw = worst(0.0);
    let (best_shift, shifted) =
        (0..=40).map(|k| k as f32 * 0.01).map(|s| (s, worst(s))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    let table: Vec<String> =
        in_range.iter().map(|&(t, z)| format!("T {t:.2}: {z:.2} vs {:.3}", interpolate(front, t).unwrap())).collect();
    let report = format!(
        "largest relative error of Z for T in [1, 3] is {:.1}% raw, {:.1}% after the best time shift of {best_shift:.2} in T \
         (Martin & Moyce vs simulated: {})",
        100.0 * raw,
        100.0 * shifted,
        table.join(", ")
    );
    assert!(raw < 0.25, "front error {raw} too large; {report}");
    assert!(shifted < 0.05, "front shape error {shifted} after shift {best_shift}; {report}");
    report
}

#[test]
fn surge_front_follows_martin_and_moyce() {
    let scene = column();
    let (dx, t_scale) = (scene.min_spacing(), time_scale(&scene));
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let mut front: Vec<(f32, f32)> = vec![(0.0, 1.0)];
    run_until(&mut solver, (3.2 / t_scale) as f64, |s, stats| {
        front.push((stats.time as f32 * t_scale, front_of(s.particles(), dx)));
    });
    println!("dam break (CPU reference, {} particles, dx = {dx} m): {}", solver.particles().len(), check_front(&front));
}
