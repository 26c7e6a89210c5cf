//! The logic of the parameter panel, without any UI: which fields it shows (with unit and widget),
//! a draft of the three parameter resources that is validated before anything is applied, the
//! statistics history its plots draw (the paper's Fig. 8), and scene presets. The egui panel
//! (`SphEguiPlugin`, feature `egui`) draws this; tests exercise it without a window.

use std::collections::VecDeque;
use std::path::Path;

use bevy::prelude::*;
use bevy::reflect::structs::Struct;
use bevy::reflect::PartialReflect;

use crate::params::{AdaptiveParams, MetaballParams, ParamError, SphParams};
use crate::scene::{SceneDescription, SceneError};
use crate::stats::FluidStats;

/// Which resource a field belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    /// [`SphParams`].
    Sph,
    /// [`AdaptiveParams`].
    Adaptive,
    /// [`MetaballParams`].
    Metaball,
}

impl Group {
    /// The resource's name.
    pub fn name(self) -> &'static str {
        match self {
            Group::Sph => "SphParams",
            Group::Adaptive => "AdaptiveParams",
            Group::Metaball => "MetaballParams",
        }
    }
}

/// How a field is edited.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Widget {
    /// A slider over `[min, max]`, logarithmic when `log`.
    Slider {
        /// Lower end.
        min: f64,
        /// Upper end.
        max: f64,
        /// Logarithmic scale.
        log: bool,
    },
    /// A drag value (unbounded fields) with this speed per pixel.
    Drag(f64),
    /// A check box.
    Toggle,
    /// Three drag values.
    Vector(f64),
    /// A colour picker (linear RGB).
    Color,
    /// `Option<f32>`: "automatic" or a drag value.
    Optional(f64),
    /// The pressure solver ([`crate::params::PressureSolver`]): a choice of its variants.
    Solver,
}

/// One field of the panel.
#[derive(Clone, Copy, Debug)]
pub struct FieldSpec {
    /// Its resource.
    pub group: Group,
    /// The field name (as in the struct and in `--set`).
    pub field: &'static str,
    /// Its unit ("-" for dimensionless).
    pub unit: &'static str,
    /// The widget.
    pub widget: Widget,
}

const fn slider(group: Group, field: &'static str, unit: &'static str, min: f64, max: f64) -> FieldSpec {
    FieldSpec { group, field, unit, widget: Widget::Slider { min, max, log: false } }
}

const fn log_slider(group: Group, field: &'static str, unit: &'static str, min: f64, max: f64) -> FieldSpec {
    FieldSpec { group, field, unit, widget: Widget::Slider { min, max, log: true } }
}

const fn spec(group: Group, field: &'static str, unit: &'static str, widget: Widget) -> FieldSpec {
    FieldSpec { group, field, unit, widget }
}

/// Every parameter the panel shows, in order. (The slider ends are the comfortable range; the
/// validation decides what is allowed, and typed values outside a slider are still validated.)
pub const FIELDS: &[FieldSpec] = &[
    log_slider(Group::Sph, "rest_density", "kg/m^3", 100.0, 10_000.0),
    log_slider(Group::Sph, "speed_of_sound", "m/s", 1.0, 200.0),
    slider(Group::Sph, "gamma", "-", 1.0, 7.0),
    slider(Group::Sph, "sigma", "-", 1.0, 2.0),
    slider(Group::Sph, "viscosity", "-", 0.0, 1.0),
    spec(Group::Sph, "gravity", "m/s^2", Widget::Vector(0.05)),
    log_slider(Group::Sph, "time_step", "s", 1e-6, 1e-2),
    slider(Group::Sph, "courant", "-", 0.05, 1.0),
    slider(Group::Sph, "wall_restitution", "-", 0.0, 1.0),
    slider(Group::Sph, "wall_friction", "-", 0.0, 1.0),
    spec(Group::Sph, "solver", "-", Widget::Solver),
    log_slider(Group::Sph, "solver_tolerance", "-", 1e-5, 0.1),
    log_slider(Group::Sph, "divergence_tolerance", "-", 1e-5, 0.1),
    spec(Group::Sph, "solver_max_iterations", "iterations", Widget::Drag(1.0)),
    slider(Group::Sph, "solver_acceleration", "-", 0.0, 0.99),
    log_slider(Group::Sph, "max_speed", "m/s", 1.0, 1000.0),
    spec(Group::Adaptive, "enabled", "-", Widget::Toggle),
    slider(Group::Adaptive, "surface_threshold", "h", 0.0, 2.0),
    slider(Group::Adaptive, "inner_threshold", "h", 0.0, 2.0),
    slider(Group::Adaptive, "delta", "-", 0.0, 60.0),
    slider(Group::Adaptive, "split_distance", "-", 0.05, 1.0),
    spec(Group::Adaptive, "epsilon_m", "kg", Widget::Optional(1e-7)),
    spec(Group::Adaptive, "max_mass", "kg", Widget::Optional(1e-6)),
    spec(Group::Adaptive, "mass_correction", "-", Widget::Toggle),
    spec(Group::Adaptive, "mass_correction_in_dynamics", "-", Widget::Toggle),
    slider(Group::Adaptive, "merge_wall_clearance", "h", 0.0, 4.0),
    spec(Group::Adaptive, "particle_capacity", "particles", Widget::Drag(1000.0)),
    spec(Group::Adaptive, "reorder_fixed", "-", Widget::Toggle),
    slider(Group::Metaball, "c1", "-", 0.5, 4.0),
    slider(Group::Metaball, "c2", "-", 0.05, 0.99),
    log_slider(Group::Metaball, "c3", "-", 1.1, 100.0),
    log_slider(Group::Metaball, "c4", "-", 0.05, 20.0),
    slider(Group::Metaball, "bisection_iterations", "-", 1.0, 32.0),
    slider(Group::Metaball, "march_steps", "-", 0.0, 16.0),
    slider(Group::Metaball, "march_step", "r_s", 0.05, 1.0),
    spec(Group::Metaball, "water_color", "linear RGB", Widget::Color),
    spec(Group::Metaball, "absorption", "1/m", Widget::Vector(0.5)),
    spec(Group::Metaball, "sky_color", "linear RGB", Widget::Color),
    slider(Group::Metaball, "fresnel_f0", "-", 0.0, 1.0),
    log_slider(Group::Metaball, "shininess", "-", 1.0, 2_000.0),
    spec(Group::Metaball, "draw_wall_contact", "-", Widget::Toggle),
    spec(Group::Metaball, "debug_view", "-", Widget::Toggle),
    slider(Group::Metaball, "debug_radius", "h", 0.05, 1.0),
];

/// The panel's working copy of the parameters. Edits land here first; [`ParamDraft::commit`]
/// validates the whole draft and applies it only when it is valid, else keeps the message.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct ParamDraft {
    /// Draft of [`SphParams`].
    pub sph: SphParams,
    /// Draft of [`AdaptiveParams`].
    pub adaptive: AdaptiveParams,
    /// Draft of [`MetaballParams`].
    pub metaball: MetaballParams,
    /// Why the draft is not applied (the validation message), if it is invalid.
    pub error: Option<String>,
}

impl ParamDraft {
    /// A draft equal to the given resources.
    pub fn new(sph: &SphParams, adaptive: &AdaptiveParams, metaball: &MetaballParams) -> Self {
        Self { sph: sph.clone(), adaptive: adaptive.clone(), metaball: metaball.clone(), error: None }
    }

    /// The draft's struct for `group`, for reflection.
    pub fn group_mut(&mut self, group: Group) -> &mut dyn Struct {
        match group {
            Group::Sph => &mut self.sph,
            Group::Adaptive => &mut self.adaptive,
            Group::Metaball => &mut self.metaball,
        }
    }

    /// The draft's field `spec.field`.
    pub fn field_mut(&mut self, spec: &FieldSpec) -> Option<&mut dyn PartialReflect> {
        self.group_mut(spec.group).field_mut(spec.field)
    }

    /// Sets a field back to its default.
    pub fn reset_field(&mut self, spec: &FieldSpec) {
        let defaults = ParamDraft::new(&SphParams::default(), &AdaptiveParams::default(), &MetaballParams::default());
        let value = match spec.group {
            Group::Sph => defaults.sph.field(spec.field).map(|v| v.to_dynamic()),
            Group::Adaptive => defaults.adaptive.field(spec.field).map(|v| v.to_dynamic()),
            Group::Metaball => defaults.metaball.field(spec.field).map(|v| v.to_dynamic()),
        };
        if let (Some(value), Some(field)) = (value, self.field_mut(spec)) {
            field.apply(value.as_ref());
        }
    }

    /// Validates the whole draft (`cell_size`: the domain's bucket size, for Eq 9).
    pub fn validate(&self, cell_size: f32) -> Result<(), ParamError> {
        self.sph.validate()?;
        self.adaptive.validate(&self.sph, cell_size)?;
        self.metaball.validate()
    }

    /// Applies the draft to the resources when it is valid and differs from them; otherwise
    /// records the validation message in `error` and leaves the resources alone. Returns whether
    /// anything was applied.
    pub fn commit(&mut self, cell_size: f32, sph: &mut SphParams, adaptive: &mut AdaptiveParams, metaball: &mut MetaballParams) -> bool {
        match self.validate(cell_size) {
            Ok(()) => {
                self.error = None;
                let mut changed = false;
                if *sph != self.sph {
                    *sph = self.sph.clone();
                    changed = true;
                }
                if *adaptive != self.adaptive {
                    *adaptive = self.adaptive.clone();
                    changed = true;
                }
                if *metaball != self.metaball {
                    *metaball = self.metaball.clone();
                    changed = true;
                }
                changed
            }
            Err(e) => {
                self.error = Some(e.to_string());
                false
            }
        }
    }
}

/// One point of the statistics plots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Simulated time (s).
    pub time: f64,
    /// Live particles.
    pub particles: u32,
    /// Surface particles.
    pub surface: u32,
    /// Inner particles.
    pub inner: u32,
    /// Splits in the last step.
    pub splits: u32,
    /// Particles removed by merging in the last step.
    pub merges: u32,
    /// Density minimum, mean and maximum (kg/m^3).
    pub rho: [f32; 3],
    /// Steps per second of wall-clock time.
    pub steps_per_second: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
}

/// The recent history of [`FluidStats`], one sample per new step seen, for the plots.
#[derive(Resource, Clone, Debug)]
pub struct FluidHistory {
    samples: VecDeque<Sample>,
    capacity: usize,
    last_step: Option<u64>,
}

impl Default for FluidHistory {
    fn default() -> Self {
        Self::with_capacity(2_000)
    }
}

impl FluidHistory {
    /// At most `capacity` samples (the oldest are dropped).
    pub fn with_capacity(capacity: usize) -> Self {
        Self { samples: VecDeque::with_capacity(capacity), capacity: capacity.max(1), last_step: None }
    }

    /// Adds `stats` if it is a step not seen yet; a step count going back (a reset) clears the
    /// history first. Returns whether a sample was added.
    pub fn record(&mut self, stats: &FluidStats) -> bool {
        if stats.particles == 0 {
            return false;
        }
        match self.last_step {
            Some(last) if stats.step == last => return false,
            Some(last) if stats.step < last => self.samples.clear(),
            _ => {}
        }
        self.last_step = Some(stats.step);
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(Sample {
            time: stats.time,
            particles: stats.particles,
            surface: stats.surface,
            inner: stats.inner,
            splits: stats.splits,
            merges: stats.merges,
            rho: [stats.rho_min, stats.rho_avg, stats.rho_max],
            steps_per_second: stats.steps_per_second,
            real_time_factor: stats.real_time_factor,
        });
        true
    }

    /// The samples, oldest first.
    pub fn samples(&self) -> impl Iterator<Item = &Sample> {
        self.samples.iter()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// `(time, value)` points of one quantity, for a plot line.
    pub fn series(&self, value: impl Fn(&Sample) -> f64) -> Vec<[f64; 2]> {
        self.samples.iter().map(|s| [s.time, value(s)]).collect()
    }
}

/// The scene presets in a folder (`*.ron`, sorted by name).
pub fn list_presets(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut found: Vec<_> = std::fs::read_dir(dir)
        .map(|entries| entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "ron")).collect())
        .unwrap_or_default();
    found.sort();
    found
}

/// Saves the current parameters with `scene`'s domain and blocks as a preset.
pub fn save_preset(scene: &SceneDescription, draft: &ParamDraft, path: &Path) -> Result<(), SceneError> {
    let mut scene = scene.clone();
    scene.sph = draft.sph.clone();
    scene.adaptive = draft.adaptive.clone();
    scene.save(path)
}
