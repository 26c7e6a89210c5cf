//! Colliders in an app: [`FluidCollider`] entities become the simulation's [`PosedCollider`]s each
//! frame (pose from `GlobalTransform`; velocity from [`FluidColliderVelocity`] where a physics
//! engine gives one, else from its motion since the last frame), and the fluid's force on each
//! comes back into its [`FluidForces`] a frame or more later (the GPU sums it, an asynchronous copy
//! brings it back with the statistics, every frame while colliders exist).

use std::collections::HashMap;

use bevy::prelude::*;

use super::colliders::MAX_COLLIDERS;
use super::extract::{SphColliders, SphFeedback};
use crate::collider::{ColliderShape, PoseExtrapolation, PosedCollider};

/// A solid the water flows around: an analytic shape posed by the entity's `GlobalTransform`
/// (its scale is not applied: size the shape instead). Static, or moved each frame (kinematic:
/// its velocity is taken from its motion between frames, and the water is pushed). Needs the
/// DFSPH solver (`SphParams::solver`, the default).
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component)]
#[require(Transform, FluidForces)]
pub struct FluidCollider {
    /// The shape in the entity's frame (m).
    pub shape: ColliderShape,
    /// Share of the tangential velocity (relative to the solid) removed at a contact, in [0, 1].
    /// Default 0 (slip).
    pub friction: f32,
    /// Share of the normal velocity (relative to the solid) reversed at a contact, in [0, 1].
    /// Default 0.
    pub restitution: f32,
}

impl FluidCollider {
    /// A slipping, non-bouncing collider of `shape`.
    pub fn new(shape: ColliderShape) -> Self {
        Self { shape, friction: 0.0, restitution: 0.0 }
    }
}

/// Level geometry from the entity's own `Mesh3d`: once its `Mesh` asset is loaded, the plugin
/// welds it into a closed triangle mesh, scaled by the entity's `GlobalTransform` scale at that
/// moment, samples its distance grid at `cell`
/// ([`ColliderMesh::from_mesh`](crate::collider::ColliderMesh::from_mesh); on the main thread,
/// once: nodes x triangles distance measurements) and inserts the [`FluidCollider`] of
/// [`ColliderShape::Mesh`]. While one is still waiting for its asset, the plugin holds back
/// sampling a new scene's water (so that none is spawned inside the level geometry). A mesh that
/// is not closed, a bad cell or scale, or one whose data is in the render world only, is refused
/// with a warning naming the entity and the reason and a [`FluidMeshColliderRefused`] on the
/// entity, and no collider is made (the rest of the scene runs). A later change of the asset or
/// the scale is not followed: remove the entity's `FluidCollider` (or its
/// `FluidMeshColliderRefused`) to build it again.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Component)]
pub struct FluidMeshCollider {
    /// The distance grid's cell (m; at most the particle spacing).
    pub cell: f32,
    /// As [`FluidCollider::friction`].
    pub friction: f32,
    /// As [`FluidCollider::restitution`].
    pub restitution: f32,
}

impl FluidMeshCollider {
    /// A slipping, non-bouncing mesh collider sampled at `cell` (m).
    pub fn new(cell: f32) -> Self {
        Self { cell, friction: 0.0, restitution: 0.0 }
    }
}

/// Why a [`FluidMeshCollider`] made no collider (set by the plugin; remove it to try again).
#[derive(Component, Clone, Debug, PartialEq)]
pub struct FluidMeshColliderRefused(pub crate::sdf::MeshError);

/// The [`FluidMeshCollider`]s still waiting for their mesh asset.
pub type PendingMeshColliders<'w, 's> = Query<'w, 's, (), (With<FluidMeshCollider>, Without<FluidCollider>, Without<FluidMeshColliderRefused>)>;

/// Builds the [`FluidCollider`] of each [`FluidMeshCollider`] whose mesh has loaded (see there).
#[allow(clippy::type_complexity)]
pub fn build_mesh_colliders(
    mut commands: Commands,
    pending: Query<(Entity, &FluidMeshCollider, &Mesh3d, &GlobalTransform), (Without<FluidCollider>, Without<FluidMeshColliderRefused>)>,
    meshes: Option<Res<Assets<Mesh>>>,
) {
    let Some(meshes) = meshes else { return };
    for (entity, spec, mesh3d, transform) in &pending {
        let Some(mesh) = meshes.get(&mesh3d.0) else { continue };
        let scale = transform.to_scale_rotation_translation().0;
        match crate::collider::ColliderMesh::from_scaled_mesh(mesh, scale, spec.cell) {
            Ok(m) => {
                commands.entity(entity).insert(FluidCollider { shape: ColliderShape::Mesh(m), friction: spec.friction, restitution: spec.restitution });
            }
            Err(e) => {
                warn!("FluidMeshCollider on {entity}: {e}; the entity gets no collider");
                commands.entity(entity).insert(FluidMeshColliderRefused(e));
            }
        }
    }
}

/// The fluid's force (N) and torque about the entity's translation (N m) on a [`FluidCollider`],
/// world frame, averaged over the steps of the frame of the latest statistics readback (every
/// frame while colliders exist, a frame or two late; none while `SimulationControl::stats` is
/// off); zero until then. What a physics engine applies to a dynamic body (the `avian` feature's
/// `SphAvianPlugin` does).
#[derive(Component, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Component)]
pub struct FluidForces {
    /// Force (N).
    pub force: Vec3,
    /// Torque (N m).
    pub torque: Vec3,
}

/// The velocity of a [`FluidCollider`] as its physics engine knows it (world frame): where present
/// it replaces the velocity from the motion between frames, which is wrong in slow motion, after a
/// teleport, or when the engine's clock runs at another speed than the app's. The `avian` feature's
/// `SphAvianPlugin` writes it for rigid bodies. Either velocity is also the motion: through a
/// frame's steps the GPU moves the collider on along it from the frame's pose
/// ([`PosedCollider::advanced`]) unless its [`PoseExtrapolation`] is `Held`, so give a collider
/// that does not move no velocity.
#[derive(Component, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Component)]
pub struct FluidColliderVelocity {
    /// Velocity of the entity's translation (m/s).
    pub linear: Vec3,
    /// Angular velocity (rad/s).
    pub angular: Vec3,
}

/// A scripted motion of a [`FluidCollider`] entity in the fluid's simulated time (a paddle; what
/// a scene file's [`PosedCollider::motion`] becomes in an app, `SceneDescription::spawn`): each
/// frame the plugin puts the entity's translation at `rest` plus the motion's displacement at
/// [`FluidStats::time`](crate::stats::FluidStats::time) (the latest readback's, so it follows the
/// water in slow motion and stands while it is paused) and its [`FluidColliderVelocity`] at the
/// motion's velocity.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Component)]
#[require(FluidColliderVelocity, PoseExtrapolation = PoseExtrapolation::FromTime)]
pub struct FluidColliderPath {
    /// The translation the motion is about (m, world frame; the entity should have no parent).
    pub rest: Vec3,
    /// The motion.
    pub motion: crate::collider::ColliderMotion,
}

/// Moves the [`FluidColliderPath`] entities to their pose at the fluid's time (before the
/// transforms propagate).
pub fn follow_collider_paths(stats: Res<crate::stats::FluidStats>, mut paths: Query<(&FluidColliderPath, &mut Transform, &mut FluidColliderVelocity)>) {
    for (path, mut transform, mut velocity) in &mut paths {
        let (offset, linear) = path.motion.at(stats.time);
        let at = path.rest + offset;
        if transform.translation != at {
            transform.translation = at;
        }
        if velocity.linear != linear {
            velocity.linear = linear;
        }
    }
}

/// A [`FluidCollider`] that the water moves, without a physics engine: a free rigid body of
/// uniform `density` (kg/m^3) whose pose and [`FluidColliderVelocity`] the plugin integrates each
/// frame from its [`FluidForces`] and gravity over the fluid's simulated time since the last frame
/// ([`FloatingBody::integrate`](crate::body::FloatingBody::integrate): explicit, a frame apart,
/// kept inside the domain; no contacts with other solids). What a scene file's `bodies` become
/// (`SceneDescription::spawn`). It stands while the fluid is paused or its statistics are off
/// (`SimulationControl::stats`: the forces and the time come with them). A cuboid, sphere, capsule
/// or cylinder; another shape, or a bad density, is refused with a warning naming the entity (it
/// stays a still collider). The entity should have no parent. With a physics engine use its
/// rigid bodies instead (the `avian` feature): do not put both on one entity.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Component)]
#[require(FluidColliderVelocity, PoseExtrapolation = PoseExtrapolation::Held)]
pub struct FluidFloatingBody {
    /// Uniform density (kg/m^3): below the water's rest density it floats.
    pub density: f32,
}

/// Integrates each [`FluidFloatingBody`] over the fluid time that passed since the last frame.
#[allow(clippy::type_complexity)]
pub fn integrate_floating_bodies(
    stats: Res<crate::stats::FluidStats>,
    params: Res<crate::params::SphParams>,
    domains: Query<&crate::scene::FluidDomain>,
    mut bodies: Query<(Entity, &FluidCollider, &FluidFloatingBody, &FluidForces, &mut Transform, &mut FluidColliderVelocity)>,
    mut last_time: Local<Option<f64>>,
    mut refused: Local<std::collections::HashSet<Entity>>,
) {
    let previous = last_time.replace(stats.time);
    // Nothing passed (paused, stats off) or the fluid restarted (its time went back).
    let Some(t0) = previous else { return };
    let dt = (stats.time - t0) as f32;
    if dt.is_nan() || dt <= 0.0 {
        return;
    }
    let Ok(domain) = domains.single() else { return };
    for (entity, collider, spec, forces, mut transform, mut velocity) in &mut bodies {
        let mut body = crate::body::FloatingBody {
            collider: PosedCollider {
                shape: collider.shape.clone(),
                rotation: transform.rotation,
                translation: transform.translation,
                linear_velocity: velocity.linear,
                angular_velocity: velocity.angular,
                friction: collider.friction,
                restitution: collider.restitution,
                motion: None,
            },
            density: spec.density,
        };
        if let Err(e) = body.validate() {
            if refused.insert(entity) {
                warn!("FluidFloatingBody on {entity}: {e}; it stays where it is");
            }
            continue;
        }
        let force = crate::collider::ColliderForce { force: forces.force, torque: forces.torque };
        if body.integrate(&force, params.gravity, dt, domain) {
            transform.translation = body.collider.translation;
            transform.rotation = body.collider.rotation;
            velocity.linear = body.collider.linear_velocity;
            velocity.angular = body.collider.angular_velocity;
        }
    }
}

/// The poses of the last frame, by entity (the velocities are differences of them).
#[derive(Default)]
pub struct LastPoses(HashMap<Entity, (Vec3, Quat, f64)>);

/// Collects the [`FluidCollider`]s (validated; a refused one, and one wholly outside the domain
/// or covering it, is left out with an error or warning naming the entity), with their [`FluidColliderVelocity`] or else velocities from their motion since the
/// last frame, into [`SphColliders`] when they differ from the last set, with their
/// [`PoseExtrapolation`] and the fluid time the [`PoseExtrapolation::FromTime`] ones are posed at.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn sync_colliders(
    colliders: Query<(Entity, &FluidCollider, &GlobalTransform, Option<&FluidColliderVelocity>, Option<&PoseExtrapolation>)>,
    domains: Query<&crate::scene::FluidDomain>,
    time: Res<Time>,
    stats: Res<crate::stats::FluidStats>,
    control: Res<crate::control::SimulationControl>,
    mut out: ResMut<SphColliders>,
    mut last: Local<LastPoses>,
    mut warned: Local<bool>,
    mut refused: Local<std::collections::HashSet<Entity>>,
) {
    let now = time.elapsed_secs_f64();
    let mut list = Vec::new();
    let mut entities = Vec::new();
    let mut modes = Vec::new();
    let mut poses = HashMap::new();
    for (entity, collider, transform, velocity, mode) in &colliders {
        let (_, rotation, translation) = transform.to_scale_rotation_translation();
        let (mut linear, mut angular) = (Vec3::ZERO, Vec3::ZERO);
        if let Some(v) = velocity {
            (linear, angular) = (v.linear, v.angular);
        } else if let Some(&(t0, q0, at)) = last.0.get(&entity)
            && now > at
        {
            let dt = (now - at) as f32;
            linear = (translation - t0) / dt;
            let (axis, angle) = (rotation * q0.inverse()).to_axis_angle();
            let angle = if angle > std::f32::consts::PI { angle - 2.0 * std::f32::consts::PI } else { angle };
            if angle.is_finite() && axis.is_finite() {
                angular = axis * angle / dt;
            }
        }
        poses.insert(entity, (translation, rotation, now));
        let posed = PosedCollider {
            shape: collider.shape.clone(),
            rotation: rotation.normalize(),
            translation,
            linear_velocity: linear,
            angular_velocity: angular,
            friction: collider.friction,
            restitution: collider.restitution,
            motion: None,
        };
        if let Err(e) = posed.validate() {
            // Once per entity, not every frame.
            if refused.insert(entity) {
                error!("AdaptiveSphPlugin: FluidCollider on {entity} refused: {e}");
            }
            continue;
        }
        // One outside the domain does nothing (left out while there); one covering it is refused.
        if let Some(Err(e)) = domains.iter().next().map(|d| posed.check_domain(d.min, d.max)) {
            if refused.insert(entity) {
                warn!("AdaptiveSphPlugin: FluidCollider on {entity} left out: {e}");
            }
            continue;
        }
        refused.remove(&entity);
        if list.len() == MAX_COLLIDERS {
            if !*warned {
                warn!("AdaptiveSphPlugin: more than {MAX_COLLIDERS} FluidColliders; the rest are ignored");
                *warned = true;
            }
            continue;
        }
        list.push(posed);
        entities.push(entity);
        modes.push(mode.copied().unwrap_or_default());
    }
    last.0 = poses;
    if list != out.list || entities != out.entities || modes != out.extrapolations {
        out.list = list;
        out.entities = entities;
        out.extrapolations = modes;
        out.generation += 1;
    }
    // The time the FromTime poses are at: the readback's, while readbacks come (without them
    // the fluid's time stands, and so do those colliders: held).
    let pose_time = (control.stats && out.extrapolations.contains(&PoseExtrapolation::FromTime)).then_some(stats.time);
    if out.pose_time != pose_time {
        out.pose_time = pose_time;
    }
}

/// Writes the forces of the latest readback into the colliders' [`FluidForces`].
pub fn receive_forces(feedback: Res<SphFeedback>, mut forces: Query<&mut FluidForces>) {
    let Some((entities, values)) = feedback.0.lock().expect("feedback lock").forces.take() else { return };
    for (entity, value) in entities.iter().zip(values) {
        if let Ok(mut f) = forces.get_mut(*entity) {
            *f = FluidForces { force: value.force, torque: value.torque };
        }
    }
}
