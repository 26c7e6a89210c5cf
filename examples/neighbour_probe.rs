//! Measures the neighbour search on a particle snapshot of the dam break (a `.ply` written by the
//! headless runner): candidates, table slots and neighbours per particle, and the time of one
//! density gather with its grid build on the CPU reference. The figures of `src/neighbours.rs`
//! come from it:
//!
//! ```text
//! headless --scene dam_break --backend cpu --particles 8000 --time 0.2 --out run --snapshot-every 1000
//! neighbour_probe run/particles_003070.ply
//! ```

use bevy::math::Vec3;
use bevy_adaptive_sph::boundary::BoxBoundary;
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::interact::{interact_density, InteractionConstants};
use bevy_adaptive_sph::reference::neighbors::NeighbourGrid;

fn load(path: &str) -> Result<Vec<Particle>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let body = text.split("end_header\n").nth(1).ok_or_else(|| format!("{path}: not a PLY snapshot"))?;
    body.lines()
        .filter(|l| !l.is_empty())
        .map(|l| {
            let v: Vec<f32> = l.split_whitespace().map(|t| t.parse().map_err(|e| format!("{path}: {e}"))).collect::<Result<_, _>>()?;
            if v.len() < 10 {
                return Err(format!("{path}: a vertex needs 10 values, found {}", v.len()));
            }
            let mut p = Particle::new(Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5]), v[6], v[7], v[8]);
            p.flags = v[9] as u32;
            Ok(p)
        })
        .collect()
}

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: neighbour_probe SNAPSHOT.ply (a dam_break snapshot of the headless runner)");
        std::process::exit(2);
    };
    let ps = load(&path).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(1);
    });
    let scene = SceneDescription::dam_break(None);
    let k = InteractionConstants::new(&scene.sph, &scene.adaptive);
    let grid = NeighbourGrid::build(&ps, &scene.domain);
    let inter = interact_density(&ps, &grid, &BoxBoundary::new(&scene.domain, &scene.sph), &k);
    let (c, n, s) = inter.iter().fold((0u64, 0u64, 0u64), |(c, n, s), i| (c + i.candidates as u64, n + i.neighbours as u64, s + i.slots as u64));
    let (h_lo, h_hi) = ps.iter().fold((f32::INFINITY, 0.0f32), |(lo, hi), p| (lo.min(p.h), hi.max(p.h)));
    let reps = 10;
    let t = std::time::Instant::now();
    for _ in 0..reps {
        let grid = NeighbourGrid::build(&ps, &scene.domain);
        std::hint::black_box(interact_density(&ps, &grid, &BoxBoundary::new(&scene.domain, &scene.sph), &k));
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let per = |x: u64| x as f64 / ps.len().max(1) as f64;
    println!(
        "{} particles, h_max / h_min {:.2}: {:.2} candidates and {:.2} slots per neighbour ({:.1} candidates, {:.1} neighbours per particle); build + density gather {ms:.2} ms",
        ps.len(),
        h_hi / h_lo,
        c as f64 / n.max(1) as f64,
        s as f64 / n.max(1) as f64,
        per(c),
        per(n)
    );
}
