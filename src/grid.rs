//! The bucket grid's geometry and the rule of which particles merge: shared by the CPU reference
//! ([`crate::reference::bin`]) and the GPU engine ([`crate::sim`], mirrored in `shaders/common.wgsl`).

use bevy::math::{UVec3, Vec3};

use crate::params::{AdaptiveParams, SphParams};
use crate::particle::Particle;
use crate::scene::FluidDomain;

/// Most voxels per axis of the bucket grid: a voxel key packs three 21-bit coordinates into 64
/// bits ([`BucketGrid::key`]).
pub const MAX_VOXELS_PER_AXIS: u32 = 1 << 21;

/// Seed of the bucket grid's row hash (the neighbour table's levels use 0..4).
pub(crate) const BUCKET_ROW_SEED: u32 = 0x51ed;

/// The bucket grid over the domain: voxel centres at `min + i s`. Nothing is stored per voxel:
/// binning sorts the particles by voxel through a table of `table` buckets (a power of two, for
/// the live particle count), voxel `(x, y, z)` in bucket `(x + hash(y, z)) mod table` (a row of
/// voxels is a run of buckets: particles stay in memory order along `x`), then by voxel key and
/// index within a bucket. Both engines use the table for the live count: the same order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BucketGrid {
    /// Centre of voxel (0, 0, 0) (the domain's lower corner), in m.
    pub origin: Vec3,
    /// Voxel size `s`, in m.
    pub cell_size: f32,
    /// Voxels per axis (at most [`MAX_VOXELS_PER_AXIS`]).
    pub dims: UVec3,
    /// Buckets of the binning table (a power of two).
    pub table: u32,
}

impl BucketGrid {
    /// The bucket grid of a domain, binning through the table for `n` particles
    /// ([`crate::neighbours::table_size`]; on the GPU, the room for its capacity).
    pub fn new(domain: &FluidDomain, n: u32) -> Self {
        Self { origin: domain.min, cell_size: domain.cell_size, dims: domain.bucket_dims(), table: crate::neighbours::table_size(n) }
    }

    /// The identity of a voxel: `x | y << 21 | z << 42`.
    #[inline]
    pub fn key(v: UVec3) -> u64 {
        v.x as u64 | (v.y as u64) << 21 | (v.z as u64) << 42
    }

    /// The bucket of a voxel (WGSL `voxel_bucket`).
    #[inline]
    pub fn bucket(&self, v: UVec3) -> u32 {
        v.x.wrapping_add(crate::neighbours::row_hash(BUCKET_ROW_SEED, v.y, v.z)) & (self.table - 1)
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

    /// Number of voxels (none is stored: the binning table follows the particle capacity).
    pub fn voxel_count(&self) -> u64 {
        self.dims.x as u64 * self.dims.y as u64 * self.dims.z as u64
    }
}

/// Which particles may merge: inner ones lighter than the cap and clear of the walls.
///
/// A merge next to a mirror wall removes a particle and its mirror image from the wall layer at
/// once, and the merged particle is pushed into that hole, towards the wall (see
/// [`AdaptiveParams::merge_wall_clearance`] for the measurement). With a clearance of `2^(1/3) h`
/// a merged particle of two never reaches its own mirror image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MergeRule {
    /// Particles at or above this mass do not merge (kg).
    pub cap: f32,
    /// The walls: the domain's lower corner (m).
    pub wall_min: Vec3,
    /// The walls: the domain's upper corner (m).
    pub wall_max: Vec3,
    /// Particles closer than `wall_clearance * h` to a wall do not merge (units of `h`).
    pub wall_clearance: f32,
}

impl MergeRule {
    /// The rule in effect for these parameters and domain. With adaptivity off nothing merges (a
    /// cap of 0 kg): the fixed mode's reorder ([`AdaptiveParams::reorder_fixed`]) bins every
    /// particle to its closest voxel.
    pub fn new(adaptive: &AdaptiveParams, sph: &SphParams, domain: &FluidDomain) -> Self {
        Self {
            cap: if adaptive.enabled { adaptive.merge_mass_cap(sph, domain.cell_size) } else { 0.0 },
            wall_min: domain.min,
            wall_max: domain.max,
            wall_clearance: adaptive.merge_wall_clearance,
        }
    }

    /// A rule that ignores the walls (tests of the binning and merging alone).
    pub fn anywhere(cap: f32) -> Self {
        Self { cap, wall_min: Vec3::splat(f32::NEG_INFINITY), wall_max: Vec3::splat(f32::INFINITY), wall_clearance: 0.0 }
    }

    /// Distance from `x` to the nearest wall (m), through the boundary seam
    /// ([`crate::boundary::box_distance`]; `boundary_box_distance` on the GPU).
    #[inline]
    pub fn wall_distance(&self, x: Vec3) -> f32 {
        crate::boundary::box_distance(self.wall_min, self.wall_max, x)
    }

    /// Whether `p` goes to an even voxel (and merges with the other particles there).
    #[inline]
    pub fn may_merge(&self, p: &Particle) -> bool {
        p.is_inner() && p.mass < self.cap && self.wall_distance(p.position) >= self.wall_clearance * p.h
    }
}
