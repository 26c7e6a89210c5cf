//! Pass 4a, **update** (paper section 5.3 step 4): integrate, apply the walls, recompute `h` and
//! classify.
//!
//! ```text
//! rho' = rho + dt d rho/dt,  h' = sigma (m / rho')^(1/3)   (Eq 4, Eq 3; before the force gather)
//! v' = v + dt (dv/dt + g)      x' = x + dt v'               (after the force gather)
//! surface: |x - chi| > t_s h   or   sum m_c / m < delta                       (Eq 8, section 4.1)
//! inner:   not surface and |x - chi| < t_i h                                   (section 4.2)
//! ```
//!
//! Walls: a particle that would leave the domain is put back on the wall (a small margin inside)
//! and its outward normal velocity is reversed and scaled by the restitution; the tangential
//! velocity loses the friction fraction. The density is kept within `[rho0 / 2, 2 rho0]`, a guard
//! that never acts in a healthy simulation.

use rayon::prelude::*;

use super::interact::Interaction;
use crate::kernel;
use crate::params::{AdaptiveParams, SphParams};
use crate::particle::{Particle, ParticleFlags};
use crate::boundary::BoxBoundary;

/// Surface/inner classification of one particle from its interaction (see the module docs).
#[inline]
pub fn classify(p: &Particle, inter: &Interaction, adaptive: &AdaptiveParams) -> u32 {
    let off = inter.centre_offset.length();
    let surface = off > adaptive.surface_threshold * p.h || inter.neighbour_mass < adaptive.delta;
    if surface {
        ParticleFlags::SURFACE
    } else if off < adaptive.inner_threshold * p.h {
        ParticleFlags::INNER
    } else {
        0
    }
}

/// Advances the density over `dt` seconds with the rate of the density pass and recomputes `h`
/// (Eq 3). Runs between the density and the force gathers.
pub fn advance_density(particles: &mut [Particle], interactions: &[Interaction], dt: f32, sph: &SphParams) {
    let (rho_lo, rho_hi) = (0.5 * sph.rest_density, 2.0 * sph.rest_density);
    particles.par_iter_mut().zip(interactions.par_iter()).with_min_len(512).for_each(|(p, inter)| {
        p.density = (p.density + dt * inter.density_rate).clamp(rho_lo, rho_hi);
        p.h = kernel::smoothing_length(p.mass, p.density, sph.sigma);
    });
}

/// Integrates velocity and position over `dt` seconds, applies the walls and classifies (see the
/// module docs).
pub fn integrate(
    particles: &mut [Particle],
    interactions: &[Interaction],
    dt: f32,
    sph: &SphParams,
    adaptive: &AdaptiveParams,
    boundary: &BoxBoundary,
) {
    particles.par_iter_mut().zip(interactions.par_iter()).with_min_len(512).for_each(|(p, inter)| {
        let class = classify(p, inter, adaptive);
        let mut v = p.velocity + dt * (inter.acceleration + sph.gravity);
        let mut x = p.position + dt * v;
        boundary.resolve(&mut x, &mut v);
        p.position = x;
        p.velocity = v;
        p.flags = (p.flags & !(ParticleFlags::SURFACE | ParticleFlags::INNER)) | class;
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::FluidDomain;
    use bevy::math::Vec3;

    #[test]
    fn classification_rules() {
        let a = AdaptiveParams::default();
        let p = Particle::new(Vec3::ZERO, Vec3::ZERO, 1e-3, 1000.0, 0.01);
        let full = Interaction { neighbour_mass: 70.0, ..default() };
        assert_eq!(classify(&p, &full, &a), ParticleFlags::INNER);
        let off = Interaction { centre_offset: Vec3::new(0.0, 0.006, 0.0), neighbour_mass: 40.0, ..default() };
        assert_eq!(classify(&p, &off, &a), ParticleFlags::SURFACE);
        let sparse = Interaction { neighbour_mass: 3.0, ..default() };
        assert_eq!(classify(&p, &sparse, &a), ParticleFlags::SURFACE);
        let between = Interaction { centre_offset: Vec3::new(0.002, 0.0, 0.0), neighbour_mass: 60.0, ..default() };
        assert_eq!(classify(&p, &between, &a), 0);
    }

    #[test]
    fn walls_keep_particles_inside() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::ONE, cell_size: 0.01 };
        let sph = SphParams { wall_restitution: 0.5, ..default() };
        let mut ps = vec![Particle::new(Vec3::new(0.5, 0.001, 0.999), Vec3::new(0.0, -10.0, 5.0), 1e-3, 1000.0, 0.01)];
        let inter = vec![Interaction::default()];
        integrate(&mut ps, &inter, 0.01, &sph, &AdaptiveParams::default(), &BoxBoundary::new(&domain, &sph));
        let p = ps[0];
        assert!(domain.contains(p.position), "{:?}", p.position);
        assert!(p.velocity.y > 0.0 && p.velocity.z < 0.0, "{:?}", p.velocity);
    }

    use bevy::prelude::default;
}
