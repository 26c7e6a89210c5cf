//! Pass 1, **bin** (paper section 5.3 step 1): each particle goes to its closest voxel of the bucket
//! grid; an inner particle lighter than the merge cap goes to the closest voxel with even
//! coordinates, so that nearby inner particles share a voxel and merge (section 5.2, Fig. 4).
//! The output is the particle order sorted by (voxel, index): the order the GPU counting sort
//! produces once each voxel's run is ordered by index.

use bevy::math::{UVec3, Vec3};

use crate::particle::Particle;
use crate::scene::FluidDomain;

/// The dense bucket grid over the domain: voxel centres at `min + i s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BucketGrid {
    /// Centre of voxel (0, 0, 0) (the domain's lower corner), in m.
    pub origin: Vec3,
    /// Voxel size `s`, in m.
    pub cell_size: f32,
    /// Voxels per axis.
    pub dims: UVec3,
}

impl BucketGrid {
    /// The bucket grid of a domain.
    pub fn new(domain: &FluidDomain) -> Self {
        Self { origin: domain.min, cell_size: domain.cell_size, dims: domain.bucket_dims() }
    }

    /// `1 / s`: both the CPU and the GPU multiply by it (no division), so they agree bitwise.
    pub fn inv_cell(&self) -> f32 {
        1.0 / self.cell_size
    }

    /// Closest voxel to `x`: `floor((x - origin) / s + 0.5)`, clamped into the grid.
    pub fn closest(&self, x: Vec3) -> UVec3 {
        let v = ((x - self.origin) * self.inv_cell() + Vec3::splat(0.5)).floor();
        let max = (self.dims - UVec3::ONE).as_vec3();
        v.clamp(Vec3::ZERO, max).as_uvec3()
    }

    /// Closest voxel with even coordinates to `x` (clamped to the largest even index in the grid).
    pub fn closest_even(&self, x: Vec3) -> UVec3 {
        let v = ((x - self.origin) * (0.5 * self.inv_cell()) + Vec3::splat(0.5)).floor() * 2.0;
        let max_even = ((self.dims - UVec3::ONE) / 2 * 2).as_vec3();
        v.clamp(Vec3::ZERO, max_even).as_uvec3()
    }

    /// Linear index of a voxel (x fastest).
    pub fn linear(&self, v: UVec3) -> u32 {
        v.x + self.dims.x * (v.y + self.dims.y * v.z)
    }

    /// Number of voxels.
    pub fn voxel_count(&self) -> u64 {
        self.dims.x as u64 * self.dims.y as u64 * self.dims.z as u64
    }
}

/// The voxel a particle is binned to: even voxels for inner particles below `merge_cap` (kg),
/// the closest voxel otherwise.
pub fn voxel_of(p: &Particle, grid: &BucketGrid, merge_cap: f32) -> u32 {
    let v = if p.is_inner() && p.mass < merge_cap { grid.closest_even(p.position) } else { grid.closest(p.position) };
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
pub fn bin(particles: &[Particle], grid: &BucketGrid, merge_cap: f32) -> Binning {
    let voxel: Vec<u32> = particles.iter().map(|p| voxel_of(p, grid, merge_cap)).collect();
    let mut keys: Vec<u64> = voxel.iter().enumerate().map(|(i, &v)| ((v as u64) << 32) | i as u64).collect();
    keys.sort_unstable();
    let order = keys.into_iter().map(|k| k as u32).collect();
    Binning { voxel, order }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particle::ParticleFlags;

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
        assert_eq!(voxel_of(&p, &g, 10.0), g.linear(UVec3::splat(3)));
        p.flags = ParticleFlags::INNER;
        assert_eq!(voxel_of(&p, &g, 10.0), g.linear(UVec3::splat(4)));
        // At or above the merge cap the particle keeps its own closest voxel.
        assert_eq!(voxel_of(&p, &g, 1.0), g.linear(UVec3::splat(3)));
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
        let b = bin(&ps, &g, 10.0);
        assert_eq!(b.order.len(), ps.len());
        for w in b.order.windows(2) {
            let (a, c) = (w[0] as usize, w[1] as usize);
            assert!((b.voxel[a], a) < (b.voxel[c], c));
        }
    }
}
