//! Pass 2, **merge** (paper section 5.3 step 2): all particles that share a voxel become one.
//!
//! ```text
//! m = sum m_i      x = sum m_i x_i / m      v = sum m_i v_i / m      rho = sum m_i rho_i / m
//! h = sigma (m / rho)^(1/3)                                                        (Eq 3)
//! ```
//!
//! The survivor is the lowest particle index of the voxel; the others are removed. The output is
//! compact and in the binning's order (bucket, voxel). Sums are taken in `f64` and in index order, so the result is
//! deterministic and conserves mass and momentum to `f32` round-off.

use bevy::math::DVec3;

use super::bin::Binning;
use crate::kernel;
use crate::particle::{Particle, ParticleFlags};

/// What a merge pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MergeCounts {
    /// Voxels in which two or more particles were merged.
    pub groups: u32,
    /// Particles removed (absorbed into a survivor).
    pub removed: u32,
}

/// Merges the particles of each voxel run of `binning` (see the module docs).
pub fn merge(particles: &[Particle], binning: &Binning, sigma: f32) -> (Vec<Particle>, MergeCounts) {
    let order = &binning.order;
    let mut out = Vec::with_capacity(particles.len());
    let mut counts = MergeCounts::default();
    let mut start = 0;
    while start < order.len() {
        let voxel = binning.voxel[order[start] as usize];
        let mut end = start + 1;
        while end < order.len() && binning.voxel[order[end] as usize] == voxel {
            end += 1;
        }
        let run = &order[start..end];
        // Within a run, indices are ascending: run[0] is the survivor.
        let survivor = particles[run[0] as usize];
        if run.len() == 1 {
            out.push(survivor);
        } else {
            let (mut m, mut mx, mut mv, mut mrho) = (0.0f64, DVec3::ZERO, DVec3::ZERO, 0.0f64);
            let mut warm = [0.0f64; 2];
            for &i in run {
                let p = &particles[i as usize];
                let w = p.mass as f64;
                m += w;
                mx += w * p.position.as_dvec3();
                mv += w * p.velocity.as_dvec3();
                mrho += w * p.density as f64;
                warm[0] += w * p.warm_start[0] as f64;
                warm[1] += w * p.warm_start[1] as f64;
            }
            let mass = m as f32;
            let density = (mrho / m) as f32;
            let mut merged = Particle::new(
                (mx / m).as_vec3(),
                (mv / m).as_vec3(),
                mass,
                density,
                kernel::smoothing_length(mass, density, sigma),
            );
            merged.flags = (survivor.flags & !ParticleFlags::SPLIT) | ParticleFlags::MERGED;
            merged.warm_start = [(warm[0] / m) as f32, (warm[1] / m) as f32];
            out.push(merged);
            counts.groups += 1;
            counts.removed += run.len() as u32 - 1;
        }
        start = end;
    }
    (out, counts)
}

/// Total mass (kg) and linear momentum (kg m/s) of a particle set, in `f64`.
pub fn mass_and_momentum(particles: &[Particle]) -> (f64, DVec3) {
    particles.iter().fold((0.0, DVec3::ZERO), |(m, p), q| {
        (m + q.mass as f64, p + q.mass as f64 * q.velocity.as_dvec3())
    })
}

/// Sum of `m |v|` (kg m/s): the scale against which momentum round-off is judged.
pub fn momentum_scale(particles: &[Particle]) -> f64 {
    particles.iter().map(|q| q.mass as f64 * q.velocity.length() as f64).sum()
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::bin::{bin, BucketGrid, MergeRule};
    use crate::scene::FluidDomain;
    use bevy::math::Vec3;

    fn lcg(state: &mut u64) -> f32 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 40) as f32 / (1u64 << 24) as f32
    }

    #[test]
    fn merge_conserves_mass_and_momentum_and_is_compact() {
        let grid = BucketGrid::new(&FluidDomain { min: Vec3::ZERO, max: Vec3::splat(1.0), cell_size: 0.05 }, 1000);
        let mut s = 7u64;
        let ps: Vec<Particle> = (0..5000)
            .map(|_| {
                let x = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s));
                let v = Vec3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)) * 2.0 - Vec3::ONE;
                let mut p = Particle::new(x, v, 0.5 + lcg(&mut s), 990.0 + 20.0 * lcg(&mut s), 0.05);
                if lcg(&mut s) < 0.5 {
                    p.flags = ParticleFlags::INNER;
                }
                p
            })
            .collect();
        let b = bin(&ps, &grid, &MergeRule::anywhere(100.0));
        let (out, counts) = merge(&ps, &b, 1.3);
        assert!(counts.removed > 100, "the test must merge: {counts:?}");
        assert_eq!(out.len() + counts.removed as usize, ps.len());
        let (m0, p0) = mass_and_momentum(&ps);
        let (m1, p1) = mass_and_momentum(&out);
        assert!((m1 - m0).abs() <= 1e-6 * m0, "mass {m0} -> {m1}");
        assert!((p1 - p0).length() <= 1e-6 * momentum_scale(&ps), "momentum {p0} -> {p1}");
        // No two survivors share a voxel.
        let b2 = bin(&out, &grid, &MergeRule::anywhere(100.0));
        let mut voxels: Vec<u64> = out.iter().zip(&b2.voxel).map(|(_, &v)| v).collect();
        let before = voxels.len();
        voxels.sort_unstable();
        voxels.dedup();
        // Merged particles move to their mass-weighted centre and may share a voxel again, but
        // far fewer than before.
        assert!(before - voxels.len() < counts.removed as usize / 2);
    }

    #[test]
    fn survivor_and_weighted_averages() {
        let grid = BucketGrid::new(&FluidDomain { min: Vec3::ZERO, max: Vec3::splat(1.0), cell_size: 0.1 }, 1000);
        let a = Particle::new(Vec3::new(0.49, 0.5, 0.5), Vec3::X, 1.0, 1000.0, 0.1);
        let b = Particle::new(Vec3::new(0.52, 0.5, 0.5), -Vec3::X, 3.0, 1004.0, 0.1);
        let far = Particle::new(Vec3::new(0.1, 0.1, 0.1), Vec3::ZERO, 1.0, 1000.0, 0.1);
        let ps = [far, b, a];
        let (out, counts) = merge(&ps, &bin(&ps, &grid, &MergeRule::anywhere(100.0)), 1.3);
        assert_eq!(counts, MergeCounts { groups: 1, removed: 1 });
        assert_eq!(out.len(), 2);
        let m = out.iter().find(|p| p.mass == 4.0).unwrap();
        assert!((m.position.x - (0.49 + 3.0 * 0.52) / 4.0).abs() < 1e-6);
        assert!((m.velocity.x - (1.0 - 3.0) / 4.0).abs() < 1e-6);
        assert!((m.density - 1003.0).abs() < 1e-3);
        assert!((m.h - kernel::smoothing_length(4.0, 1003.0, 1.3)).abs() < 1e-6);
        assert!(m.flags & ParticleFlags::MERGED != 0);
        // Deterministic: the same input gives bitwise the same output.
        let (again, _) = merge(&ps, &bin(&ps, &grid, &MergeRule::anywhere(100.0)), 1.3);
        assert_eq!(out, again);
    }

    /// A cubic lattice at a uniform pressure in a box of mirror walls; `a` and `b` (lattice
    /// coordinates) merged as the merge pass merges them. Returns the merged particle's pressure
    /// acceleration in units of `P / (rho h)` (0 for an untouched lattice, by symmetry).
    fn push_on_merged(a: [u32; 3], b: [u32; 3]) -> f32 {
        use super::super::interact::{interact, InteractionConstants};
        use super::super::neighbors::NeighbourGrid;
        use crate::params::{AdaptiveParams, SphParams};
        let (n, dx, density) = (10u32, 0.01f32, 1003.0f32);
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::splat(n as f32 * dx), cell_size: dx / 2.5 };
        let m = 1000.0 * dx * dx * dx;
        let h = kernel::smoothing_length(m, density, 1.3);
        let mut ps = Vec::new();
        let (mut ia, mut ib) = (0, 0);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    if [i, j, k] == a {
                        ia = ps.len();
                    }
                    if [i, j, k] == b {
                        ib = ps.len();
                    }
                    let x = (Vec3::new(i as f32, j as f32, k as f32) + Vec3::splat(0.5)) * dx;
                    ps.push(Particle::new(x, Vec3::ZERO, m, density, h));
                }
            }
        }
        // Every particle its own voxel, except that `b` joins `a`'s.
        let mut voxel: Vec<u64> = (0..ps.len() as u64).collect();
        voxel[ib] = ia as u64;
        let mut keys: Vec<(u64, u32)> = voxel.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
        keys.sort_unstable();
        let binning = Binning { voxel, order: keys.into_iter().map(|(_, i)| i).collect() };
        let (merged, counts) = merge(&ps, &binning, 1.3);
        assert_eq!(counts.removed, 1);
        let at = merged.iter().position(|p| p.mass > 1.5 * m).expect("the merged particle");
        let sph = SphParams::default();
        let grid = NeighbourGrid::build(&merged, &domain);
        let out = interact(&merged, &grid, &crate::boundary::BoxBoundary::new(&domain, &sph), &InteractionConstants::new(&sph, &AdaptiveParams::default()));
        let pressure = kernel::tait_pressure(density, sph.rest_density, sph.tait_b(), sph.gamma);
        out[at].acceleration.length() / (pressure / (density * h))
    }

    #[test]
    fn a_merge_beside_a_mirror_wall_pushes_far_harder_than_one_in_the_bulk() {
        // Why inner particles near a wall do not merge (AdaptiveParams::merge_wall_clearance): a
        // pair in the wall layer takes its mirror images with it, and the merged particle is pushed
        // into that hole. Two neighbours along the wall, half a spacing from it, against the same
        // pair in the middle of the box.
        let wall = push_on_merged([0, 4, 4], [0, 5, 4]);
        let bulk = push_on_merged([5, 4, 4], [5, 5, 4]);
        println!("push on a merged pair, in units of P/(rho h): {wall:.4} beside the wall, {bulk:.4} in the bulk");
        // Measured: 0.093 beside the wall, 0 in the bulk (a symmetric point of the lattice).
        assert!(wall > 0.05, "the wall merge should push: {wall}");
        assert!(bulk < 0.1 * wall, "the bulk merge should push far less: {bulk} vs {wall}");
        // The default rule keeps both of the wall pair out of the even voxels, not the bulk pair.
        let rule = MergeRule::new(
            &crate::params::AdaptiveParams::default(),
            &crate::params::SphParams::default(),
            &FluidDomain { min: Vec3::ZERO, max: Vec3::splat(0.1), cell_size: 0.004 },
        );
        let m = 1e-3;
        let mut p = Particle::new(Vec3::new(0.005, 0.045, 0.045), Vec3::ZERO, m, 1003.0, kernel::smoothing_length(m, 1003.0, 1.3));
        p.flags = ParticleFlags::INNER;
        assert!(!rule.may_merge(&p));
        p.position = Vec3::new(0.055, 0.045, 0.045);
        assert!(rule.may_merge(&p));
    }
}
