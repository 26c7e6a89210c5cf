//! **Emission** (the twin of `shaders/emit.wgsl`): each [`FluidEmitter`] appends one layer of
//! particles ([`FluidEmitter::layer`]) at the start of a step whenever the simulated time has
//! reached its next emission time, then schedules the next one `spacing / |velocity|` later. A
//! layer that finds no room under the capacity is counted as suppressed (the time still
//! advances, as on the GPU); an emitter with a `limit` stops before exceeding it.

use crate::params::SphParams;
use crate::particle::Particle;
use crate::scene::FluidEmitter;

/// An emitter and its state: what `emit_state` holds on the GPU.
#[derive(Clone, Debug, PartialEq)]
pub struct EmitterRun {
    /// The nozzle.
    pub emitter: FluidEmitter,
    /// One layer's particles (positions, mass, h, velocity).
    pub layer: Vec<Particle>,
    /// Simulated time of the next layer (s; `f32` as on the GPU).
    pub next: f32,
    /// Particles emitted so far.
    pub emitted: u32,
}

impl EmitterRun {
    /// An emitter that pours its first layer at the first step.
    pub fn new(emitter: FluidEmitter, sph: &SphParams) -> Self {
        Self { layer: emitter.layer(sph), emitter, next: 0.0, emitted: 0 }
    }

    /// The mass poured so far (kg).
    pub fn poured_mass(&self) -> f64 {
        self.layer.first().map_or(0.0, |p| p.mass as f64) * self.emitted as f64
    }
}

/// Runs the emitters in order at simulated time `time`: appends their due layers to `particles`
/// (up to `capacity` particles); returns the particles that found no room.
pub fn emit(particles: &mut Vec<Particle>, runs: &mut [EmitterRun], time: f32, capacity: u32) -> u32 {
    let mut suppressed = 0;
    for run in runs {
        let layer = run.layer.len() as u32;
        let more = run.emitter.limit == 0 || run.emitted + layer <= run.emitter.limit;
        if time >= run.next && more {
            run.next += run.emitter.period();
            if particles.len() as u32 + layer <= capacity {
                particles.extend_from_slice(&run.layer);
                run.emitted += layer;
            } else {
                suppressed += layer;
            }
        }
    }
    suppressed
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::math::Vec3;

    #[test]
    fn layers_come_on_time_within_the_limit_and_the_capacity() {
        let sph = SphParams::default();
        let mut e = FluidEmitter::new(Vec3::new(0.5, 0.8, 0.5), Vec3::new(0.0, -2.0, 0.0), 0.03, 0.01);
        e.limit = 0;
        let mut runs = vec![EmitterRun::new(e, &sph)];
        let layer = runs[0].layer.len() as u32;
        assert!(layer > 20, "{layer}");
        let mut ps = Vec::new();
        // Period 5 ms: layers at t = 0, 5, 10 ms over steps of 2 ms up to 10 ms.
        for step in 0..=5 {
            assert_eq!(emit(&mut ps, &mut runs, step as f32 * 0.002, 10_000), 0);
        }
        assert_eq!(ps.len() as u32, 3 * layer);
        assert!(ps.iter().all(|p| p.velocity == e.velocity && (p.mass - sph.rest_density * 1e-6).abs() < 1e-9));
        // The capacity: a due layer without room is suppressed, the schedule goes on.
        let n = ps.len() as u32;
        assert_eq!(emit(&mut ps, &mut runs, 0.0151, n + layer - 1), layer);
        assert_eq!(ps.len() as u32, n);
        // The limit: no layer that would exceed it.
        runs[0].emitter.limit = runs[0].emitted + layer - 1;
        assert_eq!(emit(&mut ps, &mut runs, 1.0, 10_000), 0);
        assert_eq!(ps.len() as u32, n);
    }
}
