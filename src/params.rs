//! Tuning knobs as documented ECS resources, and their validation (in `params/validation.rs`:
//! the errors, warnings and checks).
//!
//! Every field states its unit, its role in the paper (equation number) and its default. Each
//! resource has a `validate` method returning a typed [`ParamError`] that names the field, the value
//! and the allowed range; an invalid change must be refused (the previous value kept) and logged.

use std::fmt;

use bevy::prelude::*;
use serde::{Deserialize, Serialize};

use crate::kernel;

mod validation;

pub use validation::{Allowed, ParamError, ParamErrorKind, ParamWarning};

/// Physical parameters of the SPH model (paper section 3) and of its pressure solver: the
/// divergence-free solver (the default) or the paper's weakly compressible Tait model.
#[derive(Resource, Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource, Default, Debug)]
#[serde(default)]
pub struct SphParams {
    /// Rest density `rho0` of Eq 5, in kg/m^3, in (0, 1e5]. Default: 1000 (water).
    pub rest_density: f32,
    /// Numerical speed of sound `c_s`, in m/s; sets the solver's **stiffness**, the Tait constant
    /// `B = rho0 c_s^2 / gamma` of Eq 5 (in Pa; [`SphParams::stiffness`], settable as such with
    /// [`SphParams::set_stiffness`], `--set stiffness=B` and the panel). About ten times the
    /// fastest flow speed keeps density variations near 1%. Larger is stiffer but needs smaller
    /// time steps (CFL). In (0, 1e4]. Default: 20 (stiffness 57,143 Pa for water).
    pub speed_of_sound: f32,
    /// Tait exponent `gamma` of Eq 5 (dimensionless). Default: 7 (the paper's value).
    pub gamma: f32,
    /// `sigma` of Eq 3, `h = sigma (m / rho)^(1/3)` (dimensionless); about 1.3 gives ~70 neighbours
    /// within the `2h` support. Default: 1.3.
    pub sigma: f32,
    /// Monaghan artificial viscosity `alpha` in `Pi_ab` of Eq 2 (dimensionless). Damps noise and
    /// shocks; too large makes the fluid syrupy. Default: 0.05.
    pub viscosity: f32,
    /// Gravitational acceleration `g`, in m/s^2. Default: (0, -9.81, 0).
    pub gravity: Vec3,
    /// Largest time step, in s, in (0, 1]. Each step uses `min(time_step, CFL bound)` (see
    /// `courant`); under DFSPH this bound is what limits a slow or resting fluid. Default: 0.001.
    pub time_step: f32,
    /// Courant number `C` of the CFL bound `dt <= C h_min / (c_s + v_max)` (dimensionless, in
    /// (0, 1]); DFSPH has no speed of sound and uses `dt <= C h_min / v_max` (with the force bound
    /// `0.25 sqrt(h_min / a_max)`, `a_max` the largest `|a + g|` of the non-pressure accelerations,
    /// at least `|g|`). Default: 0.4.
    pub courant: f32,
    /// Fraction of the normal velocity kept (reversed) when a particle hits a domain wall, in [0, 1].
    /// Default: 0 (inelastic; the wall's mirror particles do the pushing).
    pub wall_restitution: f32,
    /// Fraction of the tangential velocity removed when a particle hits a domain wall, in [0, 1].
    /// Default: 0 (free slip).
    pub wall_friction: f32,
    /// The pressure solver (see [`PressureSolver`]): the paper's weakly compressible Tait model,
    /// or the divergence-free solver (DFSPH) for steps some ten times larger. Default:
    /// [`PressureSolver::Dfsph`]: at the same accuracy (the still tank, the Martin & Moyce front,
    /// mass through split and merge) it moves the water 6-7x faster in simulated seconds per wall
    /// second on the GPU path and 10-15x on the CPU reference over the first steps (5-7x over 0.3 s;
    /// the README's figures).
    pub solver: PressureSolver,
    /// DFSPH: the constant-density solve iterates until the mean density error
    /// `mean(max(rho* - rho0, 0)) / rho0` is below this (dimensionless), in (0, 0.1]. Default:
    /// 0.001 (0.1%).
    pub solver_tolerance: f32,
    /// DFSPH: the divergence solve iterates until the mean compression rate times the time step,
    /// `mean(max(d rho / dt, 0)) dt / rho0`, is below this (dimensionless), in (0, 0.1]. Default:
    /// 0.001.
    pub divergence_tolerance: f32,
    /// DFSPH: the most iterations of each solve, in [1, 10000]; a solve that reaches it without
    /// converging is counted (`FluidStats::unconverged_solves`) and warned about, never turned into
    /// a blow-up. Default: 100.
    pub solver_max_iterations: u32,
    /// DFSPH: Chebyshev acceleration of both solves' relaxed Jacobi iterations (Wang 2015, as for
    /// position-based dynamics): the estimated spectral radius `rho` of the iteration
    /// (dimensionless), in [0, 0.99]; each iteration's increment is extrapolated by the weights
    /// `omega_1 = 1`, `omega_2 = 2 / (2 - rho^2)`, `omega_n = 4 / (4 - rho^2 omega_(n-1))` (the
    /// semi-iterative method; they fall towards `2 / (1 + sqrt(1 - rho^2))`). 0 turns it off:
    /// plain relaxed Jacobi (bit for bit in the CPU reference, to round-off on the GPU).
    ///
    /// It pays where the solves take many iterations, that is with a larger `time_step`. On the
    /// still `hydrostatic` tank (3,456 particles, adaptive, 1 s) 0.9 cut the constant-density
    /// iterations from 19.5 to 8.1 a step at `time_step = 0.002` and from 40.9 to 17.7 at 0.004,
    /// equally still (kinetic energy at most 3.2e-5 and 4.4e-5 J after 0.3 s), for 1.8-1.9x the
    /// real-time factor of the default 1 ms steps on the CPU reference (1 s) and 1.6-1.9x on the
    /// GPU path (lavapipe, 0.6 s), where larger steps alone gain 1.1-1.3x (their iterations grow
    /// faster than the step). At 1 ms (2-5 iterations) it gained 9% and left the tank 2.7x the
    /// kinetic energy, so it is off by default; above 0.95 the weights overshoot (0.98 at 2 ms:
    /// 5.9x the kinetic energy). A flow bound by the CFL condition, such as the dam break's surge,
    /// gains little. Default: 0.
    pub solver_acceleration: f32,
    /// The speed above which the simulation counts as diverged, in m/s, in (0, 1e6]: a particle
    /// faster than this (or any non-finite value) is a **runaway**, never a flow. The CPU
    /// reference then refuses the step and keeps the state before it
    /// ([`SolverError::Runaway`](crate::reference::SolverError)); the GPU path finds it in the
    /// statistics reduction ([`FluidStats::fault`](crate::stats::FluidStats::fault)): the runner
    /// stops with an error, the plugin stops stepping and puts back its last good state. Water
    /// falling 50 m reaches 31 m/s; a solver that blows up passes 10^3 m/s within a step or two.
    /// Raise it for scenes faster than that. Default: 50.
    pub max_speed: f32,
}

/// Which pressure solver a simulation uses ([`SphParams::solver`]).
///
/// - `Wcsph`: the paper's weakly compressible SPH: density by the continuity equation (Eq 4),
///   pressure from the Tait equation (Eq 5) with the stiffness `B = rho0 c_s^2 / gamma`; the time
///   step is bound by the speed of sound (`courant h_min / (c_s + v_max)`), about 0.1 ms at 5 mm.
/// - `Dfsph`: divergence-free SPH (Bender & Koschier 2015/2017): density by summation, a
///   divergence solve and a constant-density solve, both warm-started, iterated to
///   `solver_tolerance` / `divergence_tolerance`; the time step follows the flow
///   (`courant h_min / v_max`, under `time_step`). Runs on the GPU (`sim::dfsph`, the plugin,
///   `--backend gpu`) and in the CPU reference (`reference::dfsph`, `--backend cpu`).
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[reflect(Default, Debug)]
pub enum PressureSolver {
    /// Weakly compressible SPH with the Tait equation (the paper's model).
    Wcsph,
    /// Divergence-free SPH (the default).
    #[default]
    Dfsph,
}

impl PressureSolver {
    /// The name used on the command line and in scene files (`wcsph`, `dfsph`).
    pub fn name(self) -> &'static str {
        match self {
            PressureSolver::Wcsph => "wcsph",
            PressureSolver::Dfsph => "dfsph",
        }
    }
}

impl fmt::Display for PressureSolver {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for PressureSolver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "wcsph" => Ok(PressureSolver::Wcsph),
            "dfsph" => Ok(PressureSolver::Dfsph),
            other => Err(format!("the pressure solver must be wcsph or dfsph, got '{other}'")),
        }
    }
}

impl SphParams {
    /// The Tait constant `B` of Eq 5, in Pa.
    pub fn tait_b(&self) -> f32 {
        kernel::tait_b(self.rest_density, self.speed_of_sound, self.gamma)
    }

    /// The weakly compressible solver's stiffness: the Tait constant `B = rho0 c_s^2 / gamma` of
    /// Eq 5, in Pa (the same as [`SphParams::tait_b`]).
    pub fn stiffness(&self) -> f32 {
        self.tait_b()
    }

    /// Sets the stiffness `B` (Pa) through the speed of sound, `c_s = sqrt(gamma B / rho0)`, with
    /// the current `rest_density` and `gamma`. A non-positive or non-finite `B` gives a speed of
    /// sound that [`SphParams::validate`] refuses (naming `speed_of_sound`).
    pub fn set_stiffness(&mut self, stiffness: f32) {
        self.speed_of_sound = if stiffness > 0.0 { (self.gamma * stiffness / self.rest_density).sqrt() } else { f32::NAN };
    }

    /// The CFL bound at rest for smoothing length `h_min` (m): `courant h_min / c_s`, in s.
    pub fn cfl_bound(&self, h_min: f32) -> f32 {
        kernel::cfl_time_step(self.courant, h_min, self.speed_of_sound, 0.0, 0.0)
    }
}

impl Default for SphParams {
    fn default() -> Self {
        Self {
            rest_density: 1000.0,
            speed_of_sound: 20.0,
            gamma: 7.0,
            sigma: 1.3,
            viscosity: 0.05,
            gravity: Vec3::new(0.0, -9.81, 0.0),
            time_step: 1.0e-3,
            courant: 0.4,
            wall_restitution: 0.0,
            wall_friction: 0.0,
            solver: PressureSolver::Dfsph,
            solver_tolerance: 1.0e-3,
            divergence_tolerance: 1.0e-3,
            solver_max_iterations: 100,
            solver_acceleration: 0.0,
            max_speed: 50.0,
        }
    }
}

/// Parameters of adaptive sampling (paper sections 4 and 5.2): when particles split and merge.
#[derive(Resource, Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource, Default, Debug)]
#[serde(default)]
pub struct AdaptiveParams {
    /// Split and merge particles. Off is the paper's fixed-sampling mode (Table 2). Default: true.
    pub enabled: bool,
    /// A particle is *surface* when `|x_p - chi_p| > surface_threshold * h_p` (Eq 8; dimensionless,
    /// in units of `h`). Default: 0.4.
    pub surface_threshold: f32,
    /// A non-surface particle is *inner* (merge candidate) when `|x_p - chi_p| < inner_threshold * h_p`
    /// (dimensionless, in units of `h`; must be below `surface_threshold`). Default: 0.1.
    pub inner_threshold: f32,
    /// The delta criterion of section 4.1: a particle is surface when `sum m_c,i / m_p < delta`
    /// (dimensionless; catches splashes whose neighbours sit symmetrically). A full neighbourhood
    /// sums to about 70. Default: 15.
    pub delta: f32,
    /// Split distance `alpha` of section 4.1: children sit at the corners of a tetrahedron of radius
    /// `alpha h_p` (dimensionless). Larger allows a smaller `epsilon_m` (Eq 9). Default: 0.4.
    pub split_distance: f32,
    /// `epsilon_m`: surface particles heavier than this split (kg). `None` uses the bound of Eq 9,
    /// `rho0 (sqrt(9/8) s / (alpha sigma))^3`; a value below that bound is rejected. Default: None.
    pub epsilon_m: Option<f32>,
    /// Particles at or above this mass no longer merge on the even voxels (kg). `None` uses
    /// `64 epsilon_m` (a particle four times as wide as the smallest split child). Default: None.
    pub max_mass: Option<f32>,
    /// Weigh neighbours by the mass correction of Eq 6-7 in the neighbourhood measures that
    /// classify particles (the mass centre of Eq 8 and the delta sum): a neighbour larger than the
    /// particle counts with the share of it that falls into the particle's neighbourhood, an equal
    /// or smaller one fully (the case of the paper's Fig. 1). Default: true.
    pub mass_correction: bool,
    /// Also apply the Eq 6-7 pair factor in the continuity (Eq 4) and momentum (Eq 2) equations, as
    /// a literal reading of the paper does. Off by default: any pair factor below 1 between
    /// particles of different sizes breaks the discrete identity `sum_b V_b grad W_ab = 0`, so a
    /// uniform pressure pushes at every interface between sizes and a resting tank churns with a
    /// speed of order `sqrt(P / rho0)` (measured on the `hydrostatic` scene: RMS speed 0.028 m/s
    /// against 0.005 m/s without it after 0.3 s, and 23x the merges). Default: false.
    pub mass_correction_in_dynamics: bool,
    /// Inner particles closer than `merge_wall_clearance * h` to a wall of the domain do not merge
    /// (dimensionless, in units of `h`; 0 lets them merge up to the wall, as in the paper). A merge
    /// next to a mirror wall takes a particle *and its mirror image* out of the wall layer at once,
    /// so the merged particle is pushed into the hole towards the wall: measured on the resting
    /// `hydrostatic` tank, 20-40 m/s^2 right after a merge within `0.4 h` of the floor or a side wall
    /// against 0.3-3 m/s^2 for a merge in the bulk, and single particles then move at 0.04-0.07 m/s.
    /// The default, `2^(1/3)` (1.26), is the smoothing length of the particle that two equal ones
    /// merge into, so a merged particle never interacts with its own mirror image; the layer along
    /// the walls keeps its resolution (as adaptive SPH codes usually refine near boundaries).
    /// Default: 1.26.
    pub merge_wall_clearance: f32,
    /// Most particles the simulation holds; splits that would exceed it are suppressed and counted.
    /// Default: 1,048,576.
    pub particle_capacity: u32,
    /// With adaptivity off, still bin the particles into the bucket grid each step and store them
    /// in its order (bucket, voxel, index), as the merge pass does in adaptive mode, where this
    /// order comes free: neighbours then lie close in memory for every later pass, whatever order
    /// the particles were spawned or emitted in. Nothing merges. Off keeps every particle at its
    /// index for the whole run (what a comparison of two runs particle by particle needs, since
    /// round-off can put a particle into a neighbouring voxel in one run and not in the other).
    /// No effect with adaptivity on. Default: true.
    pub reorder_fixed: bool,
}

/// Default of [`AdaptiveParams::merge_wall_clearance`]: `2^(1/3)`, the `h` ratio of a two-particle merge.
pub const MERGE_WALL_CLEARANCE: f32 = 1.259_921;

impl Default for AdaptiveParams {
    fn default() -> Self {
        Self {
            enabled: true,
            surface_threshold: 0.4,
            inner_threshold: 0.1,
            delta: 15.0,
            split_distance: 0.4,
            epsilon_m: None,
            max_mass: None,
            mass_correction: true,
            mass_correction_in_dynamics: false,
            merge_wall_clearance: MERGE_WALL_CLEARANCE,
            particle_capacity: 1 << 20,
            reorder_fixed: true,
        }
    }
}

impl AdaptiveParams {
    /// The Eq 9 lower bound on `epsilon_m` for a bucket cell size `s` (m), in kg.
    pub fn split_mass_bound(&self, sph: &SphParams, cell_size: f32) -> f32 {
        kernel::split_mass_bound(sph.rest_density, cell_size, self.split_distance, sph.sigma)
    }

    /// The `epsilon_m` in effect (kg): the configured value, or the Eq 9 bound.
    pub fn split_mass(&self, sph: &SphParams, cell_size: f32) -> f32 {
        self.epsilon_m.unwrap_or_else(|| self.split_mass_bound(sph, cell_size))
    }

    /// The merge cap in effect (kg): the configured value, or `64 epsilon_m`.
    pub fn merge_mass_cap(&self, sph: &SphParams, cell_size: f32) -> f32 {
        self.max_mass.unwrap_or_else(|| 64.0 * self.split_mass(sph, cell_size))
    }
}

/// Parameters of the metaball surface (paper section 6), used by the ray-casting material.
#[derive(Resource, Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource, Default, Debug)]
#[serde(default)]
pub struct MetaballParams {
    /// `c1`: metaball support radius `r_s = c1 h` (section 6.1; dimensionless). Larger values blend
    /// neighbouring metaballs into a smoother surface (at 1.0 a regular lattice shows as bumps)
    /// and make the water a little fuller: a lone metaball's surface lies at `c2 c1 h`. Larger
    /// cells and more metaballs per pixel make it slower. Default: 1.6.
    pub c1: f32,
    /// `c2`: the iso-value is `C = f(c2)`, so the surface of a lone metaball lies at `c2 r_s`
    /// (Eq 11; in (0, 1)). Default: 0.85 (the paper's value).
    pub c2: f32,
    /// `c3 = f(c2) / f(1)` fixes the width `sigma_m` (Eq 12; > 1). Default: 10 (the paper's value).
    pub c3: f32,
    /// `c4 = |f'(c2)|` fixes the height `H` (Eq 13; > 0): a steeper field makes bisection converge
    /// on a sharper surface. Default: 1.0.
    pub c4: f32,
    /// Bisection iterations when solving Eq 14. Default: 10.
    pub bisection_iterations: u32,
    /// March steps of `Delta` from `t_low` when no inner sphere `S'_p` is hit (section 6.2). Default: 4.
    pub march_steps: u32,
    /// March step `Delta`, in units of the smallest support radius on the ray. Default: 0.25.
    pub march_step: f32,
    /// Colour of the water body (linear RGB). Default: (0.02, 0.25, 0.45).
    pub water_color: Vec3,
    /// Absorption coefficients per colour channel, in 1/m (Beer-Lambert through the thickness).
    /// Default: (40, 14, 7): a few centimetres tint the water, tens of centimetres make it deep
    /// blue.
    pub absorption: Vec3,
    /// Sky colour reflected by the Fresnel term (linear RGB). Default: (0.55, 0.7, 0.9).
    pub sky_color: Vec3,
    /// Reflectance at normal incidence `F0` of Schlick's Fresnel term, in [0, 1]. Default: 0.02.
    pub fresnel_f0: f32,
    /// Blinn-Phong exponent of the specular highlight from the scene light. Default: 64.
    pub shininess: f32,
    /// Also draw the particles touching a wall of the domain (within `h` of it). The simulation
    /// mirrors particles across the walls, so water against a wall is never classified surface;
    /// without these the water's face against a transparent tank wall would be missing. Turn off
    /// when the domain walls are drawn opaque anyway. Default: true.
    pub draw_wall_contact: bool,
    /// Debug view (paper Fig. 9): draw every particle as a small sphere instead of the surface,
    /// surface particles red, inner green, the rest grey; particles made by a split are lighter,
    /// merged ones darker. Default: false.
    pub debug_view: bool,
    /// Radius of the debug-view spheres over the particle's `h` (dimensionless). Default: 0.25 (gaps
    /// between the spheres let the inner particles show).
    pub debug_radius: f32,
}

impl Default for MetaballParams {
    fn default() -> Self {
        Self {
            c1: 1.6,
            c2: 0.85,
            c3: 10.0,
            c4: 1.0,
            bisection_iterations: 10,
            march_steps: 4,
            march_step: 0.25,
            water_color: Vec3::new(0.02, 0.25, 0.45),
            absorption: Vec3::new(40.0, 14.0, 7.0),
            sky_color: Vec3::new(0.55, 0.7, 0.9),
            fresnel_f0: 0.02,
            shininess: 64.0,
            draw_wall_contact: true,
            debug_view: false,
            debug_radius: 0.25,
        }
    }
}

impl MetaballParams {
    /// `sigma_m` of Eq 12.
    pub fn sigma(&self) -> f32 {
        kernel::metaball_sigma(self.c2, self.c3)
    }

    /// `H` of Eq 13.
    pub fn height(&self) -> f32 {
        kernel::metaball_height(self.c2, self.c4, self.sigma())
    }

    /// The iso-value `C = f(c2)` of Eq 11.
    pub fn iso_value(&self) -> f32 {
        kernel::metaball_iso(self.c2, self.height(), self.sigma())
    }
}
