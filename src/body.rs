//! **Floating bodies without a physics engine**: a free rigid body of uniform density whose shape
//! is a collider, moved by the fluid's force and torque on it ([`ColliderForce`]) and by gravity,
//! a step or a frame apart (explicit coupling, semi-implicit Euler). What scene files hold as
//! `bodies` (the `level` scene's crates), what the headless runner integrates after every step on
//! both backends, and what the plugin integrates each frame for a
//! [`FluidFloatingBody`](crate::sim::collider_sync::FluidFloatingBody) entity. Games with a physics
//! engine use it instead (the `avian` feature's `SphAvianPlugin`): this integrator has no
//! contacts but the domain's walls (a body is kept inside the box, its velocity into a wall
//! removed) and no body-body contacts.

use bevy::math::{Mat3, Quat, Vec3};
use bevy::reflect::Reflect;
use serde::{Deserialize, Serialize};

use crate::collider::{ColliderError, ColliderForce, ColliderShape, PosedCollider};
use crate::scene::FluidDomain;

/// A free rigid body: its collider (shape, pose, velocity, contact parameters) and its density.
#[derive(Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FloatingBody {
    /// The body's shape and state; its `translation` is the centre of mass (the shapes are
    /// symmetric about their origin) and its velocities the body's. `motion` must be `None`.
    pub collider: PosedCollider,
    /// Uniform density (kg/m^3, > 0): below the water's it floats.
    pub density: f32,
}

/// Why a floating body was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum BodyError {
    /// The collider itself is refused.
    Collider(ColliderError),
    /// A half-space or a mesh has no finite mass here: a body is a cuboid, sphere, capsule or
    /// cylinder.
    Shape(&'static str),
    /// The density is not a positive finite number.
    Density(f32),
    /// A body with a scripted motion (`PosedCollider::motion`): the fluid moves it, not a script.
    Scripted,
}

impl std::fmt::Display for BodyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Collider(e) => write!(f, "{e}"),
            Self::Shape(s) => write!(f, "a floating body cannot be a {s}: use a cuboid, sphere, capsule or cylinder"),
            Self::Density(d) => write!(f, "body density must be positive, got {d}"),
            Self::Scripted => write!(f, "a floating body has no scripted motion"),
        }
    }
}

impl std::error::Error for BodyError {}

impl FloatingBody {
    /// A body of `shape` at rest at `translation`, unrotated.
    pub fn new(shape: ColliderShape, translation: Vec3, density: f32) -> Self {
        Self { collider: PosedCollider::fixed(shape, translation), density }
    }

    /// Checks the collider, the shape (finite), the density and that it has no scripted motion.
    pub fn validate(&self) -> Result<(), BodyError> {
        self.collider.validate().map_err(BodyError::Collider)?;
        match self.collider.shape {
            ColliderShape::HalfSpace => return Err(BodyError::Shape("half-space")),
            ColliderShape::Mesh(_) => return Err(BodyError::Shape("mesh")),
            _ => {}
        }
        if !(self.density.is_finite() && self.density > 0.0) {
            return Err(BodyError::Density(self.density));
        }
        if self.collider.motion.is_some() {
            return Err(BodyError::Scripted);
        }
        Ok(())
    }

    /// The shape's volume (m^3; 0 for a half-space or a mesh, which [`FloatingBody::validate`]
    /// refuses).
    pub fn volume(&self) -> f32 {
        let pi = std::f32::consts::PI;
        match self.collider.shape {
            ColliderShape::Cuboid { half_extents: e } => 8.0 * e.x * e.y * e.z,
            ColliderShape::Sphere { radius: r } => 4.0 / 3.0 * pi * r.powi(3),
            ColliderShape::Cylinder { radius: r, half_height: h } => pi * r * r * 2.0 * h,
            ColliderShape::Capsule { radius: r, half_height: h } => pi * r * r * 2.0 * h + 4.0 / 3.0 * pi * r.powi(3),
            ColliderShape::HalfSpace | ColliderShape::Mesh(_) => 0.0,
        }
    }

    /// Mass (kg).
    pub fn mass(&self) -> f32 {
        self.density * self.volume()
    }

    /// The principal moments of inertia about the centre, in the shape's frame (kg m^2).
    pub fn inertia(&self) -> Vec3 {
        let pi = std::f32::consts::PI;
        let m = self.mass();
        match self.collider.shape {
            ColliderShape::Cuboid { half_extents: e } => m / 3.0 * Vec3::new(e.y * e.y + e.z * e.z, e.x * e.x + e.z * e.z, e.x * e.x + e.y * e.y),
            ColliderShape::Sphere { radius: r } => Vec3::splat(0.4 * m * r * r),
            ColliderShape::Cylinder { radius: r, half_height: h } => {
                let across = m * (3.0 * r * r + 4.0 * h * h) / 12.0;
                Vec3::new(across, 0.5 * m * r * r, across)
            }
            ColliderShape::Capsule { radius: r, half_height: h } => {
                // The cylinder and the two hemispheres (each about the centre: its own inertia
                // about its flat face, 2/5 m r^2, moved from its centroid 3r/8 off the face).
                let (mc, ms) = (self.density * pi * r * r * 2.0 * h, self.density * 4.0 / 3.0 * pi * r.powi(3));
                let axial = 0.5 * mc * r * r + 0.4 * ms * r * r;
                let across = mc * (3.0 * r * r + 4.0 * h * h) / 12.0 + ms * (0.4 * r * r + h * h + 0.75 * h * r);
                Vec3::new(across, axial, across)
            }
            ColliderShape::HalfSpace | ColliderShape::Mesh(_) => Vec3::ZERO,
        }
    }

    /// How far the shape reaches from its centre along the world direction `n` (unit).
    pub fn extent(&self, n: Vec3) -> f32 {
        let b = self.collider.rotation.inverse() * n;
        match self.collider.shape {
            ColliderShape::Cuboid { half_extents: e } => b.abs().dot(e),
            ColliderShape::Sphere { radius } => radius,
            ColliderShape::Capsule { radius, half_height } => radius + half_height * b.y.abs(),
            ColliderShape::Cylinder { radius, half_height } => half_height * b.y.abs() + radius * (1.0 - b.y * b.y).max(0.0).sqrt(),
            ColliderShape::HalfSpace | ColliderShape::Mesh(_) => 0.0,
        }
    }

    /// Advances the body by `dt` (s) under `force` (the fluid's force and torque about the centre,
    /// world frame, as the engines report it) and `gravity` (m/s^2): semi-implicit Euler on the
    /// velocity (with the gyroscopic term), then the pose; then the domain's walls (a body that
    /// crosses one is put back against it and its velocity into it removed). A non-finite force
    /// or step leaves the body as it is and returns `false`.
    pub fn integrate(&mut self, force: &ColliderForce, gravity: Vec3, dt: f32, domain: &FluidDomain) -> bool {
        if !(dt.is_finite() && dt > 0.0 && force.force.is_finite() && force.torque.is_finite()) {
            return false;
        }
        let m = self.mass();
        let c = &mut self.collider;
        c.linear_velocity += dt * (force.force / m + gravity);
        // The world inertia R I R^T and its inverse.
        let r = Mat3::from_quat(c.rotation);
        let world = r * Mat3::from_diagonal(self.inertia()) * r.transpose();
        let w = self.collider.angular_velocity;
        let dw = world.inverse() * (force.torque - w.cross(world * w));
        let c = &mut self.collider;
        c.angular_velocity += dt * dw;
        c.translation += dt * c.linear_velocity;
        c.rotation = (Quat::from_scaled_axis(dt * c.angular_velocity) * c.rotation).normalize();
        // The walls.
        for axis in 0..3 {
            let mut n = Vec3::ZERO;
            n[axis] = 1.0;
            let e = self.extent(n);
            let c = &mut self.collider;
            let (lo, hi) = (domain.min[axis] + e, domain.max[axis] - e);
            if c.translation[axis] < lo {
                c.translation[axis] = lo;
                c.linear_velocity[axis] = c.linear_velocity[axis].max(0.0);
            } else if c.translation[axis] > hi {
                c.translation[axis] = hi;
                c.linear_velocity[axis] = c.linear_velocity[axis].min(0.0);
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain() -> FluidDomain {
        FluidDomain::new(Vec3::ZERO, Vec3::ONE)
    }

    #[test]
    fn mass_inertia_and_extent_of_the_shapes() {
        let cube = FloatingBody::new(ColliderShape::Cuboid { half_extents: Vec3::new(0.1, 0.2, 0.3) }, Vec3::splat(0.5), 500.0);
        assert!((cube.mass() - 500.0 * 0.2 * 0.4 * 0.6).abs() < 1e-4);
        // A box's I_x = m (b^2 + c^2) / 12 with full sides b, c.
        assert!((cube.inertia().x - cube.mass() * (0.16 + 0.36) / 12.0).abs() < 1e-5);
        assert!((cube.extent(Vec3::Y) - 0.2).abs() < 1e-6);
        let mut turned = cube.clone();
        turned.collider.rotation = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        assert!((turned.extent(Vec3::Y) - 0.1).abs() < 1e-6, "a quarter turn about z puts x up");
        // A capsule of zero half height is a ball; its inertia too.
        let capsule = FloatingBody::new(ColliderShape::Capsule { radius: 0.1, half_height: 0.0 }, Vec3::splat(0.5), 1000.0);
        let ball = FloatingBody::new(ColliderShape::Sphere { radius: 0.1 }, Vec3::splat(0.5), 1000.0);
        assert!((capsule.mass() - ball.mass()).abs() < 1e-5 && (capsule.inertia() - ball.inertia()).length() < 1e-7);
        // A cylinder's: m r^2 / 2 about its axis.
        let cylinder = FloatingBody::new(ColliderShape::Cylinder { radius: 0.1, half_height: 0.2 }, Vec3::splat(0.5), 1000.0);
        assert!((cylinder.inertia().y - 0.5 * cylinder.mass() * 0.01).abs() < 1e-6);
        assert!((cylinder.extent(Vec3::X) - 0.1).abs() < 1e-6 && (cylinder.extent(Vec3::Y) - 0.2).abs() < 1e-6);
    }

    #[test]
    fn a_body_falls_spins_and_stops_at_the_floor() {
        let mut body = FloatingBody::new(ColliderShape::Cuboid { half_extents: Vec3::splat(0.05) }, Vec3::new(0.5, 0.5, 0.5), 400.0);
        let g = Vec3::new(0.0, -9.81, 0.0);
        // Free fall for 0.1 s: semi-implicit Euler, v exact, y within a step's error.
        let dt = 0.001;
        for _ in 0..100 {
            assert!(body.integrate(&ColliderForce::default(), g, dt, &domain()));
        }
        assert!((body.collider.linear_velocity.y + 0.981).abs() < 1e-4, "{}", body.collider.linear_velocity);
        assert!((body.collider.translation.y - (0.5 - 0.5 * 9.81 * 0.01)).abs() < 1e-3);
        // A torque about y spins it: omega = tau t / I.
        let torque = ColliderForce { force: Vec3::ZERO, torque: Vec3::new(0.0, 1e-3, 0.0) };
        let spin = FloatingBody { collider: PosedCollider::fixed(body.collider.shape.clone(), Vec3::splat(0.5)), ..body.clone() };
        let mut spun = spin.clone();
        for _ in 0..10 {
            spun.integrate(&torque, Vec3::ZERO, dt, &domain());
        }
        assert!((spun.collider.angular_velocity.y - 1e-3 * 0.01 / spin.inertia().y).abs() < 1e-3 * spun.collider.angular_velocity.y.abs());
        // Dropped onto the floor: it rests on it, never below.
        for _ in 0..2000 {
            body.integrate(&ColliderForce::default(), g, dt, &domain());
            assert!(body.collider.translation.y >= 0.05 - 1e-6);
        }
        assert!((body.collider.translation.y - 0.05).abs() < 1e-6 && body.collider.linear_velocity.y.abs() < 1e-6);
        // A NaN force is not taken.
        let before = body.clone();
        assert!(!body.integrate(&ColliderForce { force: Vec3::NAN, torque: Vec3::ZERO }, g, dt, &domain()));
        assert_eq!(body, before);
    }

    #[test]
    fn bad_bodies_are_refused_with_the_reason() {
        let bad = [
            (FloatingBody::new(ColliderShape::HalfSpace, Vec3::ZERO, 500.0), "half-space"),
            (FloatingBody::new(ColliderShape::Sphere { radius: 0.1 }, Vec3::ZERO, 0.0), "density"),
            (FloatingBody::new(ColliderShape::Sphere { radius: f32::NAN }, Vec3::ZERO, 500.0), "radius"),
        ];
        for (body, what) in bad {
            let e = body.validate().unwrap_err().to_string();
            assert!(e.contains(what), "{e}");
        }
        let mut scripted = FloatingBody::new(ColliderShape::Sphere { radius: 0.1 }, Vec3::ZERO, 500.0);
        scripted.collider.motion = Some(crate::collider::ColliderMotion::Oscillate { amplitude: Vec3::X, period: 1.0 });
        assert_eq!(scripted.validate(), Err(BodyError::Scripted));
    }
}
