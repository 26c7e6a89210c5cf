//! Validation of the parameter resources: the typed [`ParamError`] that names the field, the value
//! and the [`Allowed`] range, and the [`ParamWarning`]s of values that are legal but unwise.

use std::fmt;

use super::*;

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
    /// A choice (an enum field) that the current state does not allow; shown by its name
    /// (`ParamError::value` is not used).
    ChoiceRefused {
        /// The choice as it is written, e.g. `"Wcsph"`.
        choice: &'static str,
        /// Why it is refused.
        reason: &'static str,
    },
}

/// A rejected parameter: which resource and field, the value, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamError {
    /// The resource type, e.g. `"SphParams"`.
    pub resource: &'static str,
    /// The field name, e.g. `"speed_of_sound"`.
    pub field: &'static str,
    /// The offending value (numeric fields; see [`ParamErrorKind::ChoiceRefused`] for choices).
    pub value: f64,
    /// Why it was rejected.
    pub kind: ParamErrorKind,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let typed = Typed(self.value);
        let value: &dyn fmt::Display = match &self.kind {
            ParamErrorKind::ChoiceRefused { choice, .. } => choice,
            _ => &typed,
        };
        write!(f, "{}.{} = {value}: ", self.resource, self.field)?;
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
            ParamErrorKind::ChoiceRefused { reason, .. } => write!(f, "{reason}"),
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
        c.range("solver_acceleration", self.solver_acceleration, Allowed::closed(0.0, 0.99))?;
        c.range("max_speed", self.max_speed, open_closed(1.0e6))?;
        Ok(())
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
            ("max_speed", Box::new(|p| p.max_speed = 0.0)),
            ("max_speed", Box::new(|p| p.max_speed = f32::NAN)),
            ("solver_acceleration", Box::new(|p| p.solver_acceleration = 1.0)),
            ("solver_acceleration", Box::new(|p| p.solver_acceleration = f32::NAN)),
            ("solver_max_iterations", Box::new(|p| p.solver_max_iterations = 0)),
        ];
        for (field, mutate) in cases {
            let mut p = SphParams::default();
            mutate(&mut p);
            assert_eq!(err_field(p.validate()), field);
        }
    }

    #[test]
    fn a_refused_choice_is_named_not_numbered() {
        let e = ParamError {
            resource: "SphParams",
            field: "solver",
            value: 0.0,
            kind: ParamErrorKind::ChoiceRefused { choice: "Wcsph", reason: "refused while FluidColliders exist" },
        };
        assert_eq!(e.to_string(), "SphParams.solver = Wcsph: refused while FluidColliders exist");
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
