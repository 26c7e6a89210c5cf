//! The resources that carry the main world's state to the render world (extracted each frame they
//! change) and the render world's feedback back: shared by [`super::plugin`] (main world) and
//! [`super::render`] (render world), so that neither imports the other's internals.

use std::sync::{Arc, Mutex};

use bevy::prelude::*;
use bevy::render::extract_resource::ExtractResource;

use crate::params::{AdaptiveParams, SphParams};
use crate::particle::Particle;
use crate::drain::FluidDrain;
use crate::scene::{FluidDomain, FluidEmitter};
use crate::stats::FluidStats;

/// The particle set to (re)start from, extracted to the render world when `generation` changes.
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct SphUpload {
    /// Incremented on every new upload.
    pub generation: u64,
    /// The scene.
    pub domain: Option<FluidDomain>,
    /// The particles.
    pub particles: Arc<Vec<Particle>>,
}

/// The last valid parameters, extracted to the render world when `generation` changes.
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct ActiveParams {
    /// Incremented on every accepted change.
    pub generation: u64,
    /// SPH parameters.
    pub sph: SphParams,
    /// Adaptive parameters.
    pub adaptive: AdaptiveParams,
}

/// The valid [`FluidEmitter`]s, extracted to the render world when `generation` changes.
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct SphEmitters {
    /// Incremented on every change.
    pub generation: u64,
    /// The emitters.
    pub list: Vec<FluidEmitter>,
}

/// The valid [`FluidDrain`]s (checked against the domain and the valid emitters), extracted to
/// the render world when `generation` changes.
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct SphDrains {
    /// Incremented on every change.
    pub generation: u64,
    /// The drains.
    pub list: Vec<FluidDrain>,
}

/// The valid colliders (posed this frame), extracted to the render world when `generation`
/// changes; `entities[i]` owns `list[i]` (its `FluidForces` come back in that order).
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct SphColliders {
    /// Incremented on every change (a moving collider changes every frame).
    pub generation: u64,
    /// The colliders.
    pub list: Vec<crate::collider::PosedCollider>,
    /// Their entities.
    pub entities: Vec<Entity>,
    /// How `list[i]` moves through a frame's steps (its entity's
    /// [`PoseExtrapolation`](crate::collider::PoseExtrapolation), by default `FromFirstStep`).
    pub extrapolations: Vec<crate::collider::PoseExtrapolation>,
    /// The fluid time (s) the `FromTime` colliders are posed at (the latest readback's
    /// `FluidStats::time`); `None` when none is or no readback comes (they are held then).
    /// Changes without `generation` (the render world writes it on a change).
    pub pose_time: Option<f64>,
}

/// This frame's work for the render world.
#[derive(Resource, Clone, Default, ExtractResource)]
pub struct SphFrame {
    /// Steps to take.
    pub steps: u32,
    /// Copy statistics back this frame.
    pub read_stats: bool,
    /// Buffer capacity limit.
    pub max_capacity: u32,
    /// Initial buffer capacity (0: automatic).
    pub initial_capacity: u32,
    /// `SimulationControl::adaptive_recording`.
    pub adaptive_recording: bool,
    /// Frames since the start.
    pub frame: u64,
}

/// What the render world hands back: the latest statistics and any GPU error.
#[derive(Default)]
pub struct Feedback {
    /// Latest statistics.
    pub stats: Option<FluidStats>,
    /// A GPU error, if one happened.
    pub error: Option<String>,
    /// A readback found the simulation diverged (`FluidStats::fault`): stepping stopped and the
    /// last good state was put back.
    pub diverged: Option<String>,
    /// The render world's `FluidRenderBuffers` generation (the material rebinds when it changes).
    pub render_generation: u64,
    /// The pipeline set's compilation, once it ended (an error names the pipeline).
    pub pipelines: Option<Result<PipelineReport, String>>,
    /// The fluid's force on each collider of the latest readback, with the entities they belong to.
    pub forces: Option<(Vec<Entity>, Vec<crate::collider::ColliderForce>)>,
}

/// A compiled pipeline set, as reported to the main world.
#[derive(Clone, Debug, PartialEq)]
pub struct PipelineReport {
    /// Pipelines in the set.
    pub pipelines: usize,
    /// Pipelines the compilation created (equal to `pipelines`: each is compiled once).
    pub created: u64,
    /// Wall-clock seconds it took.
    pub seconds: f64,
}

/// Shared between the worlds (the render world writes, the main world takes).
#[derive(Resource, Clone, Default)]
pub struct SphFeedback(pub Arc<Mutex<Feedback>>);

