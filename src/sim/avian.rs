//! Two-way coupling with [avian3d](https://docs.rs/avian3d/0.7) (feature `avian`):
//! [`SphAvianPlugin`].
//!
//! An entity that is both an avian rigid body and a [`FluidCollider`] is coupled explicitly, one
//! frame apart, the way the CPU test `a_light_cube_floats_half_submerged_and_a_heavy_one_sinks`
//! integrates a body (it floats at 47.9% submerged, stable at half the water's density):
//!
//! 1. **Water on the body**: before each avian step, the body's [`FluidForces`] (the fluid's force
//!    and its torque about the entity's translation, from the latest statistics readback) is
//!    applied as an external force at the translation plus that torque, so avian integrates
//!    `m dv/dt = m g + F_fluid` with its own gravity, contacts and joints. Only
//!    `RigidBody::Dynamic` bodies are pushed; one without mass is named in a warning and left alone.
//! 2. **Body on the water**: each frame its velocity (avian's `LinearVelocity` at the translation
//!    and `AngularVelocity`) is written into [`FluidColliderVelocity`], so the fluid sees the
//!    body's velocity rather than its motion over the frame's app time, and its pose comes, as for
//!    every collider, from the propagated `GlobalTransform` avian writes back. A dynamic body is
//!    held at that pose through the frame's steps ([`PoseExtrapolation::Held`], given where the
//!    entity has none): carried on along a velocity that the fluid's reply has not changed yet,
//!    it fed back and bounced out of the water. A kinematic body, on avian's clock and so at the
//!    fluid's time of the latest readback with the clocks synchronised, is carried on from that
//!    time ([`PoseExtrapolation::FromTime`]; from the frame's first step without the sync).
//! 3. **One clock** (`SphAvianPlugin::sync_clock`, default on): the fluid advances the simulated
//!    time its pacing allows (`FluidStats::time`; slow motion where the device cannot keep up,
//!    nothing while paused), so avian's `Time<Physics>` is given the relative speed that brings it
//!    to the fluid's time by the end of the frame (at most [`MAX_RELATIVE_SPEED`]): bodies neither
//!    race ahead of slowed-down water nor fall while it is paused. This sets the speed of all of
//!    avian's physics; turn it off in games that drive `Time<Physics>` themselves. While the
//!    fluid is not running (no domain, an unsupported device) the speed is 1.
//!
//! Explicit coupling is stable for bodies of about half the water's density and more; much
//! lighter ones meet the added-mass instability (the water's reaction to the body's acceleration
//! arrives a frame late) and need a smaller time step or a damping of their own.

use bevy::ecs::intern::Interned;
use bevy::ecs::schedule::ScheduleLabel;
use bevy::prelude::*;

use avian3d::prelude::{
    AngularVelocity, Collider, ComputedCenterOfMass, ComputedMass, Forces, LinearVelocity, Physics, PhysicsSystems, PhysicsTime, Position, RigidBody,
    ReadRigidBodyForces, Rotation, WriteRigidBodyForces,
};

use super::collider_sync::{FluidCollider, FluidColliderVelocity, FluidForces};
use super::plugin::SphSystems;
use crate::collider::{ColliderShape, PoseExtrapolation};
use crate::control::SimulationStatus;
use crate::stats::FluidStats;

/// Largest relative speed [`SphAvianPlugin::sync_clock`] gives avian's clock: a fluid far ahead
/// (a reset physics clock, a hitch) is caught up over several frames instead of one huge step.
pub const MAX_RELATIVE_SPEED: f64 = 4.0;

/// Couples avian3d rigid bodies with the fluid (module docs). Add it after avian's
/// `PhysicsPlugins` and [`AdaptiveSphPlugins`](super::plugin::AdaptiveSphPlugins); with
/// `PhysicsPlugins::new(schedule)`, pass the same schedule to [`SphAvianPlugin::new`].
pub struct SphAvianPlugin {
    /// The schedule avian's physics runs in (avian's default: `FixedPostUpdate`).
    pub schedule: Interned<dyn ScheduleLabel>,
    /// Keep avian's `Time<Physics>` on the fluid's simulated time. Default: true.
    pub sync_clock: bool,
}

impl Default for SphAvianPlugin {
    fn default() -> Self {
        Self::new(FixedPostUpdate)
    }
}

impl SphAvianPlugin {
    /// The coupling for avian running in `schedule`, with the clocks synchronised.
    pub fn new(schedule: impl ScheduleLabel) -> Self {
        Self { schedule: schedule.intern(), sync_clock: true }
    }
}

/// The coupling's systems.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum SphAvianSystems {
    /// In the physics schedule, in avian's `PhysicsSystems::First`: the fluid's forces on the
    /// dynamic bodies, ahead of the step that integrates them.
    ApplyForces,
    /// `PreUpdate`: avian's relative speed from the fluid's time, before the fixed-step loop
    /// that runs avian's step this frame.
    SyncClock,
    /// `PostUpdate`, before [`SphSystems::Scene`]: the bodies' velocities into
    /// [`FluidColliderVelocity`] (and each body's [`PoseExtrapolation`] where it has none), read
    /// when the colliders are posed.
    Velocities,
}

impl Plugin for SphAvianPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(self.schedule, apply_fluid_forces.in_set(SphAvianSystems::ApplyForces).in_set(PhysicsSystems::First))
            .add_systems(PostUpdate, body_velocities.in_set(SphAvianSystems::Velocities).before(SphSystems::Scene));
        if self.sync_clock {
            app.add_systems(PreUpdate, sync_physics_clock.in_set(SphAvianSystems::SyncClock));
        }
        let kinematic = if self.sync_clock { PoseExtrapolation::FromTime } else { PoseExtrapolation::FromFirstStep };
        app.add_systems(
            PostUpdate,
            (move |commands: Commands, bodies: UnmarkedBodies| body_extrapolations(commands, bodies, kinematic))
                .in_set(SphAvianSystems::Velocities)
                .before(SphSystems::Scene),
        );
    }
}

/// The avian collider of the same shape (lengths converted to avian's full extents), for a body
/// that collides with the level and carries the [`FluidCollider`] of `shape`.
pub fn avian_collider(shape: &ColliderShape) -> Collider {
    match *shape {
        ColliderShape::Cuboid { half_extents: h } => Collider::cuboid(2.0 * h.x, 2.0 * h.y, 2.0 * h.z),
        ColliderShape::Sphere { radius } => Collider::sphere(radius),
        ColliderShape::Capsule { radius, half_height } => Collider::capsule(radius, 2.0 * half_height),
        ColliderShape::Cylinder { radius, half_height } => Collider::cylinder(radius, 2.0 * half_height),
        ColliderShape::HalfSpace => Collider::half_space(Vec3::Y),
        ColliderShape::Mesh(ref mesh) => Collider::trimesh(mesh.mesh().vertices.clone(), mesh.mesh().triangles.clone()),
    }
}

/// Applies each dynamic body's [`FluidForces`] for the coming avian step: the force at the
/// entity's translation (avian adds its moment about the centre of mass) and the torque.
#[allow(clippy::type_complexity)]
pub fn apply_fluid_forces(
    mut bodies: Query<(Entity, &RigidBody, &FluidForces, &ComputedMass, Forces), With<FluidCollider>>,
    mut massless: Local<std::collections::HashSet<Entity>>,
) {
    for (entity, body, fluid, mass, mut forces) in &mut bodies {
        if *body != RigidBody::Dynamic {
            continue;
        }
        let inverse = mass.inverse();
        if !(inverse > 0.0 && inverse.is_finite()) {
            // Once per entity: avian gives a body without a collider or `Mass` no mass.
            if massless.insert(entity) {
                warn!("SphAvianPlugin: the dynamic body {entity} has no mass (give it an avian Collider or a Mass); the fluid's force on it is not applied");
            }
            continue;
        }
        massless.remove(&entity);
        if !(fluid.force.is_finite() && fluid.torque.is_finite()) {
            continue;
        }
        let at = forces.position().0;
        forces.apply_force_at_point(fluid.force, at);
        forces.apply_torque(fluid.torque);
    }
}

/// Writes the bodies' velocities at their translations into [`FluidColliderVelocity`] (inserted
/// where missing).
#[allow(clippy::type_complexity)]
pub fn body_velocities(
    mut commands: Commands,
    mut bodies: Query<
        (Entity, &LinearVelocity, &AngularVelocity, &Position, &Rotation, Option<&ComputedCenterOfMass>, Option<&mut FluidColliderVelocity>),
        (With<FluidCollider>, With<RigidBody>),
    >,
) {
    for (entity, linear, angular, position, rotation, centre, velocity) in &mut bodies {
        // Avian's linear velocity is the centre of mass's; the collider's is its translation's.
        let centre = position.0 + rotation.0 * centre.map_or(Vec3::ZERO, |c| c.0);
        let value = FluidColliderVelocity { linear: linear.0 + angular.0.cross(position.0 - centre), angular: angular.0 };
        match velocity {
            Some(mut v) => {
                if *v != value {
                    *v = value;
                }
            }
            None => {
                commands.entity(entity).insert(value);
            }
        }
    }
}

/// Marks a [`PoseExtrapolation`] that [`body_extrapolations`] gave (and changes with the body's
/// kind), as against one the app set (left alone).
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct AvianPoseExtrapolation;

/// The avian bodies with a [`FluidCollider`] that have no [`PoseExtrapolation`] yet or whose kind
/// changed.
pub type UnmarkedBodies<'w, 's> = Query<
    'w,
    's,
    (Entity, &'static RigidBody, Has<PoseExtrapolation>, Has<AvianPoseExtrapolation>),
    (With<FluidCollider>, Or<(Without<PoseExtrapolation>, Changed<RigidBody>)>),
>;

/// Gives each avian body with a [`FluidCollider`] and no [`PoseExtrapolation`] of the app's its
/// mode, again when its kind changes: a dynamic body [`PoseExtrapolation::Held`] (coupled one
/// frame apart, module docs), a kinematic one `kinematic`, a static one none (it does not move).
pub fn body_extrapolations(mut commands: Commands, bodies: UnmarkedBodies, kinematic: PoseExtrapolation) {
    for (entity, body, has_mode, ours) in &bodies {
        if has_mode && !ours {
            // The app's choice.
            continue;
        }
        let mode = match body {
            RigidBody::Dynamic => PoseExtrapolation::Held,
            RigidBody::Kinematic => kinematic,
            RigidBody::Static => {
                if ours {
                    commands.entity(entity).remove::<(PoseExtrapolation, AvianPoseExtrapolation)>();
                }
                continue;
            }
        };
        commands.entity(entity).insert((mode, AvianPoseExtrapolation));
    }
}

/// Where avian's clock stands against the fluid's.
#[derive(Default)]
pub struct ClockState {
    /// Physics time minus fluid time at the last restart of the fluid (s).
    offset: f64,
    /// The fluid step of the last readback seen (a smaller one is a restart).
    step: u64,
    /// Warned that the statistics readback is off.
    warned: bool,
}

/// Sets `Time<Physics>`'s relative speed so that avian reaches the fluid's simulated time by the
/// end of this frame (1 while the fluid is not running or `SimulationControl::stats` is off: no
/// fluid time comes back then).
pub fn sync_physics_clock(
    stats: Res<FluidStats>,
    status: Res<SimulationStatus>,
    control: Option<Res<crate::control::SimulationControl>>,
    virtual_time: Res<Time<Virtual>>,
    mut physics: ResMut<Time<Physics>>,
    mut state: Local<ClockState>,
) {
    let now = physics.elapsed_secs_f64();
    let reading = control.is_none_or(|c| c.stats);
    if !reading && !state.warned {
        warn!("SphAvianPlugin: SimulationControl::stats is off, so neither the fluid's time nor its forces come back: avian runs at the app's speed and the bodies keep the last forces");
    }
    state.warned = !reading;
    if *status != SimulationStatus::Running || !reading {
        physics.set_relative_speed_f64(1.0);
        state.offset = now - stats.time;
        state.step = stats.step;
        return;
    }
    if stats.step < state.step {
        // The fluid restarted from its scene: its clock is back at 0, avian's goes on.
        state.offset = now - stats.time;
    }
    state.step = stats.step;
    let behind = stats.time + state.offset - now;
    let delta = virtual_time.delta_secs_f64();
    let speed = if delta > 0.0 && behind.is_finite() { (behind / delta).clamp(0.0, MAX_RELATIVE_SPEED) } else { 0.0 };
    physics.set_relative_speed_f64(speed);
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use avian3d::prelude::{ColliderDensity, PhysicsPlugins};
    use bevy::time::TimeUpdateStrategy;

    use super::*;

    /// An app with avian and the coupling, no renderer: the fluid's outputs (`FluidStats`,
    /// `FluidForces`) are set by hand, 60 frames a second.
    fn app(sync_clock: bool) -> App {
        let mut app = App::new();
        app.add_plugins((MinimalPlugins, bevy::transform::TransformPlugin, PhysicsPlugins::default()))
            .add_plugins(SphAvianPlugin { sync_clock, ..default() })
            .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(1.0 / 60.0)))
            .init_resource::<FluidStats>()
            .init_resource::<SimulationStatus>();
        app
    }

    fn cube(app: &mut App, x: f32) -> Entity {
        let shape = ColliderShape::Cuboid { half_extents: Vec3::splat(0.05) };
        app.world_mut()
            .spawn((RigidBody::Dynamic, avian_collider(&shape), ColliderDensity(500.0), FluidCollider::new(shape), Transform::from_xyz(x, 1.0, 0.0)))
            .id()
    }

    /// The fluid's force reaches the body: its weight's worth up holds it still while the same
    /// body without it falls; a torque spins it, and its velocities come back for the fluid.
    #[test]
    fn fluid_forces_push_dynamic_bodies_and_their_velocities_come_back() {
        let mut app = app(false);
        let (held, free) = (cube(&mut app, 0.0), cube(&mut app, 1.0));
        app.finish();
        app.cleanup();
        app.update();
        let weight = 500.0 * 0.1f32.powi(3) * 9.81;
        app.world_mut().get_mut::<FluidForces>(held).unwrap().force = Vec3::new(0.0, weight, 0.0);
        app.world_mut().get_mut::<FluidForces>(held).unwrap().torque = Vec3::new(0.0, 0.0, 0.01);
        for _ in 0..30 {
            app.update();
        }
        let y = |e: Entity| app.world().get::<Position>(e).unwrap().0.y;
        let spin = app.world().get::<AngularVelocity>(held).unwrap().0;
        let fed = *app.world().get::<FluidColliderVelocity>(held).expect("written for the fluid");
        println!("after 0.5 s: held at {} m, free at {} m, spin {spin}", y(held), y(free));
        assert!((y(held) - 1.0).abs() < 1e-3, "held up by the fluid: {}", y(held));
        assert!(y(free) < 0.9, "falls without it: {}", y(free));
        // I = m s^2 / 6 for a cube: omega = tau t / I over the ~0.47 s of avian steps.
        let inertia = 500.0 * 0.1f32.powi(3) * 0.01 / 6.0;
        assert!(spin.z > 0.5 * 0.01 * 0.4 / inertia && spin.z < 1.5 * 0.01 * 0.5 / inertia, "spun by the torque: {spin}");
        assert_eq!(fed.angular, spin);
        assert!(fed.linear.length() < 1e-2);
    }

    /// Avian's clock follows the fluid's: at the fluid's pace, not at all while it stands still,
    /// at the app's while it is not running; a restart of the fluid does not stop avian.
    #[test]
    fn the_physics_clock_follows_the_fluid() {
        let mut app = app(true);
        cube(&mut app, 0.0);
        app.finish();
        app.cleanup();
        *app.world_mut().resource_mut::<SimulationStatus>() = SimulationStatus::Running;
        let physics = |app: &App| app.world().resource::<Time<Physics>>().elapsed_secs_f64();
        // The fluid at half the app's speed for 2 s.
        for frame in 1..=120u64 {
            let mut stats = app.world_mut().resource_mut::<FluidStats>();
            stats.time = frame as f64 / 120.0;
            stats.step = frame;
            app.update();
        }
        let t = physics(&app);
        println!("fluid at 1.0 s, avian at {t} s");
        assert!((t - 1.0).abs() < 0.05, "avian at {t} s with the fluid at 1 s");
        // Paused: avian stands still.
        for _ in 0..30 {
            app.update();
        }
        assert!((physics(&app) - t).abs() < 0.02, "paused: {} vs {t}", physics(&app));
        // A restart: the fluid's clock back at 0, avian goes on from where it is.
        for frame in 1..=60u64 {
            let mut stats = app.world_mut().resource_mut::<FluidStats>();
            stats.time = frame as f64 / 120.0;
            stats.step = frame;
            app.update();
        }
        assert!(physics(&app) > t + 0.4, "after the restart: {}", physics(&app));
        // Not running, or no statistics coming back: the app's speed.
        *app.world_mut().resource_mut::<SimulationStatus>() = SimulationStatus::NoScene;
        let before = physics(&app);
        for _ in 0..60 {
            app.update();
        }
        assert!((physics(&app) - before - 1.0).abs() < 0.05, "the app's speed: {}", physics(&app) - before);
        *app.world_mut().resource_mut::<SimulationStatus>() = SimulationStatus::Running;
        app.insert_resource(crate::control::SimulationControl { stats: false, ..default() });
        let before = physics(&app);
        for _ in 0..60 {
            app.update();
        }
        assert!((physics(&app) - before - 1.0).abs() < 0.05, "statistics off: {}", physics(&app) - before);
    }
}
