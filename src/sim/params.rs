//! GPU mirrors of the parameter resources: `SphParams -> GpuSphParams -> WGSL SphParams`, field by
//! field (plus the domain and the derived Tait constant), and `AdaptiveParams -> GpuAdaptiveParams`
//! with the effective `epsilon_m` and merge cap.

use bytemuck::{Pod, Zeroable};

use crate::params::{AdaptiveParams, SphParams};
use crate::scene::FluidDomain;

/// Mirror of the WGSL `SphParams` (112 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuSphParams {
    /// `SphParams::gravity`.
    pub gravity: [f32; 3],
    /// `SphParams::rest_density`.
    pub rest_density: f32,
    /// `FluidDomain::min`.
    pub domain_min: [f32; 3],
    /// `SphParams::speed_of_sound`.
    pub speed_of_sound: f32,
    /// `FluidDomain::max`.
    pub domain_max: [f32; 3],
    /// `SphParams::gamma`.
    pub gamma: f32,
    /// `SphParams::sigma`.
    pub sigma: f32,
    /// `SphParams::viscosity`.
    pub viscosity: f32,
    /// `SphParams::time_step`.
    pub time_step: f32,
    /// `SphParams::courant`.
    pub courant: f32,
    /// `SphParams::wall_restitution`.
    pub wall_restitution: f32,
    /// `SphParams::wall_friction`.
    pub wall_friction: f32,
    /// Tait `B = rho0 c_s^2 / gamma`.
    pub tait_b: f32,
    /// Where the Eq 6-7 correction applies: bit 0 (`MASS_CORRECTION_NEIGHBOURHOOD`) =
    /// `AdaptiveParams::mass_correction`, bit 1 (`MASS_CORRECTION_DYNAMICS`) =
    /// `AdaptiveParams::mass_correction_in_dynamics`.
    pub mass_correction: u32,
    /// `SphParams::solver_tolerance`.
    pub solver_tolerance: f32,
    /// `SphParams::divergence_tolerance`.
    pub divergence_tolerance: f32,
    /// `1 / kernel::lattice_sum(sigma)`: the DFSPH summed density's normalisation.
    pub lattice_norm: f32,
    /// `SphParams::solver_max_iterations`.
    pub solver_max_iterations: u32,
    /// `SphParams::solver_acceleration`.
    pub solver_acceleration: f32,
    /// The WGSL struct's size is a multiple of 16 bytes (its `vec3` alignment).
    pub _pad: [u32; 3],
}

/// [`GpuSphParams::mass_correction`] bit: Eq 6-7 in the neighbourhood measures (Eq 8, delta).
pub const MASS_CORRECTION_NEIGHBOURHOOD: u32 = 1;
/// [`GpuSphParams::mass_correction`] bit: Eq 6-7 in Eq 2 and Eq 4 as well.
pub const MASS_CORRECTION_DYNAMICS: u32 = 2;

impl GpuSphParams {
    /// From the resources.
    pub fn new(sph: &SphParams, adaptive: &AdaptiveParams, domain: &FluidDomain) -> Self {
        Self {
            gravity: sph.gravity.to_array(),
            rest_density: sph.rest_density,
            domain_min: domain.min.to_array(),
            speed_of_sound: sph.speed_of_sound,
            domain_max: domain.max.to_array(),
            gamma: sph.gamma,
            sigma: sph.sigma,
            viscosity: sph.viscosity,
            time_step: sph.time_step,
            courant: sph.courant,
            wall_restitution: sph.wall_restitution,
            wall_friction: sph.wall_friction,
            tait_b: sph.tait_b(),
            mass_correction: if adaptive.mass_correction { MASS_CORRECTION_NEIGHBOURHOOD } else { 0 }
                | if adaptive.mass_correction_in_dynamics { MASS_CORRECTION_DYNAMICS } else { 0 },
            solver_tolerance: sph.solver_tolerance,
            divergence_tolerance: sph.divergence_tolerance,
            lattice_norm: 1.0 / crate::kernel::lattice_sum(sph.sigma),
            solver_max_iterations: sph.solver_max_iterations,
            solver_acceleration: sph.solver_acceleration,
            _pad: [0; 3],
        }
    }
}

/// Mirror of the WGSL `AdaptiveParams` (32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuAdaptiveParams {
    /// `AdaptiveParams::surface_threshold`.
    pub surface_threshold: f32,
    /// `AdaptiveParams::inner_threshold`.
    pub inner_threshold: f32,
    /// `AdaptiveParams::delta`.
    pub delta: f32,
    /// Effective `epsilon_m` (kg); infinite when adaptivity is off (nothing splits).
    pub split_mass: f32,
    /// `AdaptiveParams::split_distance`.
    pub split_distance: f32,
    /// Effective merge cap (kg).
    pub merge_cap: f32,
    /// `AdaptiveParams::particle_capacity` (at most the buffer capacity).
    pub capacity: u32,
    /// `AdaptiveParams::enabled` (0 or 1).
    pub enabled: u32,
}

impl GpuAdaptiveParams {
    /// From the resources, the bucket cell size and the buffer capacity.
    pub fn new(adaptive: &AdaptiveParams, sph: &SphParams, cell_size: f32, buffer_capacity: u32) -> Self {
        Self {
            surface_threshold: adaptive.surface_threshold,
            inner_threshold: adaptive.inner_threshold,
            delta: adaptive.delta,
            split_mass: if adaptive.enabled { adaptive.split_mass(sph, cell_size) } else { f32::INFINITY },
            split_distance: adaptive.split_distance,
            merge_cap: adaptive.merge_mass_cap(sph, cell_size),
            capacity: adaptive.particle_capacity.min(buffer_capacity),
            enabled: adaptive.enabled as u32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_match_wgsl() {
        assert_eq!(std::mem::size_of::<GpuSphParams>(), 112);
        assert_eq!(std::mem::size_of::<GpuAdaptiveParams>(), 32);
        assert_eq!(std::mem::size_of::<crate::sim::bin::GpuBucketGrid>(), 64);
        assert_eq!(std::mem::size_of::<crate::reference::interact::Interaction>(), 48);
    }
}
