//! Statistics of the particle set, as the runner's CSV columns and the `FluidStats` resource.

use bevy::math::DVec3;
use bevy::prelude::*;

use std::collections::VecDeque;

use crate::params::{AdaptiveParams, ParamWarning};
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
    /// Splits since the start of the simulation (the GPU counts in 32 bits, so this wraps after
    /// 2^32 splits there).
    pub total_splits: u64,
    /// Particles removed by merging since the start of the simulation (wraps like
    /// `total_splits` on the GPU).
    pub total_merges: u64,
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
    /// The real-time factor: simulated seconds per wall-clock second, measured between readbacks
    /// (plugin; the runner measures it since the start of its run). 1 means the water moves at
    /// real speed; 0.1 is slow motion at a tenth.
    pub real_time_factor: f64,
    /// DFSPH: iterations of the last step's constant-density solve (0 under WCSPH).
    pub solver_iterations: u32,
    /// DFSPH: iterations of the last step's divergence solve (0 under WCSPH).
    pub divergence_iterations: u32,
    /// The mean compression `mean(max(rho - rho0, 0)) / rho0` (dimensionless): under DFSPH the
    /// constant-density solve's last measured error (of the predicted density); under WCSPH
    /// measured over the particles' densities (CPU reference; 0 from the GPU path).
    pub density_error: f32,
    /// DFSPH solves that reached `SphParams::solver_max_iterations` without converging, since the
    /// start.
    pub unconverged_solves: u64,
    /// DFSPH on the GPU: solves that stopped unconverged below the cap because fewer iterations
    /// were recorded than they needed, since the start (the plugin records about twice the
    /// iterations the solves took lately, and twice as many after a truncation; counted apart
    /// from `unconverged_solves`).
    pub truncated_solves: u64,
    /// GPU time of one step (ms), measured with timestamp queries around a frame's steps and
    /// smoothed over readbacks (plugin, on devices with timestamp queries; 0 elsewhere). What
    /// `SimulationControl::frame_budget_ms` is spent against.
    pub gpu_ms_per_step: f32,
    /// GPU time of each phase of one step and of the frame's surface list (ms), measured like
    /// `gpu_ms_per_step` (on the first step of a timed frame; 0 where not measured).
    pub gpu_phase_ms: GpuPhaseTimes,
    /// Particles the drains removed in the last step ([`crate::drain`]).
    pub drained: u32,
    /// Particles the drains removed since the start (wraps like `total_splits` on the GPU).
    pub total_drained: u64,
    /// Mass the drains removed since the start (kg): `mass + removed_mass` is the initial mass
    /// plus what the emitters poured.
    pub removed_mass: f64,
    /// Particles with a non-finite field (position, velocity, mass, density or `h`), left out of
    /// every other figure here. Anything but 0 means the simulation diverged: the runner stops
    /// with an error, the plugin stops stepping and puts back its last good state
    /// ([`FluidStats::fault`]).
    pub non_finite: u32,
}

/// Where a step's GPU time goes, by phase (ms; `FluidStats::gpu_phase_ms`, the `sph/gpu_*_ms`
/// diagnostics). The phases are those of docs/architecture.md, "One step".
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Default, Debug)]
pub struct GpuPhaseTimes {
    /// Emitters, bin and merge (or the fixed-sampling copy).
    pub merge: f32,
    /// Time step, neighbour grids, gathers and density update (WCSPH); the DFSPH solve.
    pub interact: f32,
    /// Integration and classification (WCSPH; 0 under DFSPH, whose solve does it).
    pub update: f32,
    /// Split and the step's counters.
    pub split: f32,
    /// The surface list, once per frame.
    pub surface: f32,
}

impl GpuPhaseTimes {
    /// The phases of one step (without the frame's surface list).
    pub fn step_total(&self) -> f32 {
        self.merge + self.interact + self.update + self.split
    }
}

impl FluidStats {
    /// Why these statistics say the simulation diverged, in one line, or `None` when they do
    /// not: a particle with a non-finite field ([`FluidStats::non_finite`]), or one faster than
    /// `max_speed` (m/s; [`SphParams::max_speed`](crate::params::SphParams::max_speed)). The
    /// runner exits with this line; the plugin stops stepping and restores its last good state.
    pub fn fault(&self, max_speed: f32) -> Option<String> {
        if self.non_finite > 0 {
            return Some(format!(
                "step {} produced a non-finite value in {} of {} particles (time step too large or parameters unstable)",
                self.step, self.non_finite, self.particles
            ));
        }
        if !(self.v_max <= max_speed) {
            return Some(format!(
                "step {} made a particle run away at {:.3e} m/s, above SphParams.max_speed = {max_speed} m/s (the solver diverged)",
                self.step, self.v_max
            ));
        }
        None
    }

    /// The mean compression `mean(max(rho - rho0, 0)) / rho0` of a particle set.
    pub fn compression(particles: &[Particle], rest_density: f32) -> f32 {
        if particles.is_empty() {
            return 0.0;
        }
        let sum: f64 = particles.iter().map(|p| (p.density - rest_density).max(0.0) as f64).sum();
        (sum / particles.len() as f64 / rest_density as f64) as f32
    }

    /// Measures the particle-set quantities (counts, density range, mass, momentum, energy); the
    /// step counters are left at zero.
    pub fn measure(particles: &[Particle]) -> Self {
        let mut s = Self { particles: particles.len() as u32, ..default() };
        if particles.is_empty() {
            return s;
        }
        let (mut rho_min, mut rho_max, mut rho_sum) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f64);
        for p in particles {
            if !p.is_finite() {
                s.non_finite += 1;
                continue;
            }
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
        let healthy = particles.len() - s.non_finite as usize;
        if healthy == 0 {
            return s;
        }
        s.rho_min = rho_min;
        s.rho_max = rho_max;
        s.rho_avg = (rho_sum / healthy as f64) as f32;
        s
    }
}

/// Watches the split and merge counters for the adaptive scheme cycling: particles that split and
/// merge again and again while the particle count hardly moves (for example with an
/// `inner_threshold` close to the `surface_threshold`, so that classification noise flips the same
/// particles between surface and inner). Such a fluid churns and costs passes for nothing.
///
/// Over a window of at least [`Self::WINDOW_STEPS`] steps it compares the gross change of the count,
/// `3 splits + merges`, with the particle count and with the net change `3 splits - merges`: it
/// reports when the gross change exceeds [`Self::RATE`] of the particles per step and the net change
/// is below [`Self::NET_FRACTION`] of it. Measured on the `dam_break` scene at 2,000 particles (CPU
/// reference): the default parameters change 0.06% of the particles per step; thresholds 0.12 /
/// 0.11 change 0.43% per step with a net change of 1% of that. One warning per episode: it is
/// given again only after the condition has cleared.
#[derive(Clone, Debug, Default)]
pub struct AdaptivityMonitor {
    /// `(step, total splits, total merges)` samples, oldest first.
    samples: VecDeque<(u64, u64, u64)>,
    warned: bool,
}

impl AdaptivityMonitor {
    /// Shortest window judged, in steps.
    pub const WINDOW_STEPS: u64 = 400;
    /// Gross change of the count per particle and step above which the scheme may cycle.
    pub const RATE: f64 = 0.0025;
    /// Largest net change, as a fraction of the gross change, for a cycle.
    pub const NET_FRACTION: f64 = 0.5;

    /// Feeds the statistics after a step (the cumulative counters `total_splits` and
    /// `total_merges`; samples may skip steps). Returns the warning when an episode starts.
    pub fn observe(&mut self, stats: &FluidStats, adaptive: &AdaptiveParams) -> Option<ParamWarning> {
        let sample = (stats.step, stats.total_splits, stats.total_merges);
        // A reset (the step or a counter went back, or a 32-bit GPU counter wrapped): start afresh.
        if self.samples.back().is_some_and(|&(step, s, m)| sample.0 < step || sample.1 < s || sample.2 < m) {
            self.samples.clear();
            self.warned = false;
        }
        self.samples.push_back(sample);
        // Keep the newest sample that is at least a window old, and everything after it.
        while self.samples.len() > 2 && sample.0 - self.samples[1].0 >= Self::WINDOW_STEPS {
            self.samples.pop_front();
        }
        let &(step0, splits0, merges0) = self.samples.front()?;
        let steps = sample.0 - step0;
        if steps < Self::WINDOW_STEPS || !adaptive.enabled {
            return None;
        }
        let (splits, merges) = (sample.1 - splits0, sample.2 - merges0);
        let gross = (3 * splits + merges) as f64;
        let net = (3 * splits) as f64 - merges as f64;
        let cycling = gross > Self::RATE * stats.particles as f64 * steps as f64 && net.abs() < Self::NET_FRACTION * gross;
        if !cycling {
            self.warned = false;
            return None;
        }
        if self.warned {
            return None;
        }
        self.warned = true;
        Some(ParamWarning::AdaptiveOscillation {
            splits,
            merges,
            steps,
            particles: stats.particles,
            surface_threshold: adaptive.surface_threshold,
            inner_threshold: adaptive.inner_threshold,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(monitor: &mut AdaptivityMonitor, steps: u64, splits_per_step: u64, merges_per_step: u64, particles: u32) -> Vec<ParamWarning> {
        let adaptive = AdaptiveParams::default();
        let mut stats = FluidStats { particles, ..default() };
        let mut out = Vec::new();
        for _ in 0..steps {
            stats.step += 1;
            stats.total_splits += splits_per_step;
            stats.total_merges += merges_per_step;
            out.extend(monitor.observe(&stats, &adaptive));
        }
        out
    }

    #[test]
    fn cycling_is_reported_once_per_episode_and_growth_is_not() {
        let mut m = AdaptivityMonitor::default();
        // 10 splits and 30 merges per step in 4,000 particles: 1.5% per step, net zero.
        let w = feed(&mut m, 1000, 10, 30, 4000);
        assert_eq!(w.len(), 1, "{w:?}");
        let text = w[0].to_string();
        assert!(text.contains("surface_threshold") && text.contains("inner_threshold") && text.contains("4000 particles"), "{text}");
        // Calm again, then a second episode.
        assert!(feed(&mut m, 1000, 0, 0, 4000).is_empty());
        assert_eq!(feed(&mut m, 1000, 10, 30, 4000).len(), 1);
        // Many splits that grow the count (a surge) are not a cycle; nor is a calm, rare exchange.
        let mut m = AdaptivityMonitor::default();
        assert!(feed(&mut m, 1000, 20, 5, 4000).is_empty());
        assert!(feed(&mut m, 1000, 0, 1, 4000).is_empty());
        // Samples that skip steps (the plugin's throttled readback) are judged the same way.
        let mut m = AdaptivityMonitor::default();
        let adaptive = AdaptiveParams::default();
        let mut stats = FluidStats { particles: 4000, ..default() };
        let mut warned = 0;
        for _ in 0..100 {
            stats.step += 16;
            stats.total_splits += 160;
            stats.total_merges += 480;
            warned += m.observe(&stats, &adaptive).is_some() as u32;
        }
        assert_eq!(warned, 1);
        // Fixed sampling never warns.
        let mut m = AdaptivityMonitor::default();
        let fixed = AdaptiveParams { enabled: false, ..default() };
        stats.step = 0;
        assert!((0..1000).all(|_| {
            stats.step += 1;
            stats.total_splits += 10;
            stats.total_merges += 30;
            m.observe(&stats, &fixed).is_none()
        }));
    }
}
