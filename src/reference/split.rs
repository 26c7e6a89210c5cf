//! Pass 4b, **split** (paper section 4.1): a surface particle heavier than `epsilon_m` becomes four
//! children at the corners of a regular tetrahedron of radius `d = alpha h_p` centred on it, in the
//! frame
//!
//! ```text
//! Z = normalize(x_p - chi_p),   X = normalize(-Z.z, 0, Z.x),   Y = cross(X, Z)
//! child i: x_p + d (t_i.x X + t_i.y Y + t_i.z Z),   m_p / 4,   v_p,   rho_p,   h from Eq 3
//! t_0 = (0, 0, 1)   t_1 = (sqrt(8/9), 0, -1/3)   t_2,3 = (-sqrt(2/9), +-sqrt(2/3), -1/3)
//! ```
//!
//! One child points away from the fluid (along `Z`); the tetrahedron's centre is the parent, so
//! mass and momentum are conserved exactly (`m / 4` and the same `v` are exact in binary).
//!
//! **Capacity.** Output slots come from an exclusive prefix sum over the split requests, so the
//! result is deterministic. With `n` particles and capacity `C`, only the first
//! `floor((C - n) / 3)` requests (in particle order) split; the rest are suppressed and counted.
//! Nothing is overwritten and no particle is lost.
//!
//! **Drains** ([`crate::drain`]). A particle inside a [`FluidDrain`] takes no slot (it neither
//! splits nor is kept): slots move down by the drained particles before it, and the drained mass
//! is summed (in `f64`, index order) into [`SplitCounts::drained_mass`].

use bevy::math::Vec3;

use super::scan::exclusive_scan;
use crate::kernel;
use crate::particle::{Particle, ParticleFlags};
use crate::boundary::BoxBoundary;
use crate::collider::{PosedCollider, CONTACT_MARGIN};
use crate::drain::FluidDrain;

/// What a split pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SplitCounts {
    /// Particles that split into four.
    pub splits: u32,
    /// Splits refused because the capacity was reached.
    pub suppressed: u32,
    /// Particles removed by the drains.
    pub drained: u32,
    /// Their mass (kg).
    pub drained_mass: f64,
}

/// Whether a particle at `x` lies in any of the `drains`.
#[inline]
pub fn drained(x: Vec3, drains: &[FluidDrain]) -> bool {
    drains.iter().any(|d| d.contains(x))
}

/// The unit tetrahedron corners in the split frame.
pub const TETRAHEDRON: [Vec3; 4] = [
    Vec3::new(0.0, 0.0, 1.0),
    Vec3::new(0.942_809_04, 0.0, -1.0 / 3.0),
    Vec3::new(-0.471_404_52, 0.816_496_6, -1.0 / 3.0),
    Vec3::new(-0.471_404_52, -0.816_496_6, -1.0 / 3.0),
];

/// Below this horizontal length of `Z` (about 15 degrees from vertical) the paper's
/// `X = normalize(-Z.z, 0, Z.x)` is replaced by the world x axis made orthogonal to `Z`.
pub const SPLIT_FRAME_VERTICAL: f32 = 0.25;

/// The split frame `(X, Y, Z)` for an outward direction `x_p - chi_p`: the paper's frame, except
/// that `Z` falls back to `+y` when the offset vanishes, and near vertical `Z` (flat free surfaces,
/// the common case) `X` comes from the world x axis. The paper's `X` is undefined for a vertical
/// `Z` and, close to it, turns with the round-off in the tiny horizontal part of `Z`, so that the
/// same particle would split differently on the CPU and the GPU.
pub fn split_frame(outward: Vec3) -> (Vec3, Vec3, Vec3) {
    let z = outward.try_normalize().unwrap_or(Vec3::Y);
    let horizontal = Vec3::new(-z.z, 0.0, z.x);
    let x = if horizontal.length() >= SPLIT_FRAME_VERTICAL {
        horizontal.normalize()
    } else {
        (Vec3::X - z.x * z).normalize()
    };
    let y = x.cross(z);
    (x, y, z)
}

/// Positions of the four children of a particle at `x` with split distance `d` (m).
pub fn child_positions(x: Vec3, outward: Vec3, d: f32) -> [Vec3; 4] {
    let (ax, ay, az) = split_frame(outward);
    TETRAHEDRON.map(|t| x + d * (t.x * ax + t.y * ay + t.z * az))
}

/// Parameters of the split pass.
#[derive(Clone, Copy, Debug)]
pub struct SplitConstants {
    /// `epsilon_m` (kg): only heavier surface particles split.
    pub split_mass: f32,
    /// `alpha`: children at `alpha h` from the parent.
    pub split_distance: f32,
    /// `sigma` of Eq 3.
    pub sigma: f32,
    /// Most particles after the pass.
    pub capacity: u32,
}

/// Whether particle `p` asks to split.
#[inline]
pub fn wants_split(p: &Particle, k: &SplitConstants) -> bool {
    p.is_surface() && p.mass > k.split_mass
}

/// Splits the surface particles and removes the drained ones (see the module docs). `outward[i]`
/// is `x_i - chi_i`. Children are kept out of the `colliders` (at [`CONTACT_MARGIN`] of their
/// `h`), then inside the walls.
pub fn split(
    particles: &[Particle],
    outward: &[Vec3],
    k: &SplitConstants,
    boundary: &BoxBoundary,
    colliders: &[PosedCollider],
    drains: &[FluidDrain],
) -> (Vec<Particle>, SplitCounts) {
    let gone: Vec<u32> = particles.iter().map(|p| drained(p.position, drains) as u32).collect();
    let requests: Vec<u32> = particles.iter().zip(&gone).map(|(p, &g)| (g == 0 && wants_split(p, k)) as u32).collect();
    let (rank, total) = exclusive_scan(&requests);
    let (gone_before, drained_count) = exclusive_scan(&gone);
    let n = particles.len() as u32;
    let allowed = (k.capacity.saturating_sub(n) / 3).min(total);
    let out_len = n + 3 * allowed - drained_count;
    let mut out = vec![Particle::default(); out_len as usize];
    let mut drained_mass = 0.0f64;
    for (i, p) in particles.iter().enumerate() {
        if gone[i] == 1 {
            drained_mass += p.mass as f64;
            continue;
        }
        let offset = i as u32 + 3 * rank[i].min(allowed) - gone_before[i];
        if requests[i] == 1 && rank[i] < allowed {
            let mass = 0.25 * p.mass;
            let h = kernel::smoothing_length(mass, p.density, k.sigma);
            let xs = child_positions(p.position, outward[i], k.split_distance * p.h);
            for (c, x) in xs.into_iter().enumerate() {
                let x = colliders.iter().fold(x, |x, c| c.contain(x, CONTACT_MARGIN * h));
                let mut child = Particle::new(boundary.contain(x), p.velocity, mass, p.density, h);
                child.flags = ParticleFlags::SURFACE | ParticleFlags::SPLIT;
                // The solver's stiffness is intensive (pressure over density): the children inherit it.
                child.warm_start = p.warm_start;
                out[(offset + c as u32) as usize] = child;
            }
        } else {
            out[offset as usize] = *p;
        }
    }
    let counts = SplitCounts { splits: allowed, suppressed: total - allowed, drained: drained_count, drained_mass };
    (out, counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::SphParams;
    use crate::scene::FluidDomain;
    use crate::reference::merge::{mass_and_momentum, momentum_scale};

    #[test]
    fn tetrahedron_is_regular_and_centred() {
        let sum: Vec3 = TETRAHEDRON.iter().sum();
        assert!(sum.length() < 1e-6);
        for (i, a) in TETRAHEDRON.iter().enumerate() {
            assert!((a.length() - 1.0).abs() < 1e-6);
            for b in &TETRAHEDRON[i + 1..] {
                assert!((a.distance(*b) - (8.0f32 / 3.0).sqrt()).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn frame_is_orthonormal_and_follows_the_paper() {
        for outward in [Vec3::new(0.3, -0.2, 0.9), Vec3::Y, -Vec3::Y, Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), Vec3::new(1e-4, 1.0, -2e-4)] {
            let (x, y, z) = split_frame(outward);
            for v in [x, y, z] {
                assert!((v.length() - 1.0).abs() < 1e-5);
            }
            assert!(x.dot(y).abs() < 1e-5 && y.dot(z).abs() < 1e-5 && x.dot(z).abs() < 1e-5);
            if outward.length() > 0.0 {
                assert!(z.dot(outward.normalize()) > 0.9999);
            }
        }
        // Away from vertical the frame is the paper's.
        let z = Vec3::new(0.6, 0.0, 0.8);
        assert!((split_frame(z).0 - Vec3::new(-0.8, 0.0, 0.6)).length() < 1e-6);
        // Near vertical it no longer turns with the round-off of the horizontal part.
        let a = split_frame(Vec3::new(1e-6, 1.0, 0.0)).0;
        let b = split_frame(Vec3::new(0.0, 1.0, 1e-6)).0;
        assert!((a - b).length() < 1e-5, "{a} vs {b}");
        // The first child points along Z, away from the mass centre.
        let xs = child_positions(Vec3::ZERO, Vec3::new(0.0, 0.0, 2.0), 0.1);
        assert!((xs[0] - Vec3::new(0.0, 0.0, 0.1)).length() < 1e-6);
    }

    fn sample(n: usize) -> (Vec<Particle>, Vec<Vec3>) {
        let ps: Vec<Particle> = (0..n)
            .map(|i| {
                let f = i as f32;
                let mut p = Particle::new(
                    Vec3::new(0.1 + (f * 0.037) % 0.8, 0.1 + (f * 0.071) % 0.8, 0.5),
                    Vec3::new(f.sin(), f.cos(), 0.3),
                    1e-3 * (1.0 + (i % 3) as f32),
                    1000.0,
                    0.013,
                );
                if i % 2 == 0 {
                    p.flags = ParticleFlags::SURFACE;
                }
                p
            })
            .collect();
        let outward = (0..n).map(|i| Vec3::new(0.0, 1.0, (i % 5) as f32 * 0.1)).collect();
        (ps, outward)
    }

    #[test]
    fn split_conserves_and_respects_capacity() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::ONE, cell_size: 0.001 };
        let (ps, outward) = sample(101);
        let requests = ps.iter().filter(|p| p.is_surface()).count() as u32;
        for capacity in [10_000u32, 101 + 3 * 20 + 2, 101, 50] {
            let k = SplitConstants { split_mass: 1e-4, split_distance: 0.4, sigma: 1.3, capacity };
            let (out, counts) = split(&ps, &outward, &k, &BoxBoundary::new(&domain, &SphParams::default()), &[], &[]);
            let expect = (capacity.saturating_sub(101) / 3).min(requests);
            assert_eq!(counts.splits, expect, "capacity {capacity}");
            assert_eq!(counts.splits + counts.suppressed, requests);
            assert_eq!(out.len() as u32, 101 + 3 * counts.splits);
            assert!(out.len() as u32 <= capacity.max(101));
            let (m0, p0) = mass_and_momentum(&ps);
            let (m1, p1) = mass_and_momentum(&out);
            assert!((m1 - m0).abs() <= 1e-9 * m0);
            assert!((p1 - p0).length() <= 1e-7 * momentum_scale(&ps));
            // Every slot is written: no default (zero-mass) particle remains.
            assert!(out.iter().all(|p| p.mass > 0.0));
            // Unsplit particles keep their relative order.
            let kept: Vec<&Particle> = out.iter().filter(|p| p.flags & ParticleFlags::SPLIT == 0).collect();
            assert_eq!(kept.len() as u32, 101 - counts.splits);
        }
    }

    #[test]
    fn drained_particles_are_removed_with_their_mass_counted() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::ONE, cell_size: 0.001 };
        let (ps, outward) = sample(101);
        let drains = [FluidDrain::cuboid(Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.5, 0.5, 1.0)), FluidDrain::sphere(Vec3::splat(0.8), 0.1)];
        let inside: Vec<bool> = ps.iter().map(|p| drained(p.position, &drains)).collect();
        let expect_gone = inside.iter().filter(|&&g| g).count() as u32;
        assert!(expect_gone > 10 && expect_gone < 90, "{expect_gone} of 101 in the drains");
        let requests = ps.iter().zip(&inside).filter(|(p, g)| p.is_surface() && !**g).count() as u32;
        for capacity in [10_000u32, 101 + 3 * 5, 50] {
            let k = SplitConstants { split_mass: 1e-4, split_distance: 0.4, sigma: 1.3, capacity };
            let (out, counts) = split(&ps, &outward, &k, &BoxBoundary::new(&domain, &SphParams::default()), &[], &drains);
            assert_eq!(counts.drained, expect_gone);
            assert_eq!(counts.splits + counts.suppressed, requests, "drained particles do not split");
            assert_eq!(out.len() as u32, 101 + 3 * counts.splits - expect_gone);
            // Mass: what is left plus what was drained is what came in.
            let (m0, p0) = mass_and_momentum(&ps);
            let (m1, p1) = mass_and_momentum(&out);
            assert!((m1 + counts.drained_mass - m0).abs() <= 1e-9 * m0, "{m1} + {} vs {m0}", counts.drained_mass);
            let gone_momentum: bevy::math::DVec3 =
                ps.iter().zip(&inside).filter(|(_, g)| **g).map(|(p, _)| p.mass as f64 * p.velocity.as_dvec3()).sum();
            assert!((p1 + gone_momentum - p0).length() <= 1e-7 * momentum_scale(&ps));
            assert!(out.iter().all(|p| p.mass > 0.0), "every slot written");
            // The kept particles are the undrained ones that did not split, in order.
            let kept: Vec<Vec3> = out.iter().filter(|p| p.flags & ParticleFlags::SPLIT == 0).map(|p| p.position).collect();
            let mut rank = 0;
            let mut expect = Vec::new();
            for (p, g) in ps.iter().zip(&inside) {
                if *g {
                    continue;
                }
                let splits = p.is_surface() && rank < counts.splits;
                rank += p.is_surface() as u32;
                if !splits {
                    expect.push(p.position);
                }
            }
            assert_eq!(kept, expect);
        }
    }
}
