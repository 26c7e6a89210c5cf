//! The CPU reference solver: the step of `docs/architecture.md` ("One step") in plain Rust, deterministic for a
//! given input, multi-threaded with rayon where it pays. It is the oracle the GPU passes are tested
//! against and the `--backend cpu` of the headless runner.
//!
//! Each pass has its own module with the same inputs and outputs as its GPU twin:
//!
//! | pass | module | paper |
//! |---|---|---|
//! | bin (voxel per particle, inner particles on even voxels, sort) | [`bin`] | 5.2, 5.3 step 1 |
//! | merge (co-located particles become one, compaction) | [`merge`] | 4.2, 5.3 step 2 |
//! | neighbour grid (counting sort) | [`neighbors`] | 5.1 |
//! | interact: density gather (Eq 4, 6-7, 8, delta), then force gather (Eq 2, 5) | [`interact`] | 3, 4.1, 5.3 step 3 |
//! | update: density + Eq 3 (between the gathers); integrate, walls, classify | [`update`] | 5.3 step 4 |
//! | split (tetrahedron, prefix-sum slots, capacity), drains | [`split`] | 4.1, 5.2 |
//! | DFSPH: density by summation, divergence and constant-density solves (replaces interact + update under `SphParams::solver = Dfsph`) | [`dfsph`] | Bender & Koschier 2017 |
//! | emission (layers of the emitters, at the start of a step) | [`emit`] | |
//! | prefix sum | [`scan`] | |
//!
//! [`ReferenceSolver::step`] runs them in that order. The phase methods are public so that tests
//! can check invariants between passes (for example conservation across merge and split).

pub mod bin;
pub mod dfsph;
pub mod emit;
pub mod interact;
pub mod merge;
pub mod neighbors;
pub mod scan;
pub mod solids;
pub mod split;
pub mod update;

use std::fmt;
use std::time::Instant;

use bevy::math::Vec3;

use crate::boundary::BoxBoundary;
use crate::collider::{ColliderForce, PosedCollider};
use crate::drain::FluidDrain;
use crate::scene::FluidEmitter;
use emit::EmitterRun;
use crate::kernel;
use crate::params::{AdaptiveParams, ParamError, ParamWarning, PressureSolver, SphParams};
use crate::particle::Particle;
use crate::scene::{FluidDomain, SceneDescription, SceneError};
use crate::stats::FluidStats;
use bin::BucketGrid;
use dfsph::{DfsphConstants, DfsphReport};
use interact::{Interaction, InteractionConstants};
use merge::MergeCounts;
use neighbors::NeighbourGrid;
use split::{SplitConstants, SplitCounts};

/// Why the solver refused to start or to take a step.
#[derive(Clone, Debug, PartialEq)]
pub enum SolverError {
    /// The scene is invalid.
    Scene(SceneError),
    /// A parameter is invalid.
    Param(ParamError),
    /// More particles than the capacity.
    OverCapacity {
        /// Particles given.
        particles: usize,
        /// The capacity.
        capacity: u32,
    },
    /// A particle is NaN/infinite, outside the domain, massless, or its density is outside
    /// `[rho0 / 2, 2 rho0]`.
    InvalidParticle {
        /// Its index.
        index: usize,
    },
    /// The step produced a non-finite value; the state before the step was kept.
    Diverged {
        /// The step that failed.
        step: u64,
    },
    /// Colliders with a solver that has no collider term yet (the weakly compressible one).
    CollidersNeedDfsph,
    /// The step made a particle faster than [`SphParams::max_speed`]: a runaway, not a flow; the
    /// state before the step was kept.
    Runaway {
        /// The step that failed.
        step: u64,
        /// The fastest particle's speed after it (m/s).
        speed: f32,
        /// `SphParams::max_speed` (m/s).
        limit: f32,
    },
}

impl fmt::Display for SolverError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SolverError::Scene(e) => write!(f, "{e}"),
            SolverError::Param(e) => write!(f, "{e}"),
            SolverError::OverCapacity { particles, capacity } => {
                write!(f, "{particles} particles exceed the capacity of {capacity}")
            }
            SolverError::InvalidParticle { index } => {
                write!(f, "particle {index} is not finite, lies outside the domain, has no mass, or has a density outside [rho0/2, 2 rho0]")
            }
            SolverError::CollidersNeedDfsph => write!(
                f,
                "colliders need the DFSPH solver (SphParams::solver = Dfsph): the weakly compressible solver has no collider term yet"
            ),
            SolverError::Runaway { step, speed, limit } => write!(
                f,
                "step {step} made a particle run away at {speed:.3e} m/s, above SphParams.max_speed = {limit} m/s (the solver diverged); the previous state was kept"
            ),
            SolverError::Diverged { step } => write!(
                f,
                "step {step} produced a non-finite value (time step too large or parameters unstable); the previous state was kept"
            ),
        }
    }
}

impl std::error::Error for SolverError {}

impl From<SceneError> for SolverError {
    fn from(e: SceneError) -> Self {
        SolverError::Scene(e)
    }
}

impl From<ParamError> for SolverError {
    fn from(e: ParamError) -> Self {
        SolverError::Param(e)
    }
}

/// The adaptive SPH simulation on the CPU.
#[derive(Clone, Debug)]
pub struct ReferenceSolver {
    sph: SphParams,
    adaptive: AdaptiveParams,
    domain: FluidDomain,
    particles: Vec<Particle>,
    interactions: Vec<Interaction>,
    time: f64,
    step: u64,
    pending: StepCounts,
    /// Splits and merges since the start.
    totals: (u64, u64),
    /// DFSPH solves (divergence and density) that reached the iteration cap, since the start.
    unconverged: u64,
    last_a_max: f32,
    /// The state before the current step, restored if the step diverges (reused, no allocation).
    backup: Vec<Particle>,
    /// The DFSPH neighbour lists' allocations, kept between steps.
    dfsph_scratch: dfsph::DfsphScratch,
    /// The solids besides the walls (see [`Self::set_colliders`]).
    colliders: Vec<PosedCollider>,
    /// The fluid's force on each collider over the last step.
    collider_forces: Vec<ColliderForce>,
    /// The emitters and their state (see [`Self::set_emitters`]).
    emitters: Vec<EmitterRun>,
    /// Their state before the current step (restored with the particles if it diverges).
    emitters_backup: Vec<EmitterRun>,
    /// The drains (see [`Self::set_drains`]).
    drains: Vec<FluidDrain>,
    /// Particles and mass the drains removed since the start.
    removed: (u64, f64),
}

#[derive(Clone, Copy, Debug, Default)]
struct StepCounts {
    merge: MergeCounts,
    split: SplitCounts,
    dt: f32,
    /// Emitted particles that found no room under the capacity.
    emit_suppressed: u32,
    /// The DFSPH solves of the step (`None` under WCSPH).
    solve: Option<DfsphReport>,
}

impl ReferenceSolver {
    /// A solver for a scene (validated and sampled).
    pub fn new(scene: &SceneDescription) -> Result<Self, SolverError> {
        let particles = scene.spawn_particles()?;
        let mut solver = Self::from_particles(scene.domain, scene.sph.clone(), scene.adaptive.clone(), particles)?;
        solver.set_colliders(scene.solids().cloned().collect())?;
        solver.set_emitters(scene.emitters.clone())?;
        solver.set_drains(scene.drains.clone())?;
        Ok(solver)
    }

    /// Replaces the emitters (validated against the domain and the drains; each starts pouring at
    /// the next step). Their spacing may not be finer than the lightest particle's (as on the GPU).
    pub fn set_emitters(&mut self, emitters: Vec<FluidEmitter>) -> Result<(), SolverError> {
        let lightest = self.particles.iter().map(|p| p.mass).fold(f32::INFINITY, f32::min);
        for (index, e) in emitters.iter().enumerate() {
            let refuse = |error: String| SolverError::Scene(SceneError::Emitter { index, error });
            e.validate(&self.domain).map_err(refuse)?;
            let mass = self.sph.rest_density * e.spacing.powi(3);
            if mass < lightest * (1.0 - 1e-6) {
                return Err(refuse(format!("particles of {mass} kg are lighter than the lightest ({lightest} kg): use a spacing at least the blocks'")));
            }
        }
        crate::drain::validate_drains(&self.drains, &emitters, &self.domain).map_err(|e| SolverError::Scene(SceneError::Drain(e)))?;
        self.emitters = emitters.into_iter().map(|e| EmitterRun::new(e, &self.sph)).collect();
        Ok(())
    }

    /// Replaces the drains (validated against the domain and the emitters).
    pub fn set_drains(&mut self, drains: Vec<FluidDrain>) -> Result<(), SolverError> {
        let emitters: Vec<FluidEmitter> = self.emitters.iter().map(|r| r.emitter).collect();
        crate::drain::validate_drains(&drains, &emitters, &self.domain).map_err(|e| SolverError::Scene(SceneError::Drain(e)))?;
        self.drains = drains;
        Ok(())
    }

    /// The drains.
    pub fn drains(&self) -> &[FluidDrain] {
        &self.drains
    }

    /// The emitters and their state.
    pub fn emitters(&self) -> &[EmitterRun] {
        &self.emitters
    }

    /// Replaces the colliders (validated; their transforms and velocities hold until the next
    /// call: a moving collider is a new call each step). Refused under the weakly compressible
    /// solver, which has no collider term yet. The particles are not moved: a collider placed
    /// over particles pushes them out at the next step's contacts.
    pub fn set_colliders(&mut self, colliders: Vec<PosedCollider>) -> Result<(), SolverError> {
        for (index, c) in colliders.iter().enumerate() {
            c.validate()
                .and_then(|()| c.check_domain(self.domain.min, self.domain.max))
                .map_err(|error| SolverError::Scene(SceneError::Collider { index, error }))?;
        }
        let previous = std::mem::replace(&mut self.colliders, colliders);
        self.check_colliders_supported().inspect_err(|_| self.colliders = previous.clone())?;
        if self.colliders.len() != previous.len() {
            // The last step's forces belonged to other colliders.
            self.collider_forces.clear();
        }
        Ok(())
    }

    /// Colliders need the DFSPH solver (the weakly compressible one has no collider term yet).
    fn check_colliders_supported(&self) -> Result<(), SolverError> {
        if !self.colliders.is_empty() && self.sph.solver != PressureSolver::Dfsph {
            return Err(SolverError::CollidersNeedDfsph);
        }
        Ok(())
    }

    /// The colliders.
    pub fn colliders(&self) -> &[PosedCollider] {
        &self.colliders
    }

    /// The fluid's force and torque on each collider over the last step (in the order of
    /// [`Self::colliders`]; empty before the first step with colliders).
    pub fn collider_forces(&self) -> &[ColliderForce] {
        &self.collider_forces
    }

    /// A solver for an explicit particle set.
    pub fn from_particles(
        domain: FluidDomain,
        sph: SphParams,
        adaptive: AdaptiveParams,
        particles: Vec<Particle>,
    ) -> Result<Self, SolverError> {
        sph.validate()?;
        adaptive.validate(&sph, domain.cell_size)?;
        if particles.len() > adaptive.particle_capacity as usize {
            return Err(SolverError::OverCapacity { particles: particles.len(), capacity: adaptive.particle_capacity });
        }
        // Densities outside the solver's own clamp range [rho0 / 2, 2 rho0] are not a fluid state.
        let (rho_lo, rho_hi) = (0.5 * sph.rest_density, 2.0 * sph.rest_density);
        if let Some(index) = particles
            .iter()
            .position(|p| !p.is_finite() || !domain.contains(p.position) || p.mass <= 0.0 || !(rho_lo..=rho_hi).contains(&p.density) || p.h <= 0.0)
        {
            return Err(SolverError::InvalidParticle { index });
        }
        Ok(Self { sph, adaptive, domain, particles, interactions: Vec::new(), time: 0.0, step: 0, pending: StepCounts::default(), totals: (0, 0), unconverged: 0, last_a_max: 0.0, backup: Vec::new(), dfsph_scratch: Default::default(), colliders: Vec::new(), collider_forces: Vec::new(), emitters: Vec::new(), emitters_backup: Vec::new(), drains: Vec::new(), removed: (0, 0.0) })
    }

    /// The particles.
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// The per-particle results of the last interaction pass (same order as [`Self::particles`]
    /// right after [`Self::interact_phase`]).
    pub fn interactions(&self) -> &[Interaction] {
        &self.interactions
    }

    /// The domain.
    pub fn domain(&self) -> &FluidDomain {
        &self.domain
    }

    /// The SPH parameters.
    pub fn sph(&self) -> &SphParams {
        &self.sph
    }

    /// The adaptive parameters.
    pub fn adaptive(&self) -> &AdaptiveParams {
        &self.adaptive
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// Replaces the parameters if they are valid; otherwise keeps the old ones and returns why.
    /// Returns the warnings of the new parameters (a time step above the CFL bound).
    pub fn set_params(&mut self, sph: SphParams, adaptive: AdaptiveParams) -> Result<Vec<ParamWarning>, ParamError> {
        sph.validate()?;
        adaptive.validate(&sph, self.domain.cell_size)?;
        if sph.solver != self.sph.solver {
            // The solvers keep different densities: WCSPH integrates one (rho0 at a free surface),
            // DFSPH sums it (short of rho0 there). Switching starts the new solver from a state
            // it reads correctly: no stale warm start, and no surface deficit turned into tension.
            for p in &mut self.particles {
                p.warm_start = [0.0; 2];
                if sph.solver == PressureSolver::Wcsph {
                    p.density = p.density.max(sph.rest_density);
                    p.h = kernel::smoothing_length(p.mass, p.density, sph.sigma);
                }
            }
        }
        self.sph = sph;
        self.adaptive = adaptive;
        Ok(self.warnings())
    }

    /// Warnings for the current parameters and particles.
    pub fn warnings(&self) -> Vec<ParamWarning> {
        self.sph.time_step_warning(self.h_min()).into_iter().collect()
    }

    /// The smallest smoothing length (m), counting the smallest a split can produce.
    pub fn h_min(&self) -> f32 {
        let h = self.particles.iter().map(|p| p.h).fold(f32::INFINITY, f32::min);
        if self.adaptive.enabled {
            let eps = self.adaptive.split_mass(&self.sph, self.domain.cell_size);
            h.min(kernel::smoothing_length(0.25 * eps, self.sph.rest_density, self.sph.sigma))
        } else {
            h
        }
    }

    /// The `epsilon_m` in effect (kg).
    pub fn split_mass(&self) -> f32 {
        self.adaptive.split_mass(&self.sph, self.domain.cell_size)
    }

    /// The mass at which merging stops (kg).
    pub fn merge_mass_cap(&self) -> f32 {
        self.adaptive.merge_mass_cap(&self.sph, self.domain.cell_size)
    }

    /// Phase 0: the emitters' due layers (at the simulated time of the step's start, as `f32`
    /// like the GPU's step state).
    pub fn emit_phase(&mut self) {
        self.emitters_backup.clone_from(&self.emitters);
        self.pending.emit_suppressed = emit::emit(&mut self.particles, &mut self.emitters, self.time as f32, self.adaptive.particle_capacity);
    }

    /// Phase 1-2: bin into the bucket grid and merge co-located particles (adaptive mode); with
    /// adaptivity off, bin and put the particles in the binning's order
    /// ([`AdaptiveParams::reorder_fixed`]) or leave them as they are.
    pub fn merge_phase(&mut self) -> MergeCounts {
        self.pending.merge = MergeCounts::default();
        if !self.adaptive.enabled && !self.adaptive.reorder_fixed {
            return self.pending.merge;
        }
        // The table for the live count, as on the GPU (STATE_BIN_TABLE): the same particle order.
        let grid = BucketGrid::new(&self.domain, self.particles.len() as u32);
        let binning = bin::bin(&self.particles, &grid, &bin::MergeRule::new(&self.adaptive, &self.sph, &self.domain));
        if !self.adaptive.enabled {
            // Fixed sampling: nothing merges (the rule's cap is 0), the particles only take the
            // binning's order (AdaptiveParams::reorder_fixed; copy.wgsl `copy_sorted`).
            self.particles = binning.order.iter().map(|&i| self.particles[i as usize]).collect();
            return self.pending.merge;
        }
        let (merged, counts) = merge::merge(&self.particles, &binning, self.sph.sigma);
        self.particles = merged;
        self.pending.merge = counts;
        counts
    }

    /// Phase 3: the interaction, as two gathers around the density update (see
    /// [`interact`](mod@interact)): density pass (Eq 4, Eq 8), time step, `rho` and `h` advanced,
    /// force pass (Eq 2, Eq 5). Returns the time step chosen (s).
    pub fn interact_phase(&mut self) -> f32 {
        let k = InteractionConstants::new(&self.sph, &self.adaptive);
        let grid = self.neighbour_grid();
        self.interactions = interact::interact_density(&self.particles, &grid, &self.boundary(), &k);
        let dt = self.time_step();
        update::advance_density(&mut self.particles, &self.interactions, dt, &self.sph);
        // h changed with the density: the force gather gets a grid for the new h_max (as on the GPU).
        let grid = self.neighbour_grid();
        interact::interact_forces(&self.particles, &grid, &self.boundary(), &k, &mut self.interactions);
        self.pending.dt = dt;
        dt
    }

    /// The solids the passes meet (the domain's walls; see [`crate::boundary`]).
    pub fn boundary(&self) -> BoxBoundary {
        BoxBoundary::new(&self.domain, &self.sph)
    }

    /// The neighbour grid over the current positions and `h` (levels by `h`, see
    /// [`crate::neighbours`]; the same construction as `shaders/grid.wgsl`).
    fn neighbour_grid(&self) -> NeighbourGrid {
        NeighbourGrid::build(&self.particles, &self.domain)
    }

    /// The time step for the current state: `min(time_step, CFL bound)` (s), with the largest
    /// acceleration of the previous step in the force criterion.
    pub fn time_step(&self) -> f32 {
        let (mut h_min, mut v_max) = (f32::INFINITY, 0.0f32);
        for p in &self.particles {
            h_min = h_min.min(p.h);
            v_max = v_max.max(p.velocity.length());
        }
        if !h_min.is_finite() {
            return self.sph.time_step;
        }
        let a_max = self.last_a_max.max(self.sph.gravity.length());
        self.sph.time_step.min(kernel::cfl_time_step(self.sph.courant, h_min, self.sph.speed_of_sound, v_max, a_max))
    }

    /// Phases 3-4a under [`PressureSolver::Dfsph`]: the divergence-free solver's step (see
    /// [`dfsph`](mod@dfsph)) in place of the interaction and the update. Returns what the solves did.
    pub fn dfsph_phase(&mut self) -> DfsphReport {
        let grid = self.neighbour_grid();
        let k = DfsphConstants::new(&self.sph, &self.adaptive);
        let previous = if self.pending.dt > 0.0 { self.pending.dt } else { self.sph.time_step };
        let boundary = self.boundary();
        let (report, forces) = dfsph::step_with_colliders(&mut self.particles, &grid, &boundary, &self.colliders, &k, &self.adaptive, previous, &mut self.dfsph_scratch, &mut self.interactions);
        self.collider_forces = forces;
        self.pending.dt = report.dt;
        self.pending.solve = Some(report);
        report
    }

    /// Phase 4a: integrate velocity and position with the forces of the interaction phase, walls,
    /// classify.
    pub fn update_phase(&mut self) {
        assert_eq!(self.interactions.len(), self.particles.len(), "update_phase needs interact_phase first");
        self.last_a_max = self
            .interactions
            .iter()
            .map(|i| (i.acceleration + self.sph.gravity).length())
            .fold(0.0, f32::max);
        let boundary = self.boundary();
        update::integrate(&mut self.particles, &self.interactions, self.pending.dt, &self.sph, &self.adaptive, &boundary);
    }

    /// Phase 4b: split surface particles heavier than `epsilon_m` (adaptive mode only).
    /// Drains remove particles here in both modes (in fixed mode nothing splits).
    pub fn split_phase(&mut self) -> SplitCounts {
        if !self.adaptive.enabled && self.drains.is_empty() {
            self.pending.split = SplitCounts::default();
            return self.pending.split;
        }
        let k = SplitConstants {
            split_mass: if self.adaptive.enabled { self.split_mass() } else { f32::INFINITY },
            split_distance: self.adaptive.split_distance,
            sigma: self.sph.sigma,
            capacity: self.adaptive.particle_capacity,
        };
        let outward: Vec<Vec3> = self.interactions.iter().map(|i| i.centre_offset).collect();
        let (out, counts) = split::split(&self.particles, &outward, &k, &self.boundary(), &self.colliders, &self.drains);
        self.particles = out;
        self.pending.split = counts;
        counts
    }

    /// One whole step: merge, interact, update, split. On a non-finite result the state before the
    /// step is restored and [`SolverError::Diverged`] returned; on a particle faster than
    /// [`SphParams::max_speed`], the same with [`SolverError::Runaway`].
    pub fn step(&mut self) -> Result<FluidStats, SolverError> {
        let start = Instant::now();
        self.backup.clear();
        self.backup.extend_from_slice(&self.particles);
        self.check_colliders_supported()?;
        self.emit_phase();
        self.merge_phase();
        match self.sph.solver {
            PressureSolver::Wcsph => {
                self.pending.solve = None;
                self.interact_phase();
                self.update_phase();
            }
            PressureSolver::Dfsph => {
                self.dfsph_phase();
            }
        }
        self.split_phase();
        // One pass over the particles: the statistics' measure finds the faults (FluidStats::fault).
        let measured = FluidStats::measure(&self.particles);
        let fault = if measured.non_finite > 0 {
            Some(SolverError::Diverged { step: self.step + 1 })
        } else if !(measured.v_max <= self.sph.max_speed) {
            Some(SolverError::Runaway { step: self.step + 1, speed: measured.v_max, limit: self.sph.max_speed })
        } else {
            None
        };
        if let Some(fault) = fault {
            std::mem::swap(&mut self.particles, &mut self.backup);
            std::mem::swap(&mut self.emitters, &mut self.emitters_backup);
            return Err(fault);
        }
        self.step += 1;
        self.time += self.pending.dt as f64;
        self.totals.0 += self.pending.split.splits as u64;
        self.totals.1 += self.pending.merge.removed as u64;
        self.removed.0 += self.pending.split.drained as u64;
        self.removed.1 += self.pending.split.drained_mass;
        if let Some(solve) = &self.pending.solve {
            self.unconverged += !solve.divergence.converged as u64 + !solve.density.converged as u64;
        }
        let mut stats = self.stats_from(measured);
        stats.wall_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(stats)
    }

    /// Statistics of the current state and the last step's counters.
    pub fn stats(&self) -> FluidStats {
        self.stats_from(FluidStats::measure(&self.particles))
    }

    /// [`ReferenceSolver::stats`] from the measure of the current particles.
    fn stats_from(&self, mut s: FluidStats) -> FluidStats {
        s.step = self.step;
        s.time = self.time;
        s.dt = self.pending.dt;
        s.splits = self.pending.split.splits;
        s.suppressed_splits = self.pending.split.suppressed + self.pending.emit_suppressed;
        s.drained = self.pending.split.drained;
        (s.total_drained, s.removed_mass) = self.removed;
        s.merges = self.pending.merge.removed;
        (s.total_splits, s.total_merges) = self.totals;
        s.unconverged_solves = self.unconverged;
        match &self.pending.solve {
            Some(solve) => {
                s.solver_iterations = solve.density.iterations;
                s.divergence_iterations = solve.divergence.iterations;
                s.density_error = solve.density.error;
            }
            None => s.density_error = FluidStats::compression(&self.particles, self.sph.rest_density),
        }
        s
    }

    /// Indices of the surface particles (the render list of section 6).
    pub fn surface_indices(&self) -> Vec<u32> {
        (0..self.particles.len() as u32).filter(|&i| self.particles[i as usize].is_surface()).collect()
    }
}
