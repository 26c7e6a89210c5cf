//! The colliders' terms in a DFSPH step (`docs/architecture.md`, "Colliders"), apart from the
//! solver they enter ([`super::dfsph`]): the volume boundary a particle sees, and the fluid's
//! force on each collider from the solves. The WGSL twins are in `shaders/dfsph.wgsl`
//! (`finish_gather`) and `shaders/dfsph_control.wgsl` (`add_solve_forces`).

use bevy::math::Vec3;
use rayon::prelude::*;

use crate::collider::{ColliderForce, PosedCollider};
use crate::kernel;
use crate::particle::Particle;

/// What the colliders add to one particle's gather.
#[derive(Clone, Copy, Debug, Default)]
pub struct SolidTerms {
    /// `rho0 sum_c V_c`: the solid's share of the summed density (kg/m^3).
    pub density: f32,
    /// `g_a = sum_c rho0 grad V_c` (kg/m^4).
    pub gradient: Vec3,
    /// `f_a = sum_c g_c . v_c(x_a)` (kg/m^3/s).
    pub flux: f32,
    /// The solid as water at rest in the surface measures: its mass within the support (kg) ...
    pub mass: f32,
    /// ... and that mass's first moment about the particle (kg m).
    pub moment: Vec3,
}

/// The colliders' terms for a particle at `x` with smoothing length `h`.
pub fn solid_terms(colliders: &[PosedCollider], x: Vec3, h: f32, rho0: f32) -> SolidTerms {
    let mut t = SolidTerms::default();
    for c in colliders {
        if c.distance(x).0 < kernel::SUPPORT * h {
            let (v, grad) = c.volume(x, h);
            t.density += rho0 * v;
            let g = rho0 * grad;
            t.gradient += g;
            t.flux += g.dot(c.velocity_at(x));
            let (volume, moment) = c.support_moments(x, kernel::SUPPORT * h);
            t.mass += rho0 * volume;
            t.moment += rho0 * moment;
        }
    }
    t
}

/// One zeroed force per collider.
pub fn zero_forces(n: usize) -> Vec<ColliderForce> {
    vec![ColliderForce::default(); n]
}

/// `a + b`, collider by collider.
pub fn add_forces(mut a: Vec<ColliderForce>, b: Vec<ColliderForce>) -> Vec<ColliderForce> {
    for (x, y) in a.iter_mut().zip(b) {
        x.force += y.force;
        x.torque += y.torque;
    }
    a
}

/// The reaction on each collider to its share of both solves' velocity changes, at the step's
/// start positions: `m_a (k'_a / dt + k_a) / rho_a rho0 grad V_c` with the divergence solve's
/// stiffness `k'` and the constant-density solve's `k` (the GPU sums the first in dfsph_predict,
/// the second in dfsph_finish).
pub fn solve_forces(colliders: &[PosedCollider], particles: &[Particle], rho: &[f32], divergence: &[f32], density: &[f32], dt: f32, rho0: f32) -> Vec<ColliderForce> {
    let n = colliders.len();
    if n == 0 {
        return Vec::new();
    }
    particles
        .par_iter()
        .enumerate()
        .with_min_len(512)
        .fold(
            || zero_forces(n),
            |mut acc, (i, p)| {
                for (c, f) in colliders.iter().zip(acc.iter_mut()) {
                    if c.distance(p.position).0 < kernel::SUPPORT * p.h {
                        let g = rho0 * c.volume(p.position, p.h).1;
                        let share = p.mass / rho[i];
                        f.add(share * divergence[i] / dt * g, p.position, c.translation);
                        f.add(share * density[i] * g, p.position, c.translation);
                    }
                }
                acc
            },
        )
        .reduce(|| zero_forces(n), add_forces)
}
