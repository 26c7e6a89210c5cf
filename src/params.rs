//! Tuning knobs as documented ECS resources, and their validation.
//!
//! Every field states its unit, its role in the paper (equation number) and its default. Each
//! resource has a `validate` method returning a typed [`ParamError`] that names the field, the value
//! and the allowed range; an invalid change must be refused (the previous value kept) and logged.

use std::fmt;

use bevy::prelude::*;
use serde::{Deserialize, Serialize};

use crate::kernel;

/// Physical parameters of the weakly compressible SPH model (paper section 3).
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
    /// `0.25 sqrt(h_min / |g|)`). Default: 0.4.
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
    /// second on the GPU path and 10-15x on the CPU reference (the README's figures).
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

/// An allowed interval for a parameter, printed as `(0, inf)`, `[0, 1]`, ...
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Allowed {
    /// Lower end.
    pub min: f64,
    /// Whether `min` itself is allowed.
    pub min_inclusive: bool,
    /// Upper end (may be infinite).
    pub max: f64,
    /// Whether `max` itself is allowed.
    pub max_inclusive: bool,
}

impl Allowed {
    /// `(0, inf)`.
    pub const POSITIVE: Allowed = Allowed { min: 0.0, min_inclusive: false, max: f64::INFINITY, max_inclusive: false };
    /// `[0, 1]`.
    pub const UNIT: Allowed = Allowed { min: 0.0, min_inclusive: true, max: 1.0, max_inclusive: true };
    /// `(0, 1]`.
    pub const UNIT_OPEN_LOW: Allowed = Allowed { min: 0.0, min_inclusive: false, max: 1.0, max_inclusive: true };
    /// `(0, 1)`.
    pub const UNIT_OPEN: Allowed = Allowed { min: 0.0, min_inclusive: false, max: 1.0, max_inclusive: false };

    /// Interval `[min, max]`.
    pub const fn closed(min: f64, max: f64) -> Self {
        Allowed { min, min_inclusive: true, max, max_inclusive: true }
    }

    /// Interval `(min, inf)`.
    pub const fn above(min: f64) -> Self {
        Allowed { min, min_inclusive: false, max: f64::INFINITY, max_inclusive: false }
    }

    /// Whether `v` lies in the interval.
    pub fn contains(&self, v: f64) -> bool {
        let lo = if self.min_inclusive { v >= self.min } else { v > self.min };
        let hi = if self.max_inclusive { v <= self.max } else { v < self.max };
        lo && hi
    }
}

impl fmt::Display for Allowed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.min_inclusive { '[' } else { '(' };
        let close = if self.max_inclusive { ']' } else { ')' };
        if self.max.is_infinite() {
            write!(f, "{open}{}, inf)", self.min)
        } else {
            write!(f, "{open}{}, {}{close}", self.min, self.max)
        }
    }
}

/// Why a parameter value was rejected.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamErrorKind {
    /// NaN or infinite.
    NotFinite,
    /// Outside the allowed interval.
    OutOfRange(Allowed),
    /// `epsilon_m` below the Eq 9 bound for the bucket cell size.
    BelowSplitBound {
        /// The Eq 9 bound, in kg.
        bound: f32,
    },
    /// Contradicts another field (e.g. inner threshold >= surface threshold).
    Contradicts {
        /// The other field.
        other: &'static str,
        /// Its value.
        other_value: f64,
        /// The rule that is broken.
        rule: &'static str,
    },
}

/// A rejected parameter: which resource and field, the value, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    /// The resource type, e.g. `"SphParams"`.
    pub resource: &'static str,
    /// The field name, e.g. `"speed_of_sound"`.
    pub field: &'static str,
    /// The offending value.
    pub value: f64,
    /// Why it was rejected.
    pub kind: ParamErrorKind,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{} = {}: ", self.resource, self.field, Typed(self.value))?;
        match &self.kind {
            ParamErrorKind::NotFinite => write!(f, "must be a finite number"),
            ParamErrorKind::OutOfRange(allowed) => write!(f, "must lie in {allowed}"),
            ParamErrorKind::BelowSplitBound { bound } => write!(
                f,
                "is below the Eq 9 bound {bound:.4e} kg for this bucket cell size (children of a split would share a voxel)"
            ),
            ParamErrorKind::Contradicts { other, other_value, rule } => {
                write!(f, "contradicts {other} = {} ({rule})", Typed(*other_value))
            }
        }
    }
}

impl std::error::Error for ParamError {}

/// A value as the user typed it: an `f64` that holds an `f32` prints as that `f32` (`0.9`, not
/// `0.8999999761581421`).
struct Typed(f64);

impl fmt::Display for Typed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let single = self.0 as f32;
        if single as f64 == self.0 { write!(f, "{single}") } else { write!(f, "{}", self.0) }
    }
}

/// A parameter combination that is allowed but probably not what the user wants.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamWarning {
    /// `time_step` exceeds the CFL bound; steps will be limited to the bound.
    TimeStepAboveCfl {
        /// The configured largest step, in s.
        time_step: f32,
        /// The CFL bound `courant h_min / c_s` at rest, in s.
        bound: f32,
        /// The smallest smoothing length the bound was computed for, in m.
        h_min: f32,
    },
    /// The adaptive scheme cycles: many splits and merges that cancel out (found at run time by
    /// [`AdaptivityMonitor`](crate::stats::AdaptivityMonitor)).
    AdaptiveOscillation {
        /// Splits in the window.
        splits: u64,
        /// Particles removed by merging in the window.
        merges: u64,
        /// Steps in the window.
        steps: u64,
        /// Particles at the end of the window.
        particles: u32,
        /// `AdaptiveParams::surface_threshold` in effect.
        surface_threshold: f32,
        /// `AdaptiveParams::inner_threshold` in effect.
        inner_threshold: f32,
    },
}

impl fmt::Display for ParamWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamWarning::AdaptiveOscillation { splits, merges, steps, particles, surface_threshold, inner_threshold } => write!(
                f,
                "adaptive sampling oscillates: {splits} splits and {merges} merges in the last {steps} steps with {particles} particles, \
                 while the count hardly changes (the same regions split and merge again); widen the gap between \
                 AdaptiveParams.surface_threshold = {surface_threshold} and AdaptiveParams.inner_threshold = {inner_threshold}, \
                 or raise AdaptiveParams.max_mass above AdaptiveParams.epsilon_m"
            ),
            ParamWarning::TimeStepAboveCfl { time_step, bound, h_min } => write!(
                f,
                "SphParams.time_step = {time_step} s is above the CFL bound {bound:.3e} s (h_min = {h_min:.3e} m); each step is limited to the bound"
            ),
        }
    }
}

struct Check {
    resource: &'static str,
}

impl Check {
    fn range(&self, field: &'static str, value: f32, allowed: Allowed) -> Result<(), ParamError> {
        let v = value as f64;
        if !value.is_finite() {
            return Err(ParamError { resource: self.resource, field, value: v, kind: ParamErrorKind::NotFinite });
        }
        if !allowed.contains(v) {
            return Err(ParamError { resource: self.resource, field, value: v, kind: ParamErrorKind::OutOfRange(allowed) });
        }
        Ok(())
    }

    fn finite_vec(&self, field: &'static str, value: Vec3) -> Result<(), ParamError> {
        for c in value.to_array() {
            if !c.is_finite() {
                return Err(ParamError { resource: self.resource, field, value: c as f64, kind: ParamErrorKind::NotFinite });
            }
        }
        Ok(())
    }

    fn vec_range(&self, field: &'static str, value: Vec3, allowed: Allowed) -> Result<(), ParamError> {
        for c in value.to_array() {
            self.range(field, c, allowed)?;
        }
        Ok(())
    }
}

impl SphParams {
    /// Checks every field; the first problem is returned.
    pub fn validate(&self) -> Result<(), ParamError> {
        let c = Check { resource: "SphParams" };
        let open_closed = |max: f64| Allowed { min: 0.0, min_inclusive: false, max, max_inclusive: true };
        c.range("rest_density", self.rest_density, open_closed(1.0e5))?;
        c.range("speed_of_sound", self.speed_of_sound, open_closed(1.0e4))?;
        c.range("gamma", self.gamma, Allowed::closed(1.0, 15.0))?;
        c.range("sigma", self.sigma, Allowed::closed(0.5, 3.0))?;
        c.range("viscosity", self.viscosity, Allowed::closed(0.0, 10.0))?;
        c.finite_vec("gravity", self.gravity)?;
        c.range("time_step", self.time_step, open_closed(1.0))?;
        c.range("courant", self.courant, Allowed::UNIT_OPEN_LOW)?;
        c.range("wall_restitution", self.wall_restitution, Allowed::UNIT)?;
        c.range("wall_friction", self.wall_friction, Allowed::UNIT)?;
        c.range("solver_tolerance", self.solver_tolerance, open_closed(0.1))?;
        c.range("divergence_tolerance", self.divergence_tolerance, open_closed(0.1))?;
        c.range("solver_max_iterations", self.solver_max_iterations as f32, Allowed::closed(1.0, 10_000.0))?;
        Ok(())
    }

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

    /// A warning when `time_step` exceeds the CFL bound for the smallest smoothing length `h_min`
    /// (the acoustic bound of the weakly compressible solver; DFSPH has none).
    pub fn time_step_warning(&self, h_min: f32) -> Option<ParamWarning> {
        if self.solver == PressureSolver::Dfsph {
            return None;
        }
        let bound = self.cfl_bound(h_min);
        (self.time_step > bound).then_some(ParamWarning::TimeStepAboveCfl { time_step: self.time_step, bound, h_min })
    }
}

impl AdaptiveParams {
    /// Checks every field against the SPH parameters and the bucket cell size `s` (m).
    pub fn validate(&self, sph: &SphParams, cell_size: f32) -> Result<(), ParamError> {
        let c = Check { resource: "AdaptiveParams" };
        c.range("surface_threshold", self.surface_threshold, Allowed::closed(0.0, 2.0))?;
        c.range("inner_threshold", self.inner_threshold, Allowed::closed(0.0, 2.0))?;
        if self.inner_threshold >= self.surface_threshold {
            return Err(ParamError {
                resource: c.resource,
                field: "inner_threshold",
                value: self.inner_threshold as f64,
                kind: ParamErrorKind::Contradicts {
                    other: "surface_threshold",
                    other_value: self.surface_threshold as f64,
                    rule: "inner_threshold must be below surface_threshold",
                },
            });
        }
        c.range("delta", self.delta, Allowed::closed(0.0, 1000.0))?;
        c.range("split_distance", self.split_distance, Allowed { min: 0.0, min_inclusive: false, max: 2.0, max_inclusive: true })?;
        c.range("merge_wall_clearance", self.merge_wall_clearance, Allowed::closed(0.0, 10.0))?;
        if self.particle_capacity == 0 {
            return Err(ParamError {
                resource: c.resource,
                field: "particle_capacity",
                value: self.particle_capacity as f64,
                kind: ParamErrorKind::OutOfRange(Allowed::closed(1.0, u32::MAX as f64)),
            });
        }
        let bound = self.split_mass_bound(sph, cell_size);
        if let Some(eps) = self.epsilon_m {
            c.range("epsilon_m", eps, Allowed::POSITIVE)?;
            // Compare with a relative tolerance so that the bound itself, round-tripped through
            // text, is accepted.
            if eps < bound * (1.0 - 1e-5) {
                return Err(ParamError {
                    resource: c.resource,
                    field: "epsilon_m",
                    value: eps as f64,
                    kind: ParamErrorKind::BelowSplitBound { bound },
                });
            }
        }
        if let Some(max_mass) = self.max_mass {
            c.range("max_mass", max_mass, Allowed::POSITIVE)?;
            let eps = self.split_mass(sph, cell_size);
            if max_mass <= eps {
                return Err(ParamError {
                    resource: c.resource,
                    field: "max_mass",
                    value: max_mass as f64,
                    kind: ParamErrorKind::Contradicts {
                        other: "epsilon_m",
                        other_value: eps as f64,
                        rule: "max_mass must exceed epsilon_m, or merged particles would split again at once",
                    },
                });
            }
        }
        Ok(())
    }
}

impl MetaballParams {
    /// Checks every field; the first problem is returned.
    pub fn validate(&self) -> Result<(), ParamError> {
        let c = Check { resource: "MetaballParams" };
        c.range("c1", self.c1, Allowed::closed(0.05, 10.0))?;
        c.range("c2", self.c2, Allowed::UNIT_OPEN)?;
        c.range("c3", self.c3, Allowed::above(1.0))?;
        c.range("c4", self.c4, Allowed::POSITIVE)?;
        c.range("bisection_iterations", self.bisection_iterations as f32, Allowed::closed(1.0, 64.0))?;
        c.range("march_steps", self.march_steps as f32, Allowed::closed(0.0, 64.0))?;
        c.range("march_step", self.march_step, Allowed::POSITIVE)?;
        c.vec_range("water_color", self.water_color, Allowed::UNIT)?;
        c.vec_range("absorption", self.absorption, Allowed::closed(0.0, 1.0e4))?;
        c.vec_range("sky_color", self.sky_color, Allowed::closed(0.0, 100.0))?;
        c.range("fresnel_f0", self.fresnel_f0, Allowed::UNIT)?;
        c.range("shininess", self.shininess, Allowed::closed(1.0, 10_000.0))?;
        c.range("debug_radius", self.debug_radius, Allowed::closed(0.05, 2.0))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_field(r: Result<(), ParamError>) -> &'static str {
        r.expect_err("expected a validation error").field
    }

    #[test]
    fn defaults_are_valid() {
        let sph = SphParams::default();
        sph.validate().unwrap();
        AdaptiveParams::default().validate(&sph, 0.002).unwrap();
        MetaballParams::default().validate().unwrap();
    }

    /// A field name and a change that makes it invalid.
    type Case = (&'static str, Box<dyn Fn(&mut SphParams)>);

    #[test]
    fn sph_rejects_nan_infinite_and_non_positive() {
        let cases: Vec<Case> = vec![
            ("rest_density", Box::new(|p| p.rest_density = f32::NAN)),
            ("rest_density", Box::new(|p| p.rest_density = 0.0)),
            ("speed_of_sound", Box::new(|p| p.speed_of_sound = -3.0)),
            ("speed_of_sound", Box::new(|p| p.speed_of_sound = f32::INFINITY)),
            ("speed_of_sound", Box::new(|p| p.speed_of_sound = 1e20)),
            ("time_step", Box::new(|p| p.time_step = 5.0)),
            ("gamma", Box::new(|p| p.gamma = 0.5)),
            ("sigma", Box::new(|p| p.sigma = 0.0)),
            ("viscosity", Box::new(|p| p.viscosity = -0.1)),
            ("gravity", Box::new(|p| p.gravity.y = f32::NAN)),
            ("time_step", Box::new(|p| p.time_step = 0.0)),
            ("time_step", Box::new(|p| p.time_step = f32::NEG_INFINITY)),
            ("courant", Box::new(|p| p.courant = 1.5)),
            ("courant", Box::new(|p| p.courant = 0.0)),
            ("wall_restitution", Box::new(|p| p.wall_restitution = 2.0)),
            ("wall_friction", Box::new(|p| p.wall_friction = -1.0)),
            ("solver_tolerance", Box::new(|p| p.solver_tolerance = f32::NAN)),
            ("solver_tolerance", Box::new(|p| p.solver_tolerance = 0.0)),
            ("divergence_tolerance", Box::new(|p| p.divergence_tolerance = -1e-3)),
            ("solver_max_iterations", Box::new(|p| p.solver_max_iterations = 0)),
        ];
        for (field, mutate) in cases {
            let mut p = SphParams::default();
            mutate(&mut p);
            assert_eq!(err_field(p.validate()), field);
        }
    }

    #[test]
    fn error_message_names_field_value_and_range() {
        let p = SphParams { speed_of_sound: -3.0, ..default() };
        let msg = p.validate().unwrap_err().to_string();
        assert_eq!(msg, "SphParams.speed_of_sound = -3: must lie in (0, 10000]");
        let p = SphParams { gamma: f32::NAN, ..default() };
        assert!(p.validate().unwrap_err().to_string().contains("finite"));
        // Values print as typed, not as the f64 nearest to the f32.
        let a = AdaptiveParams { inner_threshold: 0.9, surface_threshold: 0.7, ..default() };
        let msg = a.validate(&SphParams::default(), 0.002).unwrap_err().to_string();
        assert!(msg.starts_with("AdaptiveParams.inner_threshold = 0.9: contradicts surface_threshold = 0.7 "), "{msg}");
    }

    #[test]
    fn adaptive_rejects_contradictory_thresholds() {
        let sph = SphParams::default();
        let a = AdaptiveParams { inner_threshold: 0.5, surface_threshold: 0.4, ..default() };
        let e = a.validate(&sph, 0.002).unwrap_err();
        assert_eq!(e.field, "inner_threshold");
        assert!(matches!(e.kind, ParamErrorKind::Contradicts { other: "surface_threshold", .. }));
        let a = AdaptiveParams { inner_threshold: 0.4, surface_threshold: 0.4, ..default() };
        assert_eq!(err_field(a.validate(&sph, 0.002)), "inner_threshold");
    }

    #[test]
    fn adaptive_rejects_epsilon_below_eq9() {
        let sph = SphParams::default();
        let a = AdaptiveParams::default();
        let bound = a.split_mass_bound(&sph, 0.002);
        let below = AdaptiveParams { epsilon_m: Some(bound * 0.5), ..default() };
        let e = below.validate(&sph, 0.002).unwrap_err();
        assert_eq!(e.field, "epsilon_m");
        assert_eq!(e.kind, ParamErrorKind::BelowSplitBound { bound });
        assert!(e.to_string().contains("Eq 9"));
        AdaptiveParams { epsilon_m: Some(bound), ..default() }.validate(&sph, 0.002).unwrap();
        AdaptiveParams { epsilon_m: Some(bound * 3.0), ..default() }.validate(&sph, 0.002).unwrap();
        assert_eq!(a.split_mass(&sph, 0.002), bound);
    }

    #[test]
    fn adaptive_rejects_bad_values() {
        let sph = SphParams::default();
        let cases: Vec<(&str, AdaptiveParams)> = vec![
            ("surface_threshold", AdaptiveParams { surface_threshold: f32::NAN, ..default() }),
            ("inner_threshold", AdaptiveParams { inner_threshold: -0.1, ..default() }),
            ("delta", AdaptiveParams { delta: f32::INFINITY, ..default() }),
            ("split_distance", AdaptiveParams { split_distance: 0.0, ..default() }),
            ("particle_capacity", AdaptiveParams { particle_capacity: 0, ..default() }),
            ("epsilon_m", AdaptiveParams { epsilon_m: Some(-1.0), ..default() }),
            ("max_mass", AdaptiveParams { max_mass: Some(f32::NAN), ..default() }),
            ("max_mass", AdaptiveParams { max_mass: Some(1e-12), ..default() }),
            ("merge_wall_clearance", AdaptiveParams { merge_wall_clearance: -0.5, ..default() }),
            ("merge_wall_clearance", AdaptiveParams { merge_wall_clearance: f32::NAN, ..default() }),
        ];
        for (field, a) in cases {
            assert_eq!(err_field(a.validate(&sph, 0.002)), field, "{a:?}");
        }
    }

    #[test]
    fn metaball_rejects_bad_values() {
        let cases: Vec<(&str, MetaballParams)> = vec![
            ("c1", MetaballParams { c1: 0.0, ..default() }),
            ("c2", MetaballParams { c2: 1.0, ..default() }),
            ("c3", MetaballParams { c3: 1.0, ..default() }),
            ("c4", MetaballParams { c4: f32::NAN, ..default() }),
            ("bisection_iterations", MetaballParams { bisection_iterations: 0, ..default() }),
            ("water_color", MetaballParams { water_color: Vec3::new(0.0, 2.0, 0.0), ..default() }),
            ("fresnel_f0", MetaballParams { fresnel_f0: -0.5, ..default() }),
        ];
        for (field, m) in cases {
            assert_eq!(err_field(m.validate()), field, "{m:?}");
        }
    }

    #[test]
    fn time_step_warning_names_the_bound() {
        // The weakly compressible solver's acoustic bound; DFSPH has none.
        assert!(SphParams { time_step: 1e-3, ..default() }.time_step_warning(0.005).is_none(), "the default DFSPH has no acoustic bound");
        let sph = SphParams { time_step: 1e-3, solver: PressureSolver::Wcsph, ..default() };
        let w = sph.time_step_warning(0.005).expect("1 ms is above the bound for h = 5 mm");
        let ParamWarning::TimeStepAboveCfl { bound, .. } = w.clone() else { panic!("{w:?}") };
        assert!((bound - 0.4 * 0.005 / 20.0).abs() < 1e-9);
        assert!(w.to_string().contains("CFL bound"));
        assert!(SphParams { time_step: 1e-5, solver: PressureSolver::Wcsph, ..default() }.time_step_warning(0.005).is_none());
    }

    #[test]
    fn metaball_derived_values() {
        let m = MetaballParams::default();
        assert!((m.iso_value() - kernel::metaball(m.c2, m.height(), m.sigma())).abs() < 1e-7);
        assert!(m.iso_value() > kernel::metaball(1.0, m.height(), m.sigma()));
    }
}
