//! Dam break against Martin & Moyce (1952), `n^2 = 2`: surge front `Z = z / a` against
//! `T = t sqrt(2 g / a)`.
//!
//! The simulated front leads the measured one by a nearly constant time: the experiment's front
//! needs a moment to start (the column is released by removing a barrier, and the floor is rough),
//! while the simulation releases the column instantaneously and slides without friction. We
//! therefore assert (1) the raw front within 25% of the data for T in [1, 3], and (2) the shape:
//! after the best time shift in [0, 0.4] the front is within 5% of every data point in [1, 3].

use bevy_adaptive_sph::prelude::*;

use super::common::run_until;

/// Martin & Moyce (1952), n^2 = 2: (T, Z).
const MARTIN_MOYCE: [(f32, f32); 15] = [
    (0.41, 1.11), (0.84, 1.22), (1.19, 1.44), (1.43, 1.67), (1.63, 1.89), (1.83, 2.11), (1.98, 2.33), (2.20, 2.56),
    (2.32, 2.78), (2.51, 3.00), (2.65, 3.22), (2.83, 3.44), (2.98, 3.67), (3.11, 3.89), (3.33, 4.11),
];

fn interpolate(curve: &[(f32, f32)], t: f32) -> Option<f32> {
    curve.windows(2).find(|w| w[0].0 <= t && t <= w[1].0).map(|w| {
        let f = (t - w[0].0) / (w[1].0 - w[0].0);
        w[0].1 + f * (w[1].1 - w[0].1)
    })
}

#[test]
fn surge_front_follows_martin_and_moyce() {
    let mut scene = SceneDescription::dam_break(Some(8000));
    scene.adaptive.enabled = false;
    let a = SceneDescription::DAM_BREAK_A;
    let dx = scene.min_spacing();
    let g = scene.sph.gravity.length();
    let t_scale = (2.0 * g / a).sqrt();
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let mut front: Vec<(f32, f32)> = vec![(0.0, 1.0)];
    run_until(&mut solver, (3.2 / t_scale) as f64, |s, stats| {
        // The front is the leading particle's edge, half a spacing beyond its centre.
        let x = s.particles().iter().map(|p| p.position.x).fold(f32::MIN, f32::max);
        front.push((stats.time as f32 * t_scale, (x + 0.5 * dx) / a));
    });
    let in_range: Vec<(f32, f32)> = MARTIN_MOYCE.iter().copied().filter(|(t, _)| (1.0..=3.0).contains(t)).collect();
    let worst = |shift: f32| {
        in_range
            .iter()
            .map(|&(t, z)| (interpolate(&front, t - shift).expect("front recorded") - z).abs() / z)
            .fold(0.0f32, f32::max)
    };
    let raw = worst(0.0);
    let (best_shift, shifted) =
        (0..=40).map(|k| k as f32 * 0.01).map(|s| (s, worst(s))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    for &(t, z) in &in_range {
        println!("  T {t:.2}: Martin & Moyce Z {z:.2}, simulated {:.3}", interpolate(&front, t).unwrap());
    }
    println!(
        "dam break ({} particles, dx = {dx} m): largest relative error of Z for T in [1, 3] is {:.1}% raw, \
         {:.1}% after the best time shift of {best_shift:.2} in T",
        solver.particles().len(),
        100.0 * raw,
        100.0 * shifted
    );
    assert!(raw < 0.25, "front error {raw} too large");
    assert!(shifted < 0.05, "front shape error {shifted} after shift {best_shift}");
}
