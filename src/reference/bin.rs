//! Pass 1, **bin** (paper section 5.3 step 1): each particle goes to its closest voxel of the bucket
//! grid; an inner particle lighter than the merge cap goes to the closest voxel with even
//! coordinates, so that nearby inner particles share a voxel and merge (section 5.2, Fig. 4).
//! Not in the paper: a particle within `merge_wall_clearance * h` of a domain wall keeps its
//! closest voxel (it does not merge), see [`MergeRule`].
//! The output is the particle order sorted by (bucket, voxel key, index) (see [`BucketGrid`]):
//! the order the GPU counting sort produces once each bucket is ordered by key and index.

use bevy::math::UVec3;

use crate::particle::Particle;

pub use crate::grid::{BucketGrid, MergeRule};

/// The voxel a particle is binned to: the closest even voxel for a particle that may merge (see
/// [`MergeRule`]), the closest voxel otherwise.
pub fn voxel_of(p: &Particle, grid: &BucketGrid, rule: &MergeRule) -> UVec3 {
    if rule.may_merge(p) { grid.closest_even(p.position) } else { grid.closest(p.position) }
}

/// The result of binning.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Binning {
    /// Voxel key ([`BucketGrid::key`]) of each particle (by particle index).
    pub voxel: Vec<u64>,
    /// Particle indices sorted by (bucket, voxel key, index).
    pub order: Vec<u32>,
}

/// Bins every particle (see the module docs).
pub fn bin(particles: &[Particle], grid: &BucketGrid, rule: &MergeRule) -> Binning {
    let voxels: Vec<UVec3> = particles.iter().map(|p| voxel_of(p, grid, rule)).collect();
    let voxel: Vec<u64> = voxels.iter().map(|&v| BucketGrid::key(v)).collect();
    let mut sort: Vec<(u32, u64, u32)> = voxels.iter().zip(&voxel).enumerate().map(|(i, (&v, &k))| (grid.bucket(v), k, i as u32)).collect();
    sort.sort_unstable();
    let order = sort.into_iter().map(|(_, _, i)| i).collect();
    Binning { voxel, order }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particle::ParticleFlags;
    use crate::scene::FluidDomain;
    use bevy::math::Vec3;

    fn grid() -> BucketGrid {
        BucketGrid::new(&FluidDomain { min: Vec3::ZERO, max: Vec3::splat(1.0), cell_size: 0.1 }, 1000)
    }

    #[test]
    fn closest_and_even_voxels() {
        let g = grid();
        assert_eq!(g.dims, UVec3::splat(11));
        assert_eq!(g.closest(Vec3::new(0.26, 0.04, 0.96)), UVec3::new(3, 0, 10));
        // Even voxels: 0.26 / 0.2 = 1.3 -> 1 -> 2; 0.33 / 0.2 = 1.65 -> 2 -> 4.
        assert_eq!(g.closest_even(Vec3::new(0.26, 0.33, 1.0)), UVec3::new(2, 4, 10));
        // Outside points are clamped into the grid.
        assert_eq!(g.closest(Vec3::splat(-5.0)), UVec3::ZERO);
        assert_eq!(g.closest_even(Vec3::splat(5.0)), UVec3::splat(10));
    }

    #[test]
    fn inner_particles_go_to_even_voxels_unless_heavy() {
        let g = grid();
        let mut p = Particle::new(Vec3::new(0.31, 0.31, 0.31), Vec3::ZERO, 1.0, 1000.0, 0.1);
        assert_eq!(voxel_of(&p, &g, &MergeRule::anywhere(10.0)), UVec3::splat(3));
        p.flags = ParticleFlags::INNER;
        assert_eq!(voxel_of(&p, &g, &MergeRule::anywhere(10.0)), UVec3::splat(4));
        // At or above the merge cap the particle keeps its own closest voxel.
        assert_eq!(voxel_of(&p, &g, &MergeRule::anywhere(1.0)), UVec3::splat(3));
    }

    #[test]
    fn inner_particles_near_a_wall_keep_their_voxel() {
        let g = grid();
        let rule = MergeRule { cap: 10.0, wall_min: Vec3::ZERO, wall_max: Vec3::ONE, wall_clearance: 1.26 };
        let mut p = Particle::new(Vec3::new(0.31, 0.31, 0.31), Vec3::ZERO, 1.0, 1000.0, 0.1);
        p.flags = ParticleFlags::INNER;
        // 0.31 m from the nearest wall, clearance 0.126 m: merges (even voxel 4).
        assert!(rule.may_merge(&p));
        assert_eq!(voxel_of(&p, &g, &rule), UVec3::splat(4));
        // Any one coordinate within the clearance of its wall, low or high side: keeps voxel 3 / 9.
        for (x, closest) in [
            (Vec3::new(0.31, 0.12, 0.31), UVec3::new(3, 1, 3)),
            (Vec3::new(0.31, 0.31, 0.88), UVec3::new(3, 3, 9)),
        ] {
            p.position = x;
            assert!(!rule.may_merge(&p), "{x}");
            assert_eq!(voxel_of(&p, &g, &rule), closest, "{x}");
        }
        assert!((rule.wall_distance(Vec3::new(0.31, 0.31, 0.88)) - 0.12).abs() < 1e-6);
        // Just outside the clearance it merges again; a clearance of 0 is the paper's rule.
        p.position = Vec3::new(0.31, 0.127, 0.31);
        assert!(rule.may_merge(&p));
        p.position = Vec3::new(0.31, 0.001, 0.31);
        assert!(MergeRule { wall_clearance: 0.0, ..rule }.may_merge(&p));
    }

    #[test]
    fn order_is_sorted_by_bucket_voxel_then_index() {
        let g = grid();
        let ps: Vec<Particle> = (0..200)
            .map(|i| {
                let f = i as f32;
                Particle::new(Vec3::new((f * 0.37) % 1.0, (f * 0.61) % 1.0, (f * 0.13) % 1.0), Vec3::ZERO, 1.0, 1.0, 0.1)
            })
            .collect();
        let b = bin(&ps, &g, &MergeRule::anywhere(10.0));
        assert_eq!(b.order.len(), ps.len());
        let bucket = |i: usize| g.bucket(voxel_of(&ps[i], &g, &MergeRule::anywhere(10.0)));
        for w in b.order.windows(2) {
            let (a, c) = (w[0] as usize, w[1] as usize);
            assert!((bucket(a), b.voxel[a], a) < (bucket(c), b.voxel[c], c));
        }
        // Each voxel's particles are one run.
        let mut seen = std::collections::HashSet::new();
        for w in b.order.windows(2) {
            let (a, c) = (b.voxel[w[0] as usize], b.voxel[w[1] as usize]);
            if a != c {
                assert!(seen.insert(a), "voxel {a} split into two runs");
            }
        }
    }
}
