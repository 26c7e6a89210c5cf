//! The whole adaptive step on the GPU, in the order of docs/architecture.md ("One step") (and of
//! [`ReferenceSolver::step`](crate::reference::ReferenceSolver::step)):
//!
//! ```text
//! adaptive: bin A -> merge A into B        fixed: bin A -> copy A to B in the bin order (or as is)
//! reduce h, v -> time step -> neighbour grid -> density gather
//! advance density (Eq 4), h (Eq 3) -> reduce h -> neighbour grid -> force gather
//! integrate, walls, classify B -> split B into A (nothing splits in fixed mode)
//! once per frame, after its last step: surface list of A (the render buffer) into B
//! ```
//!
//! The live count stays in the GPU step state; every dispatch size comes from indirect arguments
//! the GPU writes; nothing is read back inside a step.
//!
//! **Transient data lives in the buffers that are dead at the time** (docs/architecture.md,
//! "Buffers and bytes per particle"): A is dead from the merge (which reads it) to the split
//! (which writes it), so it holds the neighbour probes of the grid builds and gathers; B is dead
//! from the split to the next merge, so it holds the surface list between the frame's last step
//! and its render grid; the interactions are dead from the split to the next gathers, so they
//! hold the binning's voxel keys (bin to merge). 40 bytes per particle of capacity fewer, no
//! pass changed.

use bytemuck::{Pod, Zeroable};

// The colliders' part of the API (setting them, their forces, their motion between posings).
mod colliders;

use super::bin::{GpuBin, GpuBucketGrid};
use super::checkpoint::GpuCheckpoint;
use super::colliders::GpuColliders;
use super::context::GpuContext;
pub use super::error::GpuSimError;
// The collider limits and the force readback's layout, for users of the engine directly.
pub use super::colliders::{decode_forces, FORCE_WORDS, MAX_COLLIDERS};
// What `read_stats` returns.
pub use super::stats::GpuFluidStats;
use super::dfsph::{GpuDfsph, PAIR_LIST_SLOTS};
use super::dispatch::ParticleDispatch;
use super::emit::GpuEmitterPass;
use crate::drain::FluidDrain;
use super::grid::GpuGrid;
use super::interact::GpuInteract;
use super::merge::GpuMerge;
use super::params::{GpuAdaptiveParams, GpuSphParams};
use super::split::GpuSplit;
use super::stats::GpuStats;
use super::step::GpuStepControl;
use super::surface::GpuSurface;
use super::update::GpuUpdate;
use crate::params::{AdaptiveParams, PressureSolver, SphParams};
use crate::particle::{Interaction, Particle};
use crate::grid::{BucketGrid, MergeRule};
use crate::scene::{FluidDomain, FluidEmitter};

/// The phases of one step, in order ([`GpuSimulation::encode_step_marked`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepPhase {
    /// Emitters, bin and merge (or the fixed-sampling copy).
    Merge,
    /// Time step, neighbour grids and gathers, density update (WCSPH); the whole DFSPH solve.
    Interact,
    /// Integration and classification (WCSPH; DFSPH does it in its solve: empty).
    Update,
    /// Split and the step's end (counters, time).
    Split,
}

/// `h_max / h_min` above which [`GpuStepState::loop_limit_warning`] warns on a loop-limited device
/// (lavapipe: measured on a line of particles around one large one, 10x passes with 21,339 table
/// slots read by the large one, 16x fails with 84,817; the default merge cap keeps the ratio near
/// 5).
pub const LOOP_LIMITED_H_RATIO: f32 = 8.0;

/// The GPU step state (WGSL `STATE_*` words), as read back by tools and tests.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuStepState {
    /// Live particles.
    pub live: u32,
    /// Largest `h` (bits of f32).
    pub h_max: u32,
    /// Smallest `h` (bits of f32).
    pub h_min: u32,
    /// Largest speed (bits of f32).
    pub v_max: u32,
    /// Largest acceleration of the last update (bits of f32).
    pub a_max: u32,
    /// The finest neighbour level's cell size along `y` and `z` (bits of f32; along `x` cells
    /// are `neighbours::X_CELLS_PER_CELL` times narrower).
    pub cell: u32,
    /// The finest neighbour level's dims (`x` in narrow cells).
    pub dims: [u32; 3],
    /// Buckets of the neighbour table in use (`neighbour_table_for` the live count).
    pub cells: u32,
    /// Time step of the last step (bits of f32).
    pub dt: u32,
    /// Splits in the last step.
    pub splits: u32,
    /// Splits suppressed by the capacity in the last step.
    pub suppressed: u32,
    /// Particles removed by merging in the last step.
    pub merged: u32,
    /// Live particles before the last merge.
    pub before_merge: u32,
    /// Steps taken.
    pub step: u32,
    /// Simulated time: compensated sum (bits of f32) ...
    pub time: u32,
    /// ... and its compensation (bits of f32).
    pub time_compensation: u32,
    /// Entries of the surface list.
    pub surface: u32,
    /// Particles an emitter could not add this step for lack of capacity (also in `suppressed`).
    pub emit_suppressed: u32,
    /// Splits since the start (wraps at 2^32).
    pub total_splits: u32,
    /// Particles removed by merging since the start (wraps at 2^32).
    pub total_merged: u32,
    /// Buckets of the binning table in use in the last step (follows the live count).
    pub bin_table: u32,
    /// DFSPH: iterations of the last constant-density solve (0 under WCSPH).
    pub solver_iterations: u32,
    /// DFSPH: iterations of the last divergence solve.
    pub divergence_iterations: u32,
    /// DFSPH: the last constant-density solve's mean error (bits of f32).
    pub density_error: u32,
    /// DFSPH: solves that hit the iteration cap since the start.
    pub unconverged_solves: u32,
    /// DFSPH: solves that ended unconverged at the last recorded iteration, below the cap, since
    /// the start (the recording was too short: see [`GpuDfsph::set_recorded_iterations`]).
    pub truncated_solves: u32,
    /// Particles the drains removed in the last step.
    pub drained: u32,
    /// Particles the drains removed since the start (wraps at 2^32).
    pub total_drained: u32,
    /// Mass the drains removed since the start: compensated sum (bits of f32) ...
    pub removed_mass: u32,
    /// ... and its compensation (bits of f32).
    pub removed_mass_compensation: u32,
}

impl GpuStepState {
    /// The time step of the last step (s).
    pub fn dt(&self) -> f32 {
        f32::from_bits(self.dt)
    }

    /// The last constant-density solve's mean error (DFSPH; 0 under WCSPH).
    pub fn density_error(&self) -> f32 {
        f32::from_bits(self.density_error)
    }

    /// Writes the pressure solver's counters of this state into `stats` (`solver_iterations`,
    /// `divergence_iterations`, `density_error`, `unconverged_solves`; zero under WCSPH), and the
    /// drains' (`drained`, `total_drained`, `removed_mass`).
    pub fn write_solver_stats(&self, stats: &mut crate::stats::FluidStats) {
        stats.solver_iterations = self.solver_iterations;
        stats.divergence_iterations = self.divergence_iterations;
        stats.density_error = self.density_error();
        stats.unconverged_solves = self.unconverged_solves as u64;
        stats.truncated_solves = self.truncated_solves as u64;
        stats.drained = self.drained;
        stats.total_drained = self.total_drained as u64;
        stats.removed_mass = self.removed_mass();
    }

    /// `h_max / h_min` of the last reduction (1 before the first step).
    pub fn h_ratio(&self) -> f32 {
        let (hi, lo) = (f32::from_bits(self.h_max), f32::from_bits(self.h_min));
        if lo > 0.0 && hi.is_finite() && hi >= lo { hi / lo } else { 1.0 }
    }

    /// The warning for a state that a loop-limited device ([`GpuContext::loop_limited`]: Mesa's
    /// llvmpipe) may step wrongly: `h_max / h_min` above [`LOOP_LIMITED_H_RATIO`], where the
    /// largest particles' neighbour search can exceed the compiler's loop limit and return too few
    /// neighbours for their SIMD group. `None` on other devices or below the ratio.
    pub fn loop_limit_warning(&self, ctx: &GpuContext) -> Option<String> {
        let ratio = self.h_ratio();
        (ctx.loop_limited() && ratio > LOOP_LIMITED_H_RATIO).then(|| {
            format!(
                "h_max / h_min = {ratio:.1} at step {}: on {} (llvmpipe ends every loop of a SIMD group after 65,535 iterations) a particle with h above about {LOOP_LIMITED_H_RATIO}x the smallest can get too few neighbours, so the GPU steps may be wrong; lower AdaptiveParams::max_mass, or run on a hardware GPU or the CPU backend",
                self.step, ctx.adapter.name
            )
        })
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        f32::from_bits(self.time) as f64 - f32::from_bits(self.time_compensation) as f64
    }

    /// The mass the drains removed since the start (kg).
    pub fn removed_mass(&self) -> f64 {
        f32::from_bits(self.removed_mass) as f64 - f32::from_bits(self.removed_mass_compensation) as f64
    }
}

/// The simulation's GPU buffers and passes.
pub struct GpuSimulation {
    /// Particle capacity of the buffers.
    pub capacity: u32,
    /// Smallest initial particle mass (emitters may not add lighter particles).
    m_min: f32,
    /// Particle buffers: the step starts and ends in `particles[0]`. Between the merge and the
    /// split `particles[0]` holds the neighbour probes; after the surface phase `particles[1]`
    /// holds the surface list.
    pub particles: [wgpu::Buffer; 2],
    /// The step state (`GpuStepState`).
    pub state: wgpu::Buffer,
    /// Per-particle interaction results (same order as `particles[1]` during the step; between
    /// the bin and the merge, the binning's voxel keys).
    pub interactions: wgpu::Buffer,
    params_buffer: wgpu::Buffer,
    adaptive_buffer: wgpu::Buffer,
    adaptive_enabled: bool,
    /// `AdaptiveParams::reorder_fixed`: fixed sampling bins and copies in the binning's order.
    reorder_fixed: bool,
    dispatch: ParticleDispatch,
    bin: GpuBin,
    merge: GpuMerge,
    copy: wgpu::ComputePipeline,
    copy_group: wgpu::BindGroup,
    copy_sorted: wgpu::ComputePipeline,
    copy_sorted_group: wgpu::BindGroup,
    step_control: GpuStepControl,
    grid: GpuGrid,
    interact: GpuInteract,
    update: GpuUpdate,
    dfsph: GpuDfsph,
    solver: PressureSolver,
    colliders: GpuColliders,
    /// The next recorded step first anchors the colliders' poses at the state's time (set by
    /// [`GpuSimulation::set_colliders`] and [`GpuSimulation::anchor_colliders`]; only read while
    /// extrapolating).
    anchor_pending: std::sync::atomic::AtomicBool,
    split: GpuSplit,
    stats: GpuStats,
    surface: GpuSurface,
    emitters: Vec<GpuEmitterPass>,
    emitter_specs: Vec<FluidEmitter>,
    emitter_sph: SphParams,
    /// The last good state ([`GpuSimulation::enable_checkpoint`]; the plugin's).
    checkpoint: Option<GpuCheckpoint>,
}

impl GpuSimulation {
    /// Uploads `particles` and builds every pass for buffers of `capacity` particles.
    pub fn new(
        ctx: &GpuContext,
        domain: &FluidDomain,
        sph: &SphParams,
        adaptive: &AdaptiveParams,
        particles: &[Particle],
        capacity: u32,
    ) -> Result<Self, GpuSimError> {
        let m_min = particles.iter().map(|p| p.mass).fold(f32::INFINITY, f32::min);
        Self::build(ctx, domain, sph, adaptive, particles, m_min, capacity)
    }

    /// A simulation with larger buffers holding the same state: the live particles and the step
    /// state are copied on the GPU (nothing is read back). Used when splits were suppressed.
    pub fn grow(
        &self,
        ctx: &GpuContext,
        domain: &FluidDomain,
        sph: &SphParams,
        adaptive: &AdaptiveParams,
        capacity: u32,
    ) -> Result<Self, GpuSimError> {
        // The solver the steps run (DFSPH while colliders are set, whatever `sph` asks).
        let sph = &SphParams { solver: self.solver, ..sph.clone() };
        let mut grown = Self::build(ctx, domain, sph, adaptive, &[], self.m_min, capacity.max(self.capacity))?;
        grown.set_emitters(ctx, &self.emitter_specs, &self.emitter_sph)?;
        grown.set_colliders(ctx, self.colliders.colliders())?;
        grown.colliders.set_accumulate(ctx, self.colliders.accumulates());
        grown.colliders.set_extrapolate(ctx, self.colliders.extrapolates());
        let (modes, time) = self.colliders.extrapolations();
        grown.colliders.set_extrapolations(ctx, modes, time);
        grown.split.set_drains(ctx, self.split.drains());
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:grow") });
        encoder.copy_buffer_to_buffer(&self.particles[0], 0, &grown.particles[0], 0, self.capacity as u64 * ctx.precision().particle_bytes());
        encoder.copy_buffer_to_buffer(&self.state, 0, &grown.state, 0, std::mem::size_of::<GpuStepState>() as u64);
        for (old, new) in self.emitters.iter().zip(&grown.emitters) {
            encoder.copy_buffer_to_buffer(&old.emit_state, 0, &new.emit_state, 0, 16);
        }
        ctx.queue.submit([encoder.finish()]);
        Ok(grown)
    }

    fn build(
        ctx: &GpuContext,
        domain: &FluidDomain,
        sph: &SphParams,
        adaptive: &AdaptiveParams,
        particles: &[Particle],
        m_min: f32,
        capacity: u32,
    ) -> Result<Self, GpuSimError> {
        if particles.len() > capacity as usize {
            return Err(GpuSimError::OverCapacity { particles: particles.len(), capacity });
        }
        let limit = ctx.device.limits().max_storage_buffer_binding_size;
        let check = |what: &'static str, bytes: u64| {
            if bytes > limit { Err(GpuSimError::BufferTooLarge { what, bytes, limit }) } else { Ok(()) }
        };
        let precision = ctx.precision();
        let particle_bytes = capacity as u64 * precision.particle_bytes();
        check("particle", particle_bytes)?;
        let bucket = BucketGrid::new(domain, capacity);
        check("binning table", bucket.table as u64 * 4)?;
        let table = crate::neighbours::neighbour_table_size(capacity);
        check("neighbour table", table as u64 * 4)?;

        let mut initial = particles.to_vec();
        initial.resize(capacity as usize, Particle::default());
        let a = ctx.storage_init("sph:buffer:particles-a", &precision.pack_particles(&initial));
        let b = ctx.storage("sph:buffer:particles-b", particle_bytes, wgpu::BufferUsages::empty());
        let state0 = GpuStepState { live: particles.len() as u32, ..Default::default() };
        let state = ctx.storage_init("sph:buffer:state", &[state0]);
        let interactions = ctx.storage("sph:buffer:interactions", capacity as u64 * precision.interaction_bytes(), wgpu::BufferUsages::empty());
        let pressure_terms = ctx.storage("sph:buffer:pressure-terms", capacity as u64 * 4, wgpu::BufferUsages::empty());
        let params_buffer = ctx.uniform("sph:buffer:sph-params", &GpuSphParams::new(sph, adaptive, domain));
        let gpu_adaptive = GpuAdaptiveParams::new(adaptive, sph, domain.cell_size, capacity);
        let adaptive_buffer = ctx.uniform("sph:buffer:adaptive-params", &gpu_adaptive);

        let dispatch = ParticleDispatch::new(ctx, &state)?;
        // The voxel keys live in the interactions, dead from the split to the next gathers.
        let bin = GpuBin::new(ctx, &GpuBucketGrid::new(&bucket, &MergeRule::new(adaptive, sph, domain)), &a, &state, &interactions, capacity, table)?;
        let merge = GpuMerge::new(ctx, sph.sigma, &bin, &state, &a, &b, capacity)?;
        let pipes = ctx.pipelines()?;
        let copy = pipes.copy.pipeline().clone();
        let copy_buffers = [("state", &state), ("particles_in", &a), ("particles_out", &b), ("sorted", &bin.sort.sorted)];
        let copy_group = pipes.copy.bind(ctx, 0, &copy_buffers)?;
        let copy_sorted = pipes.copy_sorted.pipeline().clone();
        let copy_sorted_group = pipes.copy_sorted.bind(ctx, 0, &copy_buffers)?;
        let step_control = GpuStepControl::new(ctx, &params_buffer, &state, &b, bucket.table)?;
        // The neighbour grid's counting sort shares the binning's buffers: the binning's order is
        // dead once the merge has run, before the grid is built.
        let cells = bin.sort.sharing(ctx, "cells", super::grid::STATE_CELLS, &state)?;
        debug_assert_eq!(cells.table(), table);
        // The probes live in A, dead from the merge to the split.
        let grid = GpuGrid::new(ctx, &params_buffer, &state, &b, &a, cells)?;
        let interact = GpuInteract::new(ctx, &params_buffer, &state, &b, &grid, &interactions, &pressure_terms)?;
        let update = GpuUpdate::new(ctx, &params_buffer, &adaptive_buffer, &state, &b, &interactions, &pressure_terms)?;
        let colliders = GpuColliders::new(ctx);
        let dfsph = GpuDfsph::new(ctx, &params_buffer, &adaptive_buffer, &state, &b, &grid, &interactions, &dispatch, &a, &colliders, capacity, sph.solver_max_iterations, PAIR_LIST_SLOTS, sph.solver == PressureSolver::Dfsph)?;
        // The merge's, the split's and the surface's compactions run one after the other: one
        // block serves them all.
        let split = GpuSplit::new(ctx, &params_buffer, &adaptive_buffer, &state, &b, &interactions, &a, &colliders.buffer, merge.compaction.clone())?;
        let stats = GpuStats::new(ctx, &state, &a, capacity)?;
        // The surface list lives in B, dead from the split to the next merge.
        let surface = GpuSurface::new(ctx, &state, &a, &b, merge.compaction.clone())?;
        Ok(Self {
            capacity,
            m_min,
            particles: [a, b],
            state,
            interactions,
            params_buffer,
            adaptive_buffer,
            adaptive_enabled: adaptive.enabled,
            reorder_fixed: adaptive.reorder_fixed,
            dispatch,
            bin,
            merge,
            copy,
            copy_group,
            copy_sorted,
            copy_sorted_group,
            step_control,
            grid,
            interact,
            update,
            dfsph,
            solver: sph.solver,
            colliders,
            anchor_pending: std::sync::atomic::AtomicBool::new(true),
            split,
            stats,
            surface,
            emitters: Vec::new(),
            emitter_specs: Vec::new(),
            emitter_sph: sph.clone(),
            checkpoint: None,
        })
    }

    /// Replaces the emitters (each validated against the domain by the caller). Their particles
    /// must not be lighter than the lightest initial particle (the neighbour grid is sized by it).
    pub fn set_emitters(&mut self, ctx: &GpuContext, emitters: &[FluidEmitter], sph: &SphParams) -> Result<(), GpuSimError> {
        for (i, d) in self.split.drains().iter().enumerate() {
            if let Some(j) = emitters.iter().position(|e| d.overlaps_emitter(e)) {
                return Err(GpuSimError::Drain(format!("drain {i} overlaps emitter {j}: it would remove the water as it is poured")));
            }
        }
        let mut passes = Vec::with_capacity(emitters.len());
        for (i, e) in emitters.iter().enumerate() {
            let pass = GpuEmitterPass::new(ctx, e, sph, i == 0, &self.state, &self.particles[0])?;
            if pass.mass < self.m_min * (1.0 - 1e-6) {
                return Err(GpuSimError::EmitterTooLight { mass: pass.mass, spacing: e.spacing, lightest: self.m_min });
            }
            passes.push(pass);
        }
        self.emitters = passes;
        self.emitter_specs = emitters.to_vec();
        self.emitter_sph = sph.clone();
        Ok(())
    }

    /// Replaces the drains for the following steps (each validated here against `domain` and the
    /// emitters; on an error nothing changes). One buffer write.
    pub fn set_drains(&mut self, ctx: &GpuContext, domain: &FluidDomain, drains: &[FluidDrain]) -> Result<(), GpuSimError> {
        crate::drain::validate_drains(drains, &self.emitter_specs, domain).map_err(GpuSimError::Drain)?;
        self.split.set_drains(ctx, drains);
        Ok(())
    }

    /// The drains in use.
    pub fn drains(&self) -> &[FluidDrain] {
        self.split.drains()
    }

    /// Replaces the parameters (already validated by the caller) for the following steps. A switch
    /// to the weakly compressible solver while colliders are set is refused with a warning (its
    /// passes do not read them: the water would leak into the solids); the steps stay DFSPH.
    pub fn set_params(&mut self, ctx: &GpuContext, domain: &FluidDomain, sph: &SphParams, adaptive: &AdaptiveParams) {
        let mut sph = sph.clone();
        if sph.solver != PressureSolver::Dfsph && !self.colliders.colliders().is_empty() {
            bevy::log::warn!("the weakly compressible solver does not read colliders: the steps stay DFSPH while colliders are set");
            sph.solver = PressureSolver::Dfsph;
        }
        let sph = &sph;
        ctx.queue.write_buffer(&self.params_buffer, 0, bytemuck::bytes_of(&GpuSphParams::new(sph, adaptive, domain)));
        let gpu_adaptive = GpuAdaptiveParams::new(adaptive, sph, domain.cell_size, self.capacity);
        ctx.queue.write_buffer(&self.adaptive_buffer, 0, bytemuck::bytes_of(&gpu_adaptive));
        self.bin.set_merge_rule(ctx, &MergeRule::new(adaptive, sph, domain));
        self.merge.set_sigma(ctx, sph.sigma);
        self.adaptive_enabled = adaptive.enabled;
        self.reorder_fixed = adaptive.reorder_fixed;
        if self.solver == PressureSolver::Dfsph && sph.solver == PressureSolver::Wcsph {
            let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:solver-switch") });
            self.dispatch.encode(&mut encoder);
            self.dfsph.encode_leave(&mut encoder, &self.dispatch);
            ctx.queue.submit([encoder.finish()]);
            // WCSPH reads neither the pair lists nor the fields: give their memory back (a switch
            // to DFSPH allocates them again, below).
            match self.new_dfsph(ctx, sph.solver_max_iterations, 0, false) {
                Ok(dfsph) => self.dfsph = dfsph,
                Err(e) => bevy::log::warn!("DFSPH buffers not freed ({e})"),
            }
        }
        let mut solver = sph.solver;
        if sph.solver == PressureSolver::Dfsph && (!self.dfsph.is_active() || self.dfsph.list_slots() == 0) {
            // Built for WCSPH (or without pair lists): the fields and the lists are allocated now.
            if let Err(e) = self.rebuild_dfsph(ctx, sph.solver_max_iterations, PAIR_LIST_SLOTS) {
                if self.dfsph.is_active() {
                    bevy::log::warn!("DFSPH pair lists not allocated ({e}): the solves walk the neighbour grid");
                } else {
                    bevy::log::warn!("DFSPH buffers not allocated ({e}): the steps stay weakly compressible");
                    solver = PressureSolver::Wcsph;
                }
            }
        }
        self.solver = solver;
        self.dfsph.max_iterations = sph.solver_max_iterations;
    }

    /// Rebuilds the DFSPH passes, sized for DFSPH steps, with `list_slots` pair-list slots per
    /// particle (0: the solves walk the grid); the state between steps is in the particles, so
    /// nothing is lost.
    pub fn rebuild_dfsph(&mut self, ctx: &GpuContext, max_iterations: u32, list_slots: u32) -> Result<(), GpuSimError> {
        self.dfsph = self.new_dfsph(ctx, max_iterations, list_slots, true)?;
        Ok(())
    }

    /// The DFSPH passes over this simulation's buffers and colliders (`active`: sized for DFSPH
    /// steps; otherwise stubs for weakly compressible ones, [`GpuDfsph::is_active`]).
    fn new_dfsph(&self, ctx: &GpuContext, max_iterations: u32, list_slots: u32, active: bool) -> Result<GpuDfsph, GpuSimError> {
        GpuDfsph::new(
            ctx,
            &self.params_buffer,
            &self.adaptive_buffer,
            &self.state,
            &self.particles[1],
            &self.grid,
            &self.interactions,
            &self.dispatch,
            &self.particles[0],
            &self.colliders,
            self.capacity,
            max_iterations,
            list_slots,
            active,
        )
    }

    /// The pressure solver the steps run.
    pub fn solver(&self) -> PressureSolver {
        self.solver
    }

    /// Compute dispatches one step records (fixed or adaptive as configured), counted by recording
    /// a step into an encoder that is never submitted. Uses the process-wide counter of
    /// [`super::context::count_dispatch`]: do not record other work on other threads meanwhile.
    pub fn dispatches_per_step(&self, ctx: &GpuContext) -> u64 {
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:count-dispatches") });
        let before = super::context::dispatches_recorded();
        self.encode_step(&mut encoder);
        super::context::dispatches_recorded() - before
    }

    /// Runs one step with a timestamp pair around each of its compute passes and returns each
    /// pass label's GPU time ([`super::profile::profile`]): where a step's time goes. The step is
    /// real (the simulation advances by it). Blocking; tools and the bench only.
    pub fn profile_step(&self, ctx: &GpuContext) -> Result<super::profile::StepProfile, super::profile::ProfileError> {
        super::profile::profile(ctx, |encoder| self.encode_step(encoder))
    }

    /// Records one whole step. The surface list is not part of it: record
    /// [`GpuSimulation::encode_surface_phase`] after the last step of a frame, before the render
    /// grid reads the list ([`GpuSimulation::step`] does).
    pub fn encode_step(&self, encoder: &mut wgpu::CommandEncoder) {
        self.encode_step_marked(encoder, &mut |_, _| {});
    }

    /// [`GpuSimulation::encode_step`], calling `after` on the encoder at the end of each phase
    /// (the plugin writes a timestamp there: the per-phase GPU times of `FluidStats::gpu_phase_ms`).
    pub fn encode_step_marked(&self, encoder: &mut wgpu::CommandEncoder, after: &mut dyn FnMut(&mut wgpu::CommandEncoder, StepPhase)) {
        // The colliders' anchor: the state's time at this step's start (a copy on the GPU).
        if self.anchor_pending.swap(false, std::sync::atomic::Ordering::Relaxed) {
            self.colliders.encode_anchor(encoder, &self.state);
        }
        // Emission first: the step then records its live count and dispatches over the new ones.
        for emitter in &self.emitters {
            emitter.encode(encoder);
        }
        self.encode_merge_phase(encoder);
        after(encoder, StepPhase::Merge);
        self.encode_interact_phase(encoder);
        after(encoder, StepPhase::Interact);
        self.encode_update_phase(encoder);
        after(encoder, StepPhase::Update);
        self.encode_split_phase(encoder);
        self.step_control.encode_finish_step(encoder);
        after(encoder, StepPhase::Split);
    }

    /// Phase 1-2: bin and merge `particles[0]` into `particles[1]`; in fixed mode bin and copy in
    /// the binning's order (`AdaptiveParams::reorder_fixed`), or copy as they are.
    pub fn encode_merge_phase(&self, encoder: &mut wgpu::CommandEncoder) {
        self.dispatch.encode(encoder);
        self.step_control.encode_step_start(encoder);
        if self.adaptive_enabled {
            self.step_control.encode_bin_table(encoder);
            self.bin.encode(encoder, &self.dispatch);
            self.merge.encode(encoder, &self.dispatch, &self.state);
            self.step_control.encode_count_merges(encoder);
            self.dispatch.encode(encoder);
        } else if self.reorder_fixed {
            // The merge rule of fixed mode merges nothing (MergeRule::new): every particle keeps
            // its closest voxel, and the copy only permutes.
            self.step_control.encode_bin_table(encoder);
            self.bin.encode(encoder, &self.dispatch);
            GpuContext::pass(encoder, "sph:pass:copy-sorted", &self.copy_sorted, &self.copy_sorted_group, Some(&self.dispatch.args));
        } else {
            GpuContext::pass(encoder, "sph:pass:copy", &self.copy, &self.copy_group, Some(&self.dispatch.args));
        }
    }

    /// Phase 3: time step, density gather, density update, force gather (on `particles[1]`);
    /// under DFSPH the divergence-free solver's step instead (phases 3-4a, [`GpuDfsph`]). Its
    /// neighbour grids write their probes into `particles[0]`, which the split overwrites.
    pub fn encode_interact_phase(&self, encoder: &mut wgpu::CommandEncoder) {
        if self.solver == PressureSolver::Dfsph {
            // h is Eq 3 at rho0 (it changes only with merges and splits): one grid serves the step.
            self.step_control.encode_reduce(encoder, &self.dispatch);
            self.grid.encode_build(encoder, &self.dispatch);
            self.dfsph.encode(encoder, &self.dispatch);
            return;
        }
        self.step_control.encode_reduce(encoder, &self.dispatch);
        self.step_control.encode_choose_dt(encoder);
        self.grid.encode_build(encoder, &self.dispatch);
        self.interact.encode_density(encoder, &self.dispatch);
        self.update.encode_advance_density(encoder, &self.dispatch);
        self.step_control.encode_reduce(encoder, &self.dispatch);
        self.grid.encode_build(encoder, &self.dispatch);
        self.interact.encode_forces(encoder, &self.dispatch);
    }

    /// Phase 4a: integrate, walls, classify (on `particles[1]`; DFSPH did it in phase 3).
    pub fn encode_update_phase(&self, encoder: &mut wgpu::CommandEncoder) {
        if self.solver == PressureSolver::Wcsph {
            self.update.encode_integrate(encoder, &self.dispatch);
        }
    }

    /// Phase 4b: split `particles[1]` into `particles[0]`.
    pub fn encode_split_phase(&self, encoder: &mut wgpu::CommandEncoder) {
        self.split.encode(encoder, &self.dispatch);
    }

    /// Phase 5, once per frame: the surface list of `particles[0]` into `particles[1]`, which is
    /// dead until the next step's merge. Record it after the frame's last step (or with none: a new
    /// or paused simulation); the next step overwrites the list.
    pub fn encode_surface_phase(&self, encoder: &mut wgpu::CommandEncoder) {
        self.dispatch.encode(encoder);
        self.surface.encode(encoder, &self.dispatch);
    }

    /// The render buffer of the surface particles, `vec4(position, h)` each (in `particles[1]`);
    /// its length is [`GpuStepState::surface`]. Valid from [`GpuSimulation::encode_surface_phase`]
    /// to the next step.
    pub fn surface_list(&self) -> &wgpu::Buffer {
        &self.surface.list
    }

    /// Reads the surface list back (tests and tools only).
    pub fn read_surface_list(&self, ctx: &GpuContext) -> Vec<[f32; 4]> {
        let n = self.read_state(ctx).surface as usize;
        ctx.read_back(&self.surface.list, n)
    }

    /// Runs `steps` steps and then the surface list (one submission).
    pub fn step(&self, ctx: &GpuContext, steps: u32) {
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:step") });
        for _ in 0..steps {
            self.encode_step(&mut encoder);
        }
        self.encode_surface_phase(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
    }

    /// Keeps the last good state on the GPU from now on (`sim/checkpoint.rs`): every
    /// [`GpuSimulation::encode_checkpoint`] after a statistics reduction copies the particles and
    /// the step state when the statistics found no fault, and puts the copy back when they found
    /// one (a non-finite field or a particle faster than `max_speed`, m/s). Costs one particle
    /// buffer. The checkpoint starts as the present state. Does nothing when already enabled.
    pub fn enable_checkpoint(&mut self, ctx: &GpuContext, sph: &SphParams) -> Result<(), GpuSimError> {
        if self.checkpoint.is_some() {
            return Ok(());
        }
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:checkpoint") });
        let checkpoint = GpuCheckpoint::new(ctx, &mut encoder, &self.stats.buffer, &self.state, &self.particles[0], self.capacity, sph)?;
        ctx.queue.submit([encoder.finish()]);
        self.checkpoint = Some(checkpoint);
        Ok(())
    }

    /// Sets the checkpoint's speed limit (m/s) and whether its next passes put the saved state
    /// back whatever the statistics say (`restore`); nothing without a checkpoint.
    pub fn set_checkpoint_control(&mut self, ctx: &GpuContext, max_speed: f32, restore: bool) {
        if let Some(c) = &mut self.checkpoint {
            c.set_control(ctx, max_speed, restore);
        }
    }

    /// Records the checkpoint's passes (after [`GpuSimulation::encode_stats`], whose result
    /// decides between keeping and restoring); nothing without a checkpoint.
    pub fn encode_checkpoint(&self, encoder: &mut wgpu::CommandEncoder) {
        if let Some(c) = &self.checkpoint {
            c.encode(encoder);
        }
    }

    /// Bytes the checkpoint holds on the GPU (0 without one).
    pub fn checkpoint_bytes(&self) -> u64 {
        self.checkpoint.as_ref().map_or(0, |c| c.bytes())
    }

    /// Records the statistics reduction of the current state into [`GpuSimulation::stats_buffer`].
    pub fn encode_stats(&self, encoder: &mut wgpu::CommandEncoder) {
        self.dispatch.encode(encoder);
        self.stats.encode(encoder, &self.dispatch);
    }

    /// The buffer holding a `GpuFluidStats` after [`GpuSimulation::encode_stats`].
    pub fn stats_buffer(&self) -> &wgpu::Buffer {
        &self.stats.buffer
    }

    /// Computes and reads the statistics (blocking; tools and tests only).
    pub fn read_stats(&self, ctx: &GpuContext) -> GpuFluidStats {
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:stats") });
        self.encode_stats(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        ctx.read_back::<GpuFluidStats>(&self.stats.buffer, 1)[0]
    }

    /// Reads the step state back (blocking; tools and tests only).
    pub fn read_state(&self, ctx: &GpuContext) -> GpuStepState {
        ctx.read_back::<GpuStepState>(&self.state, 1)[0]
    }

    /// The mass each emitter has poured so far (kg; blocking readback of their state: tools and
    /// tests only), in the order given to [`GpuSimulation::set_emitters`].
    pub fn poured_mass(&self, ctx: &GpuContext) -> Vec<f64> {
        self.emitters.iter().map(|e| ctx.read_back::<u32>(&e.emit_state, 2)[1] as f64 * e.mass as f64).collect()
    }

    /// Reads the live particles of `particles[buffer]` back (blocking; tools and tests only).
    /// `particles[0]` holds particles between steps and up to the merge; `particles[1]` from the
    /// merge to the split (between them `particles[0]` holds the neighbour probes, and after the
    /// surface phase `particles[1]` holds the surface list).
    pub fn read_particles(&self, ctx: &GpuContext, buffer: usize) -> Vec<Particle> {
        let n = self.read_state(ctx).live as usize;
        let precision = ctx.precision();
        precision.unpack_particles(&ctx.read_back::<u8>(&self.particles[buffer], n * precision.particle_bytes() as usize))
    }

    /// The DFSPH passes (their fields and solver words, for tests and tools).
    pub fn dfsph(&self) -> &GpuDfsph {
        &self.dfsph
    }

    /// Reads the interaction results of the live particles back (tests only).
    pub fn read_interactions(&self, ctx: &GpuContext) -> Vec<Interaction> {
        let n = self.read_state(ctx).live as usize;
        let precision = ctx.precision();
        precision.unpack_interactions(&ctx.read_back::<u8>(&self.interactions, n * precision.interaction_bytes() as usize))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::SceneDescription;

    /// The buffers per particle of capacity under WCSPH, in both precisions: within the issue's
    /// aims (256 and 160 bytes) with the transient data in dead buffers (184 and 148 at a
    /// power-of-two capacity, whose neighbour table is exactly 4 buckets per particle).
    #[test]
    fn the_buffers_per_particle_stay_within_their_budget() {
        use super::super::precision::Precision;
        for (precision, budget) in [(Precision::Fp32, 188), (Precision::Fp16, 152)] {
            let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}")).with_precision(precision);
            let mut scene = SceneDescription::dam_break(Some(1000));
            scene.sph.solver = PressureSolver::Wcsph;
            let particles = scene.spawn_particles().unwrap();
            let capacity = 16_384u64;
            let before = ctx.bytes_allocated();
            let sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity as u32).unwrap();
            let per_particle = (ctx.bytes_allocated() - before) / capacity;
            println!("{precision:?}: {per_particle} bytes per particle of capacity");
            assert!(per_particle <= budget, "{precision:?}: {per_particle} bytes per particle, budget {budget}");
            // And it steps: the aliased buffers hold what each phase needs.
            sim.step(&ctx, 3);
            let state = sim.read_state(&ctx);
            assert_eq!(state.step, 3);
            assert!(state.surface > 0 && state.surface <= state.live, "{state:?}");
        }
    }

    #[test]
    fn a_large_h_ratio_is_reported_on_a_loop_limited_device() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let mut state = GpuStepState { step: 12, h_min: 0.002f32.to_bits(), h_max: 0.01f32.to_bits(), ..Default::default() };
        assert!((state.h_ratio() - 5.0).abs() < 1e-5, "{}", state.h_ratio());
        assert_eq!(state.loop_limit_warning(&ctx), None, "the default scenes' ratio");
        state.h_max = 0.02f32.to_bits();
        let warning = state.loop_limit_warning(&ctx);
        assert_eq!(warning.is_some(), ctx.adapter.name.starts_with("llvmpipe"), "{:?} on {}", warning, ctx.adapter);
        if let Some(w) = warning {
            assert!(w.contains("h_max / h_min = 10.0 at step 12") && w.contains("max_mass"), "{w}");
        }
        // Before the first reduction (zero words) the ratio is 1.
        assert_eq!(GpuStepState::default().h_ratio(), 1.0);
    }

    #[test]
    fn a_scene_too_large_for_the_device_is_refused_with_the_limit() {
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        let scene = SceneDescription::dam_break(Some(1000));
        let particles = scene.spawn_particles().unwrap();
        let limit = ctx.device.limits().max_storage_buffer_binding_size;
        let capacity = (limit / std::mem::size_of::<Particle>() as u64 + 1) as u32;
        let err = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity).err().expect("refused");
        assert!(matches!(err, GpuSimError::BufferTooLarge { what: "particle", .. }), "{err}");
        assert!(err.to_string().contains("max_storage_buffer_binding_size"), "{err}");
        let err = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 10).err().expect("refused");
        assert_eq!(err, GpuSimError::OverCapacity { particles: particles.len(), capacity: 10 });
    }
}
