//! Pass 1, **bin** (paper section 5.3 step 1): each particle goes to its closest voxel of the bucket
//! grid; an inner particle lighter than the merge cap goes to the closest voxel with even
//! coordinates, so that nearby inner particles share a voxel and merge (section 5.2, Fig. 4).
//! Not in the paper: a particle within `merge_wall_clearance * h` of a domain wall keeps its
//! closest voxel (it does not merge), see [`MergeRule`].
//! The output is the particle order sorted by (voxel, index): the order the GPU counting sort
//! produces once each voxel's run is ordered by index.

use crate::particle::Particle;

pub use crate::grid::{BucketGrid, MergeRule};

/// The voxel a particle is binned to: the closest even voxel for a particle that may merge (see
/// [`MergeRule`]), the closest voxel otherwise.
pub fn voxel_of(p: &Particle, grid: &BucketGrid, rule: &MergeRule) -> u32 {
    let v = if rule.may_merge(p) { grid.closest_even(p.position) } else { grid.closest(p.position) };
    grid.linear(v)
}

/// The result of binning.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Binning {
    /// Voxel of each particle (by particle index).
    pub voxel: Vec<u32>,
    /// Particle indices sorted by (voxel, index).
    pub order: Vec<u32>,
}

/// Bins every particle (see the module docs).
pub fn bin(particles: &[Particle], grid: &BucketGrid, rule: &MergeRule) -> Binning {
    let voxel: Vec<u32> = particles.iter().map(|p| voxel_of(p, grid, rule)).collect();
    let mut keys: Vec<u64> = voxel.iter().enumerate().map(|(i, &v)| ((v as u64) << 32) | i as u64).collect();
    keys.sort_unstable();
    let order = keys.into_iter().map(|k| k as u32).collect();
    Binning { voxel, order }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particle::ParticleFlags;
    use crate::scene::FluidDomain;
    use bevy::math::{UVec3, Vec3};

    fn grid() -> BucketGrid {
        BucketGrid::new(&FluidDomain { min: Vec3::ZERO, max: Vec3::splat(1.0), cell_size: 0.1 })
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
        assert_eq!(voxel_of(&p, &g, &MergeRule::anywhere(10.0)), g.linear(UVec3::splat(3)));
        p.flags = ParticleFlags::INNER;
        assert_eq!(voxel_of(&p, &g, &MergeRule::anywhere(10.0)), g.linear(UVec3::splat(4)));
        // At or above the merge cap the particle keeps its own closest voxel.
        assert_eq!(voxel_of(&p, &g, &MergeRule::anywhere(1.0)), g.linear(UVec3::splat(3)));
    }

    #[test]
    fn inner_particles_near_a_wall_keep_their_voxel() {
        let g = grid();
        let rule = MergeRule { cap: 10.0, wall_min: Vec3::ZERO, wall_max: Vec3::ONE, wall_clearance: 1.26 };
        let mut p = Particle::new(Vec3::new(0.31, 0.31, 0.31), Vec3::ZERO, 1.0, 1000.0, 0.1);
        p.flags = ParticleFlags::INNER;
        // 0.31 m from the nearest wall, clearance 0.126 m: merges (even voxel 4).
        assert!(rule.may_merge(&p));
        assert_eq!(voxel_of(&p, &g, &rule), g.linear(UVec3::splat(4)));
        // Any one coordinate within the clearance of its wall, low or high side: keeps voxel 3 / 9.
        for (x, closest) in [
            (Vec3::new(0.31, 0.12, 0.31), UVec3::new(3, 1, 3)),
            (Vec3::new(0.31, 0.31, 0.88), UVec3::new(3, 3, 9)),
        ] {
            p.position = x;
            assert!(!rule.may_merge(&p), "{x}");
            assert_eq!(voxel_of(&p, &g, &rule), g.linear(closest), "{x}");
        }
        assert!((rule.wall_distance(Vec3::new(0.31, 0.31, 0.88)) - 0.12).abs() < 1e-6);
        // Just outside the clearance it merges again; a clearance of 0 is the paper's rule.
        p.position = Vec3::new(0.31, 0.127, 0.31);
        assert!(rule.may_merge(&p));
        p.position = Vec3::new(0.31, 0.001, 0.31);
        assert!(MergeRule { wall_clearance: 0.0, ..rule }.may_merge(&p));
    }

    #[test]
    fn order_is_sorted_by_voxel_then_index() {
        let g = grid();
        let ps: Vec<Particle> = (0..200)
            .map(|i| {
                let f = i as f32;
                Particle::new(Vec3::new((f * 0.37) % 1.0, (f * 0.61) % 1.0, (f * 0.13) % 1.0), Vec3::ZERO, 1.0, 1.0, 0.1)
            })
            .collect();
        let b = bin(&ps, &g, &MergeRule::anywhere(10.0));
        assert_eq!(b.order.len(), ps.len());
        for w in b.order.windows(2) {
            let (a, c) = (w[0] as usize, w[1] as usize);
            assert!((b.voxel[a], a) < (b.voxel[c], c));
        }
    }
}
