//! The particle record and the per-particle interaction record, shared by the CPU reference and
//! the GPU buffers.

use bevy::math::Vec3;
use bytemuck::{Pod, Zeroable};

/// One SPH particle, laid out exactly like the WGSL `struct Particle` (48 bytes: `vec3` + `f32`
/// pairs, then `h`, `flags` and padding), so FP32 buffers can be copied between CPU and GPU
/// unchanged (FP16 buffers hold `sim::precision::PackedParticle`s).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Particle {
    /// Position `x` (m).
    pub position: Vec3,
    /// Mass `m` (kg); changes only by splitting (`m / 4`) and merging (`sum m_i`).
    pub mass: f32,
    /// Velocity `v` (m/s).
    pub velocity: Vec3,
    /// Density `rho` (kg/m^3), integrated with the continuity equation (Eq 4).
    pub density: f32,
    /// Smoothing length `h` (m) from Eq 3; the kernel support is `2h`.
    pub h: f32,
    /// Bit set of [`ParticleFlags`].
    pub flags: u32,
    /// The pressure solver's state between steps (WGSL `pad0`, `pad1`): DFSPH's stiffness `kappa`
    /// of the last constant-density solve (`[0]`, m^2/s^2: the pressure over the density,
    /// `P = kappa rho`, its warm start) and the density excess it tolerates after a merge or a
    /// split (`[1]`, kg/m^3, released over a few steps: `reference::dfsph::JUMP_THRESHOLD`);
    /// carried by split children, mass-weighted by merges; zero under WCSPH (the GPU path writes
    /// zero).
    pub warm_start: [f32; 2],
}

/// Bits of [`Particle::flags`].
#[derive(Clone, Copy, Debug)]
pub struct ParticleFlags;

impl ParticleFlags {
    /// Classified as a surface particle in the last update (Eq 8 distance or the delta criterion).
    pub const SURFACE: u32 = 1 << 0;
    /// Classified as an inner particle in the last update: binned to an even voxel (merge candidate).
    pub const INNER: u32 = 1 << 1;
    /// Produced by a split (cleared when it takes part in a merge).
    pub const SPLIT: u32 = 1 << 2;
    /// Produced by a merge of two or more particles (cleared when it splits).
    pub const MERGED: u32 = 1 << 3;
}

impl Particle {
    /// A particle at rest-state quantities.
    pub fn new(position: Vec3, velocity: Vec3, mass: f32, density: f32, h: f32) -> Self {
        Self { position, mass, velocity, density, h, flags: 0, warm_start: [0.0; 2] }
    }

    /// Whether the particle was classified as surface.
    pub fn is_surface(&self) -> bool {
        self.flags & ParticleFlags::SURFACE != 0
    }

    /// Whether the particle was classified as inner.
    pub fn is_inner(&self) -> bool {
        self.flags & ParticleFlags::INNER != 0
    }

    /// Whether every field is a finite number.
    pub fn is_finite(&self) -> bool {
        self.position.is_finite()
            && self.velocity.is_finite()
            && self.mass.is_finite()
            && self.density.is_finite()
            && self.h.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_wgsl() {
        // WGSL: vec3<f32> (align 16) + f32, vec3<f32> + f32, f32, u32, padded to 16 bytes.
        assert_eq!(std::mem::size_of::<Particle>(), 48);
        assert_eq!(std::mem::offset_of!(Particle, mass), 12);
        assert_eq!(std::mem::offset_of!(Particle, velocity), 16);
        assert_eq!(std::mem::offset_of!(Particle, density), 28);
        assert_eq!(std::mem::offset_of!(Particle, h), 32);
        assert_eq!(std::mem::offset_of!(Particle, flags), 36);
    }
}

/// What the interaction pass computes for one particle (laid out like the WGSL `Interaction`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Interaction {
    /// Pressure + viscosity acceleration `dv/dt` without gravity (m/s^2).
    pub acceleration: Vec3,
    /// Density rate `d rho / dt` of Eq 4 (kg/m^3/s).
    pub density_rate: f32,
    /// `x_p - chi_p`, the offset from the neighbourhood's mass centre (Eq 8), in m.
    pub centre_offset: Vec3,
    /// `sum m_c,i / m_p` over the neighbourhood (the delta criterion).
    pub neighbour_mass: f32,
    /// Neighbours within the interaction radius (walls' mirror images included).
    pub neighbours: u32,
    /// Candidates: particles of the cells the search visited, each tested by distance (the
    /// neighbour-search efficiency figure is `candidates / neighbours`).
    pub candidates: u32,
    /// Table slots the search read: the candidates and the particles of other cells that share
    /// their buckets, rejected by their cell key without a distance test.
    pub slots: u32,
    /// Padding to the WGSL struct's 16-byte alignment.
    pub _pad: u32,
}
