//! Phases 3-4a under [`PressureSolver::Dfsph`](crate::params::PressureSolver) on the GPU: the
//! divergence-free solver (`shaders/dfsph.wgsl` gathers, `shaders/dfsph_control.wgsl` control),
//! the twin of [`crate::reference::dfsph`], pass for pass:
//!
//! ```text
//! gather                         summed density, alpha, viscosity, Eq 8 / delta, tolerated jump
//! begin(divergence), N x [rates, check, apply]
//! reduce_flow, choose_dt         the CFL step of the divergence-free velocities
//! begin(density), predict, apply (warm start), N x [rates, check, apply]
//! finish, report                 positions, walls, classification, h, warm start; counters
//! ```
//!
//! `N` is [`SphParams::solver_max_iterations`](crate::params::SphParams), or fewer where
//! [`GpuDfsph::set_recorded_iterations`] says so: the iterations are recorded, and the check
//! kernel zeroes the indirect arguments of the remaining passes once the mean error is within the
//! tolerance, so the GPU decides when to stop and nothing is read back. A solve that is still
//! unconverged at its last recorded iteration, below the cap, is counted as truncated
//! (`GpuStepState::truncated_solves`), apart from the solves that reach the cap. Each solve's
//! iterations share one compute pass (the same barriers, less recording).
//! The error is summed in fixed point ([`ERROR_SCALE`] per unit, a 64-bit sum in two words), so
//! the sum is exact and independent of the order the workgroups finish in; the CPU twin quantises
//! the same way.

use bytemuck::{Pod, Zeroable};

use super::context::GpuContext;
use super::dispatch::ParticleDispatch;
use super::error::GpuSimError;
use super::grid::GpuGrid;
use super::pipelines::Kernel;

pub use crate::reference::dfsph::ERROR_SCALE;

/// Mirror of the WGSL `DfsphField`: one particle's quantities during a DFSPH step (48 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuDfsphField {
    /// The solve's velocity (m/s).
    pub velocity: [f32; 3],
    /// Summed density (kg/m^3).
    pub density: f32,
    /// The factor `alpha` (see [`crate::reference::dfsph`]).
    pub alpha: f32,
    /// The running solve's stiffness.
    pub stiffness: f32,
    /// Its last increment.
    pub increment: f32,
    /// The tolerated density excess (kg/m^3).
    pub tolerated: f32,
    /// The colliders' density gradient `sum_c rho0 grad V_c` (kg/m^4; `docs/architecture.md`,
    /// "Colliders").
    pub solid_gradient: [f32; 3],
    /// Its flux with the solids' velocities, `sum_c g_c . v_c(x)` (kg/m^3/s).
    pub solid_flux: f32,
}

/// The solver's words (`SOLVER_*` in the generated prelude).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSolverState {
    /// The running error sum in fixed point, low word ...
    pub error_lo: u32,
    /// ... and high word.
    pub error_hi: u32,
    /// The divergence solve: iterations ...
    pub divergence_iterations: u32,
    /// ... last mean error (bits of f32) ...
    pub divergence_error: u32,
    /// ... and whether it converged (0 or 1).
    pub divergence_converged: u32,
    /// The constant-density solve: iterations ...
    pub density_iterations: u32,
    /// ... last mean error (bits of f32) ...
    pub density_error: u32,
    /// ... and whether it converged (0 or 1).
    pub density_converged: u32,
    /// Pair-list slots per particle ([`PAIR_LIST_SLOTS`], or 0 without lists).
    pub list_slots: u32,
    /// The running solve's Chebyshev weight for its next rates pass (bits of f32;
    /// `reference::dfsph::chebyshev_weight`): 1 from `dfsph_begin`, updated by `dfsph_check`.
    pub omega: u32,
    /// The running solve's relaxation for its next rates pass (bits of f32;
    /// `reference::dfsph::Safeguard`): `RELAXATION` from `dfsph_begin`, cut by `dfsph_check`
    /// where the iteration diverges.
    pub relaxation: u32,
    /// The safeguard's last two errors (bits of f32, the latest first) ...
    pub errors: [u32; 2],
    /// ... and the errors it watched since the start or its last cut.
    pub watched: u32,
}

/// Neighbours listed per particle by the gather for the solves' passes, which then walk the list
/// instead of the grid (a particle with more walks the grid: same neighbours, same order). 4
/// bytes a slot; the bulk has about 75 neighbours at `sigma = 1.3`, a wall particle its mirror
/// images too. Measured on the adaptive dam break (lavapipe): see docs/architecture.md.
pub const PAIR_LIST_SLOTS: u32 = 128;

/// The solver's words by WGSL name, from [`GpuSolverState`]'s field offsets.
pub fn solver_words() -> [(&'static str, u32); 9] {
    use std::mem::offset_of;
    let w = |offset: usize| (offset / 4) as u32;
    [
        ("SOLVER_ERROR_LO", w(offset_of!(GpuSolverState, error_lo))),
        ("SOLVER_ERROR_HI", w(offset_of!(GpuSolverState, error_hi))),
        ("SOLVER_DIVERGENCE", w(offset_of!(GpuSolverState, divergence_iterations))),
        ("SOLVER_DENSITY", w(offset_of!(GpuSolverState, density_iterations))),
        ("SOLVER_LIST_SLOTS", w(offset_of!(GpuSolverState, list_slots))),
        ("SOLVER_OMEGA", w(offset_of!(GpuSolverState, omega))),
        ("SOLVER_RELAXATION", w(offset_of!(GpuSolverState, relaxation))),
        ("SOLVER_ERRORS", w(offset_of!(GpuSolverState, errors))),
        ("SOLVER_WATCHED", w(offset_of!(GpuSolverState, watched))),
    ]
}

/// Fewest iterations per solve an adapted recording keeps ([`adapted_recording`]).
pub const MIN_RECORDED_ITERATIONS: u32 = 8;

/// The recording that follows `current` when the last step's solves took `iterations` (the larger
/// of the two solves): about twice that plus 4, at least [`MIN_RECORDED_ITERATIONS`], shrinking
/// by at most a quarter at a time; twice `current` after a truncation.
pub fn adapted_recording(current: u32, iterations: u32, truncated: bool) -> u32 {
    if truncated {
        return current.saturating_mul(2);
    }
    (2 * iterations + 4).max(current - current / 4).max(MIN_RECORDED_ITERATIONS)
}

/// A kernel with its bind group (auto-derived layouts belong to one pipeline each).
struct Bound {
    kernel: Kernel,
    group: wgpu::BindGroup,
}

impl Bound {
    fn new(ctx: &GpuContext, kernel: &Kernel, buffers: &[(&str, &wgpu::Buffer)]) -> Result<Self, GpuSimError> {
        Ok(Self { kernel: kernel.clone(), group: kernel.bind(ctx, 0, buffers)? })
    }

    fn pass(&self, encoder: &mut wgpu::CommandEncoder, label: &str, args: Option<&wgpu::Buffer>) {
        self.kernel.pass(encoder, label, &[&self.group], args);
    }

    fn dispatch(&self, pass: &mut wgpu::ComputePass<'_>, args: Option<&wgpu::Buffer>) {
        self.kernel.dispatch(pass, &[&self.group], args);
    }
}

/// The bind groups and buffers of the DFSPH passes (kernels: `SphPipelines::dfsph`).
pub struct GpuDfsph {
    gather: Bound,
    divergence_rates: Bound,
    divergence_apply: Bound,
    density_rates: Bound,
    density_apply: Bound,
    begin_divergence: Bound,
    begin_density: Bound,
    check_divergence: Bound,
    check_density: Bound,
    reduce_flow: Bound,
    choose_dt: Bound,
    predict: Bound,
    finish: Bound,
    report: Bound,
    leave: Bound,
    /// Per-particle fields (`GpuDfsphField`, same order as the particles of the step); one field
    /// while the steps are weakly compressible ([`GpuDfsph::is_active`]).
    pub fields: wgpu::Buffer,
    /// The solver's words (`GpuSolverState`).
    pub solver: wgpu::Buffer,
    /// Indirect arguments of the solves' passes (zeroed once converged).
    pub args: wgpu::Buffer,
    /// The iteration cap per solve (`SphParams::solver_max_iterations`).
    pub max_iterations: u32,
    /// Iterations recorded per solve, at most `max_iterations` (see
    /// [`GpuDfsph::set_recorded_iterations`]); atomic so that a shared simulation can be told.
    recorded: std::sync::atomic::AtomicU32,
    /// The gather's pair lists (`PAIR_LIST_SLOTS` per particle), or a stub without lists.
    pub pair_lists: wgpu::Buffer,
    list_slots: u32,
    active: bool,
}

impl GpuDfsph {
    /// The passes over `particles` (the step's buffer, updated in place) with the neighbour grid
    /// `grid` and the `colliders` (read, and their forces summed), for `capacity`
    /// particles; `resting` is the buffer a step starts and ends in (the solver switch works on
    /// it). With `list_slots` > 0 (the engine asks for
    /// [`PAIR_LIST_SLOTS`]), the gather lists up to that many neighbours per particle for the
    /// solves (4 bytes a slot); with 0, or when that buffer would exceed the device's binding
    /// limit, every pass walks the grid. Built not `active` (for weakly compressible steps), the
    /// fields and the pair lists are one-element stubs and the passes must not be recorded; a
    /// switch of solver builds the passes again (buffers and bind groups, no pipeline).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        adaptive: &wgpu::Buffer,
        state: &wgpu::Buffer,
        particles: &wgpu::Buffer,
        grid: &GpuGrid,
        interactions: &wgpu::Buffer,
        dispatch: &ParticleDispatch,
        resting: &wgpu::Buffer,
        colliders: &super::colliders::GpuColliders,
        capacity: u32,
        max_iterations: u32,
        list_slots: u32,
        active: bool,
    ) -> Result<Self, GpuSimError> {
        let pipes = ctx.pipelines()?;
        let list_slots = if active { list_slots } else { 0 };
        let list_bytes = capacity as u64 * list_slots as u64 * 4;
        let limit = ctx.device.limits().max_storage_buffer_binding_size;
        let list_slots = if list_bytes <= limit {
            list_slots
        } else {
            // Same neighbours in the same order, so the same steps; only slower.
            bevy::log::warn!(
                "sph: the DFSPH pair lists for {capacity} particles ({list_bytes} bytes) exceed the device's storage-binding limit ({limit} bytes); the solves walk the neighbour grid instead"
            );
            0
        };
        let pair_lists = ctx.storage("sph:buffer:dfsph-pair-lists", if list_slots > 0 { list_bytes } else { 16 }, wgpu::BufferUsages::empty());
        let field_count = if active { capacity as u64 } else { 1 };
        let fields = ctx.storage("sph:buffer:dfsph-fields", field_count * std::mem::size_of::<GpuDfsphField>() as u64, wgpu::BufferUsages::empty());
        let solver = ctx.storage_init("sph:buffer:dfsph-solver", &[GpuSolverState { list_slots, omega: 1.0f32.to_bits(), ..Default::default() }]);
        let args = ctx.storage("sph:buffer:dfsph-args", 12, wgpu::BufferUsages::INDIRECT);
        let buffers = [
            ("params", params),
            ("adaptive", adaptive),
            ("state", state),
            ("particles", particles),
            ("cell_offsets", &grid.sort.offsets),
            ("cell_sorted", &grid.sort.sorted),
            ("cell_probes", &grid.cell_probes),
            ("neighbour_levels", &grid.levels),
            ("interactions", interactions),
            ("fields", &fields),
            ("solver", &solver),
            ("particle_args", &dispatch.args),
            ("solver_args", &args),
            ("pair_lists", &pair_lists),
            ("colliders", &colliders.buffer),
            ("collider_forces", &colliders.forces),
        ];
        let k = &pipes.dfsph;
        let b = |kernel: &Kernel| Bound::new(ctx, kernel, &buffers);
        Ok(Self {
            gather: b(&k.gather)?,
            divergence_rates: b(&k.divergence_rates)?,
            divergence_apply: b(&k.divergence_apply)?,
            density_rates: b(&k.density_rates)?,
            density_apply: b(&k.density_apply)?,
            begin_divergence: b(&k.begin_divergence)?,
            begin_density: b(&k.begin_density)?,
            check_divergence: b(&k.check_divergence)?,
            check_density: b(&k.check_density)?,
            reduce_flow: b(&k.reduce_flow)?,
            choose_dt: b(&k.choose_dt)?,
            predict: b(&k.predict)?,
            finish: b(&k.finish)?,
            report: b(&k.report)?,
            leave: {
                let mut at_rest = buffers;
                at_rest[3] = ("particles", resting);
                Bound::new(ctx, &k.leave, &at_rest)?
            },
            fields,
            solver,
            args,
            max_iterations,
            recorded: std::sync::atomic::AtomicU32::new(u32::MAX),
            pair_lists,
            list_slots,
            active,
        })
    }

    /// Whether the buffers are sized for DFSPH steps (false: built for weakly compressible steps,
    /// with stub fields and no pair lists).
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Records phases 3-4a (after the reduction of `h` and the neighbour grid build).
    pub fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        let particles = Some(&dispatch.args);
        let solve = Some(&self.args);
        let iterations = self.recorded_iterations();
        self.gather.pass(encoder, "sph:pass:dfsph-gather", particles);
        // Each solve's iterations share one compute pass: the same dispatches and barriers as a
        // pass each, at a fraction of the recording cost (the bench reports the CPU time to
        // record a step).
        {
            // Divergence solve (cold start).
            let mut pass = super::profile::begin_pass(encoder, "sph:pass:dfsph-divergence-solve");
            self.begin_divergence.dispatch(&mut pass, None);
            for _ in 0..iterations {
                self.divergence_rates.dispatch(&mut pass, solve);
                self.check_divergence.dispatch(&mut pass, None);
                self.divergence_apply.dispatch(&mut pass, solve);
            }
        }
        self.reduce_flow.pass(encoder, "sph:pass:dfsph-reduce-flow", particles);
        self.choose_dt.pass(encoder, "sph:pass:dfsph-choose-dt", None);
        {
            // Constant-density solve, warm-started.
            let mut pass = super::profile::begin_pass(encoder, "sph:pass:dfsph-density-solve");
            self.begin_density.dispatch(&mut pass, None);
            self.predict.dispatch(&mut pass, particles);
            self.density_apply.dispatch(&mut pass, solve);
            for _ in 0..iterations {
                self.density_rates.dispatch(&mut pass, solve);
                self.check_density.dispatch(&mut pass, None);
                self.density_apply.dispatch(&mut pass, solve);
            }
        }
        self.finish.pass(encoder, "sph:pass:dfsph-finish", particles);
        self.report.pass(encoder, "sph:pass:dfsph-report", None);
    }

    /// Records the switch to the weakly compressible solver: surface densities lifted to `rho0`,
    /// warm starts cleared (the twin of `ReferenceSolver::set_params`).
    pub fn encode_leave(&self, encoder: &mut wgpu::CommandEncoder, dispatch: &ParticleDispatch) {
        self.leave.pass(encoder, "sph:pass:dfsph-leave", Some(&dispatch.args));
    }

    /// Records `iterations` iterations per solve from now on (clamped to [1, `max_iterations`];
    /// `u32::MAX`, the default, records the cap). Fewer recorded iterations cost less to record
    /// and to run (each is three dispatches, empty once converged, but still barriers); a solve
    /// that needs more stops at the last recorded one and is counted in
    /// `GpuStepState::truncated_solves`. The plugin records about twice what the solves took.
    pub fn set_recorded_iterations(&self, iterations: u32) {
        self.recorded.store(iterations.max(1), std::sync::atomic::Ordering::Relaxed);
    }

    /// Adapts the recording to the last step's solves (the plugin, at each readback): see
    /// [`adapted_recording`].
    pub fn adapt_recording(&self, iterations: u32, truncated: bool) {
        self.set_recorded_iterations(adapted_recording(self.recorded_iterations(), iterations, truncated));
    }

    /// Iterations recorded per solve (at most `max_iterations`).
    pub fn recorded_iterations(&self) -> u32 {
        self.recorded.load(std::sync::atomic::Ordering::Relaxed).min(self.max_iterations).max(1)
    }

    /// Pair-list slots per particle (0: every pass walks the grid).
    pub fn list_slots(&self) -> u32 {
        self.list_slots
    }

    /// Reads the solver's words back (tests and tools only).
    pub fn read_solver(&self, ctx: &GpuContext) -> GpuSolverState {
        ctx.read_back::<GpuSolverState>(&self.solver, 1)[0]
    }

    /// Reads the fields of the first `n` particles back (tests only).
    pub fn read_fields(&self, ctx: &GpuContext, n: usize) -> Vec<GpuDfsphField> {
        ctx.read_back(&self.fields, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{AdaptiveParams, PressureSolver, SphParams};
    use crate::reference::ReferenceSolver;
    use crate::scene::SceneDescription;
    use crate::sim::engine::GpuSimulation;

    fn context() -> GpuContext {
        GpuContext::new().unwrap_or_else(|e| panic!("{e}"))
    }

    fn dfsph(mut scene: SceneDescription) -> SceneDescription {
        scene.sph.solver = PressureSolver::Dfsph;
        scene
    }

    fn relative(a: f32, b: f32, scale: f32) -> f32 {
        (a - b).abs() / scale.max(1e-30)
    }

    /// Steps `cpu` and `gpu` (the same state) `steps` times, checking each step against the
    /// reference; returns the worst (position / h, velocity / v_max, stiffness) differences and the
    /// (divergence, density) iterations summed.
    fn track(ctx: &GpuContext, cpu: &mut ReferenceSolver, gpu: &GpuSimulation, steps: u32) -> ([f32; 3], (u32, u32)) {
        let mut worst = [0.0f32; 3];
        let mut iterations = (0u32, 0u32);
        for step in 1..=steps {
            let stats = cpu.step().unwrap();
            gpu.step(ctx, 1);
            let state = gpu.read_state(ctx);
            let solver = gpu.dfsph().read_solver(ctx);
            assert_eq!(state.live, stats.particles, "step {step}: particle count");
            assert_eq!((state.splits, state.merged), (stats.splits, stats.merges), "step {step}: splits, merges");
            assert!(relative(state.dt(), stats.dt, stats.dt) < 1e-4, "step {step}: dt {} vs {}", state.dt(), stats.dt);
            assert_eq!(
                (state.divergence_iterations, state.solver_iterations),
                (stats.divergence_iterations, stats.solver_iterations),
                "step {step}: iterations (divergence, density); errors GPU {} / CPU {}",
                state.density_error(),
                stats.density_error
            );
            assert!((state.density_error() - stats.density_error).abs() < 1e-5, "step {step}: error {} vs {}", state.density_error(), stats.density_error);
            assert_eq!(solver.density_converged, 1, "step {step}: {solver:?}");
            iterations.0 += state.divergence_iterations;
            iterations.1 += state.solver_iterations;
            let v_scale = stats.v_max.max(1e-3);
            for (k, (g, c)) in gpu.read_particles(ctx, 0).iter().zip(cpu.particles()).enumerate() {
                worst[0] = worst[0].max((g.position - c.position).length() / c.h);
                worst[1] = worst[1].max((g.velocity - c.velocity).length() / v_scale);
                worst[2] = worst[2].max((g.warm_start[0] - c.warm_start[0]).abs() / c.warm_start[0].abs().max(1.0));
                assert_eq!(g.flags, c.flags, "step {step}, particle {k}: flags; GPU {g:?}, CPU {c:?}");
                assert!(relative(g.density, c.density, c.density) < 1e-4, "step {step}, particle {k}: {g:?} vs {c:?}");
            }
        }
        (worst, iterations)
    }

    /// Whole DFSPH steps on the GPU against the reference, from the same start: the time step,
    /// both solves' iteration counts and errors, the adaptive counts and the particles; first from
    /// rest, then from a surge in motion (several iterations a step, warm starts in use).
    #[test]
    fn gpu_dfsph_steps_track_the_reference() {
        let ctx = context();
        let scene = dfsph(SceneDescription::dam_break(Some(2500)));
        let mut cpu = ReferenceSolver::new(&scene).unwrap();
        let gpu = GpuSimulation::new(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), cpu.particles(), 20_000).unwrap();
        let (worst, iterations) = track(&ctx, &mut cpu, &gpu, 10);
        println!("10 adaptive DFSPH steps from rest, GPU vs reference: worst position {:e} h, velocity {:e} of v_max, stiffness {:e}; {iterations:?} iterations", worst[0], worst[1], worst[2]);
        assert!(worst[0] < 1e-3 && worst[1] < 1e-3 && worst[2] < 1e-2);
        // The surge at 0.1 s; both start again from its particles (no previous step).
        while cpu.time() < 0.1 {
            cpu.step().unwrap();
        }
        let mut cpu = ReferenceSolver::from_particles(*cpu.domain(), cpu.sph().clone(), cpu.adaptive().clone(), cpu.particles().to_vec()).unwrap();
        let gpu = GpuSimulation::new(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), cpu.particles(), 20_000).unwrap();
        let (worst, iterations) = track(&ctx, &mut cpu, &gpu, 10);
        println!("10 adaptive DFSPH steps of the surge, GPU vs reference: worst position {:e} h, velocity {:e} of v_max, stiffness {:e}; {iterations:?} iterations", worst[0], worst[1], worst[2]);
        assert!(iterations.1 > 2 * 10, "the surge needs more than the fewest density iterations: {iterations:?}");
        assert!(worst[0] < 1e-3 && worst[1] < 1e-3 && worst[2] < 1e-2);
    }

    /// Accelerated solves (`SphParams::solver_acceleration`) on the GPU against the reference: the
    /// still tank with 4 ms steps, where the constant-density solve takes many iterations, so the
    /// Chebyshev weights act; the counts, both solves' iterations and the particles as without.
    #[test]
    fn gpu_accelerated_dfsph_steps_track_the_reference() {
        let ctx = context();
        let mut scene = dfsph(SceneDescription::hydrostatic(Some(2000)));
        scene.sph.time_step = 4e-3;
        scene.sph.solver_acceleration = 0.9;
        let mut cpu = ReferenceSolver::new(&scene).unwrap();
        let gpu = GpuSimulation::new(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), cpu.particles(), 16_000).unwrap();
        let (worst, iterations) = track(&ctx, &mut cpu, &gpu, 10);
        println!("10 accelerated DFSPH steps of the tank at 4 ms, GPU vs reference: worst position {:e} h, velocity {:e} of v_max, stiffness {:e}; {iterations:?} iterations", worst[0], worst[1], worst[2]);
        assert!(iterations.1 > 4 * 10, "the weights act only beyond the first iterations: {iterations:?}");
        assert!(worst[0] < 1e-3 && worst[1] < 1e-3 && worst[2] < 1e-2);
    }

    /// DFSPH steps with colliders on the GPU against the reference: a tank with a box through its
    /// floor and a half-submerged sphere given a velocity (the solid's flux in the rates), adaptive,
    /// from rest; then the dam break's surge meeting a box on the floor. Counts exact, the
    /// particles as close as without colliders, none inside a solid.
    #[test]
    fn gpu_dfsph_steps_with_colliders_track_the_reference() {
        use crate::collider::{ColliderShape, PosedCollider};
        use bevy::math::{Quat, Vec3};
        let ctx = context();
        let inside = |particles: &[crate::particle::Particle], colliders: &[PosedCollider]| {
            particles.iter().filter(|p| colliders.iter().any(|c| c.distance(p.position).0 < 0.0)).count()
        };
        let mut scene = SceneDescription::hydrostatic(Some(2000));
        scene.colliders.push(PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.03, 0.06, 0.04) }, Vec3::new(0.1, 0.0, 0.025)));
        let mut sphere = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.02 }, Vec3::new(0.16, 0.2, 0.025));
        sphere.linear_velocity = Vec3::new(0.0, -0.2, 0.0);
        sphere.angular_velocity = Vec3::new(0.0, 0.0, 3.0);
        scene.colliders.push(sphere);
        let mut tilted = PosedCollider::fixed(ColliderShape::Capsule { radius: 0.012, half_height: 0.03 }, Vec3::new(0.04, 0.1, 0.025));
        tilted.rotation = Quat::from_rotation_z(0.7);
        scene.colliders.push(tilted);
        // A mesh ramp against the right wall, through both side walls, its slope facing the box.
        let profile = [bevy::math::Vec2::new(-0.03, -0.01), bevy::math::Vec2::new(0.04, -0.01), bevy::math::Vec2::new(0.04, 0.05)];
        let ramp = crate::collider::ColliderMesh::new(crate::sdf::TriangleMesh::prism(&profile, 0.04), 0.005).unwrap();
        scene.colliders.push(PosedCollider::fixed(ColliderShape::Mesh(ramp), Vec3::new(0.165, 0.0, 0.025)));
        let mut cpu = ReferenceSolver::new(&scene).unwrap();
        let mut gpu = GpuSimulation::new(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), cpu.particles(), 16_000).unwrap();
        gpu.set_colliders(&ctx, cpu.colliders()).unwrap();
        let (worst, iterations) = track(&ctx, &mut cpu, &gpu, 10);
        let near = cpu.particles().iter().filter(|p| scene.colliders.iter().any(|c| c.distance(p.position).0 < 2.0 * p.h)).count();
        println!("10 DFSPH steps of a tank with four colliders (one a mesh), GPU vs reference: worst position {:e} h, velocity {:e} of v_max, stiffness {:e}; {iterations:?} iterations; {near} particles within 2h of a solid", worst[0], worst[1], worst[2]);
        assert!(near > 200, "the water must touch the solids: {near}");
        assert!(worst[0] < 1e-3 && worst[1] < 1e-3 && worst[2] < 1e-2);
        assert_eq!(inside(&gpu.read_particles(&ctx, 0), &scene.colliders), 0);
        compare_forces(&ctx, &cpu, &gpu);

        // The surge at a box on the floor, two column widths out.
        let mut scene = dfsph(SceneDescription::dam_break(Some(2500)));
        let a = SceneDescription::DAM_BREAK_A;
        scene.colliders.push(PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.25 * a, 0.5 * a, a) }, Vec3::new(2.25 * a, 0.0, 0.25 * a)));
        let mut cpu = ReferenceSolver::new(&scene).unwrap();
        while cpu.time() < 0.2 {
            cpu.step().unwrap();
        }
        let colliders = cpu.colliders().to_vec();
        let mut cpu = ReferenceSolver::from_particles(*cpu.domain(), cpu.sph().clone(), cpu.adaptive().clone(), cpu.particles().to_vec()).unwrap();
        cpu.set_colliders(colliders.clone()).unwrap();
        let mut gpu = GpuSimulation::new(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), cpu.particles(), 20_000).unwrap();
        gpu.set_colliders(&ctx, &colliders).unwrap();
        let (worst, iterations) = track(&ctx, &mut cpu, &gpu, 10);
        let near = cpu.particles().iter().filter(|p| colliders[0].distance(p.position).0 < 2.0 * p.h).count();
        println!("10 adaptive DFSPH steps of the surge at a box, GPU vs reference: worst position {:e} h, velocity {:e} of v_max, stiffness {:e}; {iterations:?} iterations; {near} particles within 2h of the box", worst[0], worst[1], worst[2]);
        assert!(near > 20, "the surge must reach the box: {near}");
        assert!(worst[0] < 1e-3 && worst[1] < 1e-3 && worst[2] < 1e-2);
        assert_eq!(inside(&gpu.read_particles(&ctx, 0), &colliders), 0);
        compare_forces(&ctx, &cpu, &gpu);

        // Accumulating (the plugin's mode): cleared once, three steps sum into the forces, the
        // reference's three last-step forces summed.
        gpu.set_collider_force_accumulation(&ctx, true);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu.clear_collider_forces(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let mut sum = vec![crate::collider::ColliderForce::default(); colliders.len()];
        for _ in 0..3 {
            cpu.step().unwrap();
            gpu.step(&ctx, 1);
            for (s, f) in sum.iter_mut().zip(cpu.collider_forces()) {
                (s.force, s.torque) = (s.force + f.force, s.torque + f.torque);
            }
        }
        let summed = gpu.read_collider_forces(&ctx);
        println!("3 steps accumulated: force {} N (CPU sum) / {} N (GPU), one step {} N", sum[0].force, summed[0].force, cpu.collider_forces()[0].force);
        assert!((sum[0].force - summed[0].force).length() < 2e-3 * sum[0].force.length().max(1e-3), "{} vs {}", sum[0].force, summed[0].force);
        assert!((summed[0].force - cpu.collider_forces()[0].force).length() > 0.5 * cpu.collider_forces()[0].force.length(), "three steps, not one");
    }

    /// The plugin's mode (`set_collider_extrapolation`): a paddle posed once, moving at 1 m/s
    /// and turning at 2 rad/s, swept through 30 steps of one submission by the GPU, steps as the
    /// same paddle posed before every step at [`PosedCollider::advanced`] by the time since
    /// (the runner's way, the age from the state's time words as `collider_age` takes it), and so
    /// does the plugin's way, posed at the start of each frame of 10 steps, or where it was a
    /// frame earlier with that time (`PoseExtrapolation::FromTime`); posed so without the
    /// extrapolation (the paddle stands through each frame, then jumps) it is far from them. Fixed
    /// sampling without the reorder, so the particles compare slot by slot.
    #[test]
    fn extrapolated_colliders_step_as_colliders_posed_before_every_step() {
        use crate::collider::{ColliderShape, PosedCollider};
        use bevy::math::Vec3;
        let ctx = context();
        let mut scene = dfsph(SceneDescription::dam_break(Some(2000)));
        scene.adaptive.enabled = false;
        scene.adaptive.reorder_fixed = false;
        let particles = scene.spawn_particles().unwrap();
        let h = particles[0].h;
        let mut paddle = PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.008, 0.15, 0.04) }, Vec3::new(0.03, 0.0, 0.025));
        paddle.linear_velocity = Vec3::new(1.0, 0.0, 0.0);
        paddle.angular_velocity = Vec3::new(0.0, 0.0, -2.0);
        let steps = 30;
        let new = || GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 4096).unwrap();
        let mut once = new();
        assert!(!once.collider_extrapolation(), "off by default");
        once.set_collider_extrapolation(&ctx, true);
        once.set_colliders(&ctx, std::slice::from_ref(&paddle)).unwrap();
        once.step(&ctx, steps);
        let mut each = new();
        let mut age = 0.0f32;
        for _ in 0..steps {
            let s = each.read_state(&ctx);
            // collider_age with the anchor at the first step's start (time 0).
            age = (f32::from_bits(s.time) - 0.0) - (f32::from_bits(s.time_compensation) - 0.0);
            each.set_colliders(&ctx, &[paddle.advanced(age)]).unwrap();
            each.step(&ctx, 1);
        }
        // The plugin's way: posed at each frame of 10 steps where it then is (anchored there).
        let mut framed = new();
        framed.set_collider_extrapolation(&ctx, true);
        for _ in 0..steps / 10 {
            let s = framed.read_state(&ctx);
            framed.set_colliders(&ctx, &[paddle.advanced(f32::from_bits(s.time) - f32::from_bits(s.time_compensation))]).unwrap();
            framed.step(&ctx, 10);
        }
        // Posed each frame where it was a frame earlier (a readback's time, as the plugin poses a
        // FluidColliderPath), at that time: the extrapolation covers the lag.
        let mut lagging = new();
        lagging.set_collider_extrapolation(&ctx, true);
        let mut previous = 0.0f64;
        for _ in 0..steps / 10 {
            let now = lagging.read_state(&ctx).time();
            lagging.set_colliders(&ctx, &[paddle.advanced(previous as f32)]).unwrap();
            lagging.set_collider_extrapolations(&ctx, &[crate::collider::PoseExtrapolation::FromTime], previous);
            lagging.step(&ctx, 10);
            previous = now;
        }
        // Before the extrapolation: posed each frame, still through its steps (a jump a frame);
        // and the same with the extrapolation on and the paddle held (PoseExtrapolation::Held).
        let (mut jumping, mut held) = (new(), new());
        held.set_collider_extrapolation(&ctx, true);
        for _ in 0..steps / 10 {
            for sim in [&mut jumping, &mut held] {
                let s = sim.read_state(&ctx);
                sim.set_colliders(&ctx, &[paddle.advanced(f32::from_bits(s.time) - f32::from_bits(s.time_compensation))]).unwrap();
                sim.set_collider_extrapolations(&ctx, &[crate::collider::PoseExtrapolation::Held], s.time());
                sim.step(&ctx, 10);
            }
        }
        assert_eq!(held.read_particles(&ctx, 0), jumping.read_particles(&ctx, 0), "a held collider is not moved");
        let (a, b, c) = (once.read_particles(&ctx, 0), each.read_particles(&ctx, 0), jumping.read_particles(&ctx, 0));
        let (d, e) = (framed.read_particles(&ctx, 0), lagging.read_particles(&ctx, 0));
        assert_eq!((a.len(), b.len(), d.len(), e.len()), (particles.len(), particles.len(), particles.len(), particles.len()));
        let worst = |x: &[crate::particle::Particle], y: &[crate::particle::Particle]| x.iter().zip(y).map(|(p, q)| (p.position - q.position).length() / h).fold(0.0f32, f32::max);
        let (same, jumps, frames, lags) = (worst(&a, &b), worst(&c, &b), worst(&d, &b), worst(&e, &b));
        let (fa, fb) = (once.read_collider_forces(&ctx)[0], each.read_collider_forces(&ctx)[0]);
        println!(
            "paddle posed once and extrapolated vs posed every step ({steps} steps, last age {age:.4} s, moved {:.4} m): worst position {same:e} h; posed each frame of 10 steps: {frames:e} h, where it was a frame before and at that time: {lags:e} h, and without the extrapolation: {jumps:e} h; last step's force {} / {} N",
            age * 1.0,
            fa.force,
            fb.force
        );
        assert!(age * paddle.linear_velocity.x > 0.5 * h, "the paddle must move a good part of h: {age} s");
        assert!(same < 1e-3, "extrapolated on the GPU vs posed on the host: {same} h");
        assert!(frames < 1e-3, "re-anchored each frame vs posed on the host: {frames} h");
        assert!(lags < 1e-3, "posed a frame late at its time vs posed on the host: {lags} h");
        assert!(jumps > 100.0 * same.max(frames).max(lags).max(1e-5), "without the extrapolation the paddle stands through a frame: {jumps} h");
        assert!((fa.force - fb.force).length() < 2e-3 * fb.force.length().max(1e-2), "forces {} vs {}", fa.force, fb.force);
        assert!(fb.force.x < 0.0, "the water resists the paddle: {}", fb.force);
    }

    /// The last step's force and torque on each collider, GPU (fixed-point sums) against the
    /// reference.
    fn compare_forces(ctx: &GpuContext, cpu: &ReferenceSolver, gpu: &GpuSimulation) {
        let (c, g) = (cpu.collider_forces(), gpu.read_collider_forces(ctx));
        assert_eq!(c.len(), g.len());
        for (k, (c, g)) in c.iter().zip(&g).enumerate() {
            println!("collider {k}: force {} N (CPU) / {} N (GPU), torque {} / {} N m", c.force, g.force, c.torque, g.torque);
            // The GPU rounds each particle's share to 1 / FORCE_SCALE (~1e-6 N): a force of a few
            // touching particles is compared to 20 of those quanta.
            let scale = c.force.length().max(1e-2);
            assert!((c.force - g.force).length() < 2e-3 * scale, "collider {k}: force {} vs {}", c.force, g.force);
            assert!((c.torque - g.torque).length() < 2e-3 * scale * 0.1, "collider {k}: torque {} vs {}", c.torque, g.torque);
            assert!(c.force.length() > 0.0, "collider {k}: the water pushes it");
        }
    }

    /// Colliders are refused under the weakly compressible solver, when degenerate or too many (the
    /// previous set kept); a switch to WCSPH while colliders are set keeps the steps DFSPH.
    #[test]
    fn colliders_are_refused_on_the_gpu_with_the_reason() {
        use crate::collider::{ColliderShape, PosedCollider};
        use bevy::math::Vec3;
        let ctx = context();
        let scene = SceneDescription::hydrostatic(Some(500));
        let particles = scene.spawn_particles().unwrap();
        let wcsph = SphParams { solver: PressureSolver::Wcsph, ..scene.sph.clone() };
        let ball = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.02 }, Vec3::new(0.1, 0.1, 0.025));
        let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &wcsph, &scene.adaptive, &particles, 4096).unwrap();
        assert_eq!(gpu.set_colliders(&ctx, std::slice::from_ref(&ball)), Err(GpuSimError::CollidersNeedDfsph));
        let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 4096).unwrap();
        gpu.set_colliders(&ctx, std::slice::from_ref(&ball)).unwrap();
        let flat = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.0 }, Vec3::ZERO);
        let err = gpu.set_colliders(&ctx, &[ball.clone(), flat]).unwrap_err();
        assert!(matches!(err, GpuSimError::Collider { index: 1, .. }), "{err}");
        assert!(err.to_string().starts_with("collider 1: "), "{err}");
        let many = vec![ball.clone(); super::super::colliders::MAX_COLLIDERS + 1];
        assert!(matches!(gpu.set_colliders(&ctx, &many), Err(GpuSimError::TooManyColliders { .. })));
        assert_eq!(gpu.colliders(), &[ball], "a refused set keeps the previous colliders");
        gpu.set_params(&ctx, &scene.domain, &wcsph, &scene.adaptive);
        assert_eq!(gpu.solver(), PressureSolver::Dfsph, "the steps stay DFSPH while colliders are set");
        gpu.set_colliders(&ctx, &[]).unwrap();
        gpu.set_params(&ctx, &scene.domain, &wcsph, &scene.adaptive);
        assert_eq!(gpu.solver(), PressureSolver::Wcsph);
    }

    /// The solves' passes give the same steps walking the gather's pair lists, the grid, or a mix
    /// (too few slots: the fuller neighbourhoods walk the grid).
    #[test]
    fn pair_lists_and_grid_walks_give_the_same_steps() {
        let ctx = context();
        let mut cpu = ReferenceSolver::new(&dfsph(SceneDescription::dam_break(Some(2000)))).unwrap();
        while cpu.time() < 0.08 {
            cpu.step().unwrap();
        }
        let run = |slots: u32| {
            let mut gpu = GpuSimulation::new(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), cpu.particles(), 16_000).unwrap();
            gpu.rebuild_dfsph(&ctx, cpu.sph().solver_max_iterations, slots).unwrap();
            assert_eq!(gpu.dfsph().list_slots(), slots);
            gpu.step(&ctx, 8);
            let inter = gpu.read_interactions(&ctx);
            let overflowing = inter.iter().filter(|i| i.neighbours > slots).count();
            (gpu.read_particles(&ctx, 0), gpu.read_state(&ctx), overflowing, inter.len())
        };
        let (listed, listed_state, listed_over, n) = run(PAIR_LIST_SLOTS);
        let (walked, walked_state, _, _) = run(0);
        let (mixed, mixed_state, mixed_over, _) = run(60);
        println!("pair lists: {listed_over} of {n} particles over {PAIR_LIST_SLOTS} slots, {mixed_over} over 60");
        assert!(mixed_over > 0 && mixed_over < n, "the mixed run must take both paths: {mixed_over} of {n}");
        for (state, what) in [(&walked_state, "walked"), (&mixed_state, "mixed")] {
            assert_eq!((state.live, state.solver_iterations, state.divergence_iterations), (listed_state.live, listed_state.solver_iterations, listed_state.divergence_iterations), "{what}");
        }
        for other in [&walked, &mixed] {
            for (a, b) in listed.iter().zip(other.iter()) {
                assert!((a.position - b.position).length() < 1e-6 * a.h && (a.velocity - b.velocity).length() < 1e-5, "{a:?} vs {b:?}");
            }
        }
    }

    /// A solve cut off by the iteration cap is counted and stays finite; switching to the weakly
    /// compressible solver lifts the summed surface densities to rho0 and clears the warm starts.
    #[test]
    fn a_capped_solve_is_counted_and_a_switch_leaves_a_state_wcsph_reads() {
        let ctx = context();
        let mut scene = dfsph(SceneDescription::dam_break(Some(1000)));
        scene.sph.solver_max_iterations = 1;
        scene.sph.solver_tolerance = 1e-7;
        let particles = scene.spawn_particles().unwrap();
        let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 4096).unwrap();
        assert!(gpu.dispatches_per_step(&ctx) < 80, "one iteration per solve records few passes");
        gpu.step(&ctx, 5);
        let state = gpu.read_state(&ctx);
        assert_eq!(state.solver_iterations, 1, "{state:?}");
        assert!(state.unconverged_solves >= 5, "five density solves hit the cap: {state:?}");
        assert_eq!(state.truncated_solves, 0, "at the cap a solve is unconverged, not truncated: {state:?}");
        assert!(gpu.read_particles(&ctx, 0).iter().all(|p| p.is_finite()));
        let rho0 = scene.sph.rest_density;
        assert!(gpu.read_particles(&ctx, 0).iter().any(|p| p.density < rho0), "summed surface densities are below rho0");
        let wcsph = SphParams { solver: PressureSolver::Wcsph, ..scene.sph.clone() };
        assert_eq!(gpu.dfsph().list_slots(), PAIR_LIST_SLOTS, "DFSPH walks pair lists");
        gpu.set_params(&ctx, &scene.domain, &wcsph, &AdaptiveParams { ..scene.adaptive.clone() });
        assert_eq!(gpu.dfsph().list_slots(), 0, "the pair lists are freed under WCSPH");
        assert!(!gpu.dfsph().is_active() && gpu.dfsph().fields.size() == std::mem::size_of::<GpuDfsphField>() as u64, "and the fields");
        let after = gpu.read_particles(&ctx, 0);
        assert!(after.iter().all(|p| p.density >= rho0 && p.warm_start == [0.0; 2]), "the switch leaves no deficit and no warm start");
        let before = gpu.read_state(&ctx).step;
        gpu.step(&ctx, 3);
        let state = gpu.read_state(&ctx);
        assert_eq!(state.step, before + 3);
        assert!(gpu.read_particles(&ctx, 0).iter().all(|p| p.is_finite() && p.warm_start == [0.0; 2]));
        // And back: the lists are allocated again and the solves run.
        gpu.set_params(&ctx, &scene.domain, &scene.sph, &scene.adaptive);
        assert_eq!(gpu.dfsph().list_slots(), PAIR_LIST_SLOTS, "the pair lists are allocated again");
        assert!(gpu.dfsph().is_active() && gpu.dfsph().fields.size() == 4096 * std::mem::size_of::<GpuDfsphField>() as u64, "and the fields");
        gpu.step(&ctx, 2);
        let state = gpu.read_state(&ctx);
        assert_eq!((state.step, state.solver_iterations), (before + 5, 1), "{state:?}");
        assert!(gpu.read_particles(&ctx, 0).iter().all(|p| p.is_finite()));
    }

    /// Recording fewer iterations than the cap changes nothing while the solves converge within
    /// them; a recording too short is counted as truncated (not as unconverged) and stays finite.
    #[test]
    fn a_shorter_recording_is_exact_or_counted_as_truncated() {
        let ctx = context();
        let scene = dfsph(SceneDescription::dam_break(Some(1000)));
        let particles = scene.spawn_particles().unwrap();
        let run = |recorded: Option<u32>| {
            let gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 4096).unwrap();
            if let Some(k) = recorded {
                gpu.dfsph().set_recorded_iterations(k);
            }
            let dispatches = gpu.dispatches_per_step(&ctx);
            gpu.step(&ctx, 12);
            (gpu.read_particles(&ctx, 0), gpu.read_state(&ctx), dispatches)
        };
        let (full, full_state, full_dispatches) = run(None);
        let (short, short_state, short_dispatches) = run(Some(24));
        let (cut, cut_state, _) = run(Some(1));
        println!(
            "recording: {full_dispatches} dispatches per step at the cap of {}, {short_dispatches} at 24; iterations {} / {}",
            scene.sph.solver_max_iterations, full_state.solver_iterations, full_state.divergence_iterations
        );
        assert!(short_dispatches + 6 * (scene.sph.solver_max_iterations as u64 - 24) <= full_dispatches, "{short_dispatches} vs {full_dispatches}");
        assert_eq!((full_state.truncated_solves, short_state.truncated_solves), (0, 0), "{full_state:?} / {short_state:?}");
        assert_eq!(full.len(), short.len());
        for (a, b) in full.iter().zip(&short) {
            assert_eq!((a.position, a.velocity, a.density, a.warm_start), (b.position, b.velocity, b.density, b.warm_start), "a recording of 24 changed the step");
        }
        // One recorded iteration: the density solve needs at least two, so every step truncates.
        assert_eq!(cut_state.truncated_solves, 12, "{cut_state:?}");
        assert_eq!(cut_state.unconverged_solves, 0, "{cut_state:?}");
        assert!(cut.iter().all(|p| p.is_finite()));
    }
}
