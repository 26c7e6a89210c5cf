//! Statistics of the particle set, as the runner's CSV columns and the `FluidStats` resource.

use bevy::math::DVec3;
use bevy::prelude::*;

use crate::particle::Particle;

/// A snapshot of the simulation's state after a step. Filled by the CPU reference after every
/// step; the GPU plugin fills it asynchronously from a small statistics buffer.
#[derive(Resource, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Resource, Default, Debug)]
pub struct FluidStats {
    /// Steps taken since the start.
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// Time step of the last step (s).
    pub dt: f32,
    /// Live particles.
    pub particles: u32,
    /// Particles classified as surface.
    pub surface: u32,
    /// Particles classified as inner.
    pub inner: u32,
    /// Particles that split into four in the last step.
    pub splits: u32,
    /// Particles removed by merging in the last step.
    pub merges: u32,
    /// Splits suppressed by the capacity in the last step.
    pub suppressed_splits: u32,
    /// Smallest density (kg/m^3).
    pub rho_min: f32,
    /// Mean density over particles (kg/m^3).
    pub rho_avg: f32,
    /// Largest density (kg/m^3).
    pub rho_max: f32,
    /// Largest speed (m/s).
    pub v_max: f32,
    /// Total mass (kg).
    pub mass: f64,
    /// Total linear momentum (kg m/s).
    pub momentum: DVec3,
    /// Total kinetic energy (J).
    pub kinetic_energy: f64,
    /// Wall-clock time of the last step (ms; CPU reference and runner).
    pub wall_ms: f64,
    /// Steps per second of wall-clock time, measured between readbacks (plugin).
    pub steps_per_second: f64,
}

impl FluidStats {
    /// Measures the particle-set quantities (counts, density range, mass, momentum, energy); the
    /// step counters are left at zero.
    pub fn measure(particles: &[Particle]) -> Self {
        let mut s = Self { particles: particles.len() as u32, ..default() };
        if particles.is_empty() {
            return s;
        }
        let (mut rho_min, mut rho_max, mut rho_sum) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f64);
        for p in particles {
            s.surface += p.is_surface() as u32;
            s.inner += p.is_inner() as u32;
            rho_min = rho_min.min(p.density);
            rho_max = rho_max.max(p.density);
            rho_sum += p.density as f64;
            let m = p.mass as f64;
            let v = p.velocity.as_dvec3();
            s.v_max = s.v_max.max(p.velocity.length());
            s.mass += m;
            s.momentum += m * v;
            s.kinetic_energy += 0.5 * m * v.length_squared();
        }
        s.rho_min = rho_min;
        s.rho_max = rho_max;
        s.rho_avg = (rho_sum / particles.len() as f64) as f32;
        s
    }
}
