//! **Collider geometry**: the solids the water flows around (analytic shapes and closed
//! triangle meshes, [`mesh`]), as signed distance
//! functions, their solid share of a particle's kernel support ([`PosedCollider::volume`]) and
//! its surface measures ([`PosedCollider::support_moments`]), validation, the contact projection
//! and the force they feel ([`ColliderForce`]). How they enter the DFSPH passes is
//! `docs/architecture.md` ("Colliders"). The CPU reference
//! ([`crate::reference::ReferenceSolver::set_colliders`]), the GPU engine
//! ([`crate::sim::engine::GpuSimulation::set_colliders`]) and the plugin
//! ([`crate::sim::collider_sync::FluidCollider`]) run them under the DFSPH solver; the weakly
//! compressible solver has no collider term.
//!
//! Each [`ColliderShape`] lives in its own frame (the origin at its centre, the axis of a capsule
//! or cylinder along `+y`, a half-space's solid below `y = 0`); a [`PosedCollider`] places it in
//! the world with a rotation and a translation and gives it a rigid velocity. Distances are signed:
//! positive outside the solid, negative inside; the normal points out of the solid.

use bevy::math::{Quat, Vec3};
use bevy::ecs::reflect::ReflectComponent;
use bevy::reflect::{std_traits::ReflectDefault, Reflect};
use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

use crate::kernel;

pub mod mesh;
pub use mesh::ColliderMesh;

/// The contact margin, as a share of the particle's `h`: a particle closer to a collider than
/// this is put back to it (the volume boundary's pressure keeps particles near `dx / 2 ~ 0.38 h`).
pub const CONTACT_MARGIN: f32 = 0.25;

/// The most pushes a contact with a mesh collider takes ([`PosedCollider::resolve`]; an analytic
/// shape takes one).
pub const MESH_PUSHES: u32 = 8;

/// Fixed-point units per newton (and per newton metre) of the GPU's force sums: each particle's
/// share is rounded to `1 / FORCE_SCALE` (about 1e-6 N) and summed exactly in 64 bits, so the
/// sum does not depend on the order the GPU adds in; a particle's share saturates at
/// `2^31 / FORCE_SCALE` (2,048 N: a 20 cm particle about 5 m deep). At 2^16 the 0.013 N on a
/// small half-submerged ball (the contract test's) was off by 0.4%.
pub const FORCE_SCALE: f32 = 1_048_576.0;

/// The fluid's force (N) and torque about the collider's translation (N m) on one collider over
/// the last step: the reaction to the volume boundary's pressure on each particle within its
/// support (both solves) and to the contacts (`docs/architecture.md`, "Colliders").
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq)]
pub struct ColliderForce {
    /// Force (N), world frame.
    pub force: Vec3,
    /// Torque about `PosedCollider::translation` (N m), world frame.
    pub torque: Vec3,
}

impl ColliderForce {
    /// Adds the force `f` applied at `at` for a collider at `centre`.
    pub fn add(&mut self, f: Vec3, at: Vec3, centre: Vec3) {
        self.force += f;
        self.torque += (at - centre).cross(f);
    }
}

/// How far inside a collider's surface its volume boundary begins, as a share of the particle's
/// `h`: the smoothed solid otherwise acts as if it were larger by about a quarter spacing all
/// round (the particles beside an edge push on it too). Measured on a held cube of 6.4 spacings
/// under water (CPU reference, fixed sampling, mean force over 0.6-1.0 s against rho0 g V): 1.22
/// at 0, 0.996 at 0.15, 0.83 at 0.3.
pub const BOUNDARY_OFFSET: f32 = 0.15;

/// The WGSL twin of this module: `GpuCollider`, `ColliderSet`, `collider_distance`,
/// `collider_velocity_at`, `collider_volume` (with `boundary_volume`, `ball_share`,
/// `slab_volume`), `collider_support_moments`, `collider_contain` and `collider_resolve`; it needs
/// the generated prelude and `common.wgsl`, and the including pass must bind a `ColliderSet` named
/// `colliders` (a mesh's grid is read from it): `sim::shader::with_colliders`.
pub const WGSL: &str = include_str!("../../shaders/collider.wgsl");

/// A solid in its own frame (m): an analytic shape or a closed triangle mesh.
#[derive(Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ColliderShape {
    /// A box of the given half extents.
    Cuboid {
        /// Half its size along x, y and z (m).
        half_extents: Vec3,
    },
    /// A ball.
    Sphere {
        /// Its radius (m).
        radius: f32,
    },
    /// The points within `radius` of the segment from `-half_height` to `half_height` on `y`.
    Capsule {
        /// Its radius (m).
        radius: f32,
        /// Half the length of its axis segment (m); 0 makes a ball.
        half_height: f32,
    },
    /// A flat-ended cylinder of axis `y`.
    Cylinder {
        /// Its radius (m).
        radius: f32,
        /// Half its height (m).
        half_height: f32,
    },
    /// Everything below the plane `y = 0` (a floor, a slope once rotated).
    HalfSpace,
    /// A closed triangle mesh (level geometry), read from its signed distance grid
    /// ([`ColliderMesh`]; checked when it is made).
    Mesh(ColliderMesh),
}

/// Why a collider was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum ColliderError {
    /// A size or a transform component is NaN or infinite.
    NotFinite {
        /// The field.
        field: &'static str,
    },
    /// A size that must be positive is not.
    NotPositive {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f32,
    },
    /// The rotation is not a unit quaternion (length off by more than 1e-3).
    NotARotation {
        /// The quaternion's length.
        length: f32,
    },
    /// A share (friction, restitution) outside `[0, 1]`.
    NotAShare {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f32,
    },
    /// The solid does not reach into the domain (it would do nothing).
    OutsideDomain,
    /// The solid (a half-space) covers the whole domain (no water could be in it).
    FillsDomain,
}

impl std::fmt::Display for ColliderError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotFinite { field } => write!(f, "collider {field} is not a finite number"),
            Self::NotPositive { field, value } => write!(f, "collider {field} must be positive, got {value}"),
            Self::NotARotation { length } => write!(f, "collider rotation must be a unit quaternion, its length is {length}"),
            Self::NotAShare { field, value } => write!(f, "collider {field} must be in [0, 1], got {value}"),
            Self::OutsideDomain => write!(f, "collider is wholly outside the domain"),
            Self::FillsDomain => write!(f, "collider covers the whole domain"),
        }
    }
}

impl std::error::Error for ColliderError {}

fn positive(field: &'static str, value: f32) -> Result<(), ColliderError> {
    if !value.is_finite() {
        Err(ColliderError::NotFinite { field })
    } else if value <= 0.0 {
        Err(ColliderError::NotPositive { field, value })
    } else {
        Ok(())
    }
}

impl ColliderShape {
    /// Refuses degenerate shapes: NaN or non-positive sizes (a capsule's `half_height` may be 0:
    /// a ball).
    pub fn validate(&self) -> Result<(), ColliderError> {
        match self {
            // A mesh was checked when it was made (ColliderMesh::new).
            Self::HalfSpace | Self::Mesh(_) => Ok(()),
            &Self::Cuboid { half_extents: e } => {
                positive("half_extents.x", e.x)?;
                positive("half_extents.y", e.y)?;
                positive("half_extents.z", e.z)
            }
            &Self::Sphere { radius } => positive("radius", radius),
            &Self::Capsule { radius, half_height } => {
                positive("radius", radius)?;
                if !half_height.is_finite() {
                    return Err(ColliderError::NotFinite { field: "half_height" });
                }
                if half_height < 0.0 {
                    return Err(ColliderError::NotPositive { field: "half_height", value: half_height });
                }
                Ok(())
            }
            &Self::Cylinder { radius, half_height } => {
                positive("radius", radius)?;
                positive("half_height", half_height)
            }
        }
    }

    /// The signed distance of `p` (in the shape's frame) and the outward unit normal of the
    /// nearest surface point (the gradient of the distance where it has one).
    pub fn distance(&self, p: Vec3) -> (f32, Vec3) {
        match *self {
            Self::Mesh(ref mesh) => mesh.sample(p),
            Self::Sphere { radius } => {
                let r = p.length();
                (r - radius, if r > 0.0 { p / r } else { Vec3::Y })
            }
            Self::Capsule { radius, half_height } => {
                let axis = Vec3::new(0.0, p.y.clamp(-half_height, half_height), 0.0);
                let q = p - axis;
                let r = q.length();
                (r - radius, if r > 0.0 { q / r } else { Vec3::X })
            }
            Self::Cuboid { half_extents } => {
                let q = p.abs() - half_extents;
                let outside = q.max(Vec3::ZERO);
                let len = outside.length();
                if len > 0.0 {
                    (len, outside * p.signum() / len)
                } else {
                    // Inside (or on a face): the nearest face is the axis with the largest q.
                    let axis = if q.x >= q.y && q.x >= q.z { 0 } else if q.y >= q.z { 1 } else { 2 };
                    let mut n = Vec3::ZERO;
                    n[axis] = if p[axis] < 0.0 { -1.0 } else { 1.0 };
                    (q[axis], n)
                }
            }
            Self::Cylinder { radius, half_height } => {
                let rho = (p.x * p.x + p.z * p.z).sqrt();
                let radial = if rho > 0.0 { Vec3::new(p.x / rho, 0.0, p.z / rho) } else { Vec3::X };
                let cap = Vec3::new(0.0, if p.y < 0.0 { -1.0 } else { 1.0 }, 0.0);
                let (qr, qy) = (rho - radius, p.y.abs() - half_height);
                if qr > 0.0 && qy > 0.0 {
                    let len = (qr * qr + qy * qy).sqrt();
                    (len, (radial * qr + cap * qy) / len)
                } else if qr > qy {
                    (qr, radial)
                } else {
                    (qy, cap)
                }
            }
            Self::HalfSpace => (p.y, Vec3::Y),
        }
    }
}

/// A shape placed in the world, with the rigid velocity of its motion and its contact
/// parameters. `friction` and `restitution` act on the particle's velocity relative to the
/// solid's, as the domain walls' do (`SphParams::wall_friction`, `wall_restitution`).
/// In a scene file only `shape` and `translation` are required.
#[derive(Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosedCollider {
    /// The solid in its own frame.
    pub shape: ColliderShape,
    /// The frame's rotation in the world (applied first; default none).
    #[serde(default)]
    pub rotation: Quat,
    /// The frame's origin in the world (m).
    pub translation: Vec3,
    /// The solid's velocity at `translation` (m/s; default 0).
    #[serde(default)]
    pub linear_velocity: Vec3,
    /// The solid's angular velocity about `translation` (rad/s; default 0).
    #[serde(default)]
    pub angular_velocity: Vec3,
    /// Share of the tangential relative velocity removed at a contact, in `[0, 1]` (0, the
    /// default: slip).
    #[serde(default)]
    pub friction: f32,
    /// Share of the normal relative velocity kept, reversed, at a contact, in `[0, 1]` (default 0).
    #[serde(default)]
    pub restitution: f32,
    /// A scripted motion in simulated time (a paddle; default none): the pose and velocity at
    /// time `t` are [`PosedCollider::at_time`]'s. The engines take posed colliders; the runner
    /// and the plugin ([`FluidColliderPath`](crate::sim::collider_sync::FluidColliderPath)) pose
    /// a moving one before each step or frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<ColliderMotion>,
}

/// How the GPU moves a collider through the steps between two posings, when the host asks it to
/// ([`GpuSimulation::set_collider_extrapolation`](crate::sim::engine::GpuSimulation::set_collider_extrapolation);
/// the plugin poses its colliders once a frame). As a component beside a
/// [`FluidCollider`](crate::sim::collider_sync::FluidCollider) it sets that collider's mode;
/// without one it is [`PoseExtrapolation::FromFirstStep`].
#[derive(bevy::ecs::component::Component, Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[reflect(Component, Default)]
pub enum PoseExtrapolation {
    /// The pose is where the collider is at the first step after it was posed (or anchored),
    /// and it moves on from there along its velocity ([`PosedCollider::advanced`] by the time
    /// since): a kinematic solid that the app moves each frame, whose pose is the app's present.
    #[default]
    FromFirstStep,
    /// The pose is where the collider is at a simulated time the host gives
    /// ([`GpuSimulation::set_collider_extrapolations`](crate::sim::engine::GpuSimulation::set_collider_extrapolations)),
    /// and it moves on from there: a motion scripted in the fluid's time that the plugin poses at
    /// the latest readback's `FluidStats::time`, which lags the GPU and stands between
    /// readbacks (a [`FluidColliderPath`](crate::sim::collider_sync::FluidColliderPath) has it).
    FromTime,
    /// Held at its pose through the steps: a dynamic body whose pose an integrator coupled to the
    /// fluid's forces sets (a [`FluidFloatingBody`](crate::sim::collider_sync::FluidFloatingBody)
    /// has it, the `avian` feature gives it to dynamic rigid bodies). Carried on along a velocity
    /// that the fluid's reply has not yet changed, such a body feeds back: an avian cube of half
    /// the water's density, carried on over the readbacks (every 4 frames of 16 steps), bounced
    /// out of the water where held it floats half submerged (`avian_bodies_float_and_sink_in_the_water`).
    Held,
}

/// A collider's scripted motion in simulated time (scene files, [`PosedCollider::motion`]).
#[derive(Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ColliderMotion {
    /// Back and forth: the translation plus `amplitude sin(2 pi t / period)`.
    Oscillate {
        /// The largest displacement (m).
        amplitude: Vec3,
        /// One full swing (s, > 0).
        period: f32,
    },
}

impl ColliderMotion {
    /// The displacement from the rest pose and the velocity at simulated time `t` (s).
    pub fn at(&self, t: f64) -> (Vec3, Vec3) {
        match *self {
            ColliderMotion::Oscillate { amplitude, period } => {
                let w = std::f64::consts::TAU / period as f64;
                let (sin, cos) = (w * t).sin_cos();
                (amplitude * sin as f32, amplitude * (w * cos) as f32)
            }
        }
    }

    /// A finite amplitude and a positive period.
    pub fn validate(&self) -> Result<(), ColliderError> {
        match *self {
            ColliderMotion::Oscillate { amplitude, period } => {
                if !amplitude.is_finite() {
                    return Err(ColliderError::NotFinite { field: "motion amplitude" });
                }
                positive("motion period", period)
            }
        }
    }
}

impl PosedCollider {
    /// A still shape at `translation`, unrotated, slipping, without rebound.
    pub fn fixed(shape: ColliderShape, translation: Vec3) -> Self {
        Self { shape, rotation: Quat::IDENTITY, translation, linear_velocity: Vec3::ZERO, angular_velocity: Vec3::ZERO, friction: 0.0, restitution: 0.0, motion: None }
    }

    /// Whether the solid reaches into the box `[min, max]` (the domain) without covering it:
    /// [`ColliderError::OutsideDomain`] when its bounding ball (a half-space: its plane) misses
    /// the box, [`ColliderError::FillsDomain`] when a half-space holds every corner.
    pub fn check_domain(&self, min: Vec3, max: Vec3) -> Result<(), ColliderError> {
        if let ColliderShape::HalfSpace = self.shape {
            let corners = (0..8).map(|k| Vec3::new([min.x, max.x][k & 1], [min.y, max.y][(k >> 1) & 1], [min.z, max.z][k >> 2]));
            let d: Vec<f32> = corners.map(|c| self.distance(c).0).collect();
            if d.iter().all(|&d| d > 0.0) {
                return Err(ColliderError::OutsideDomain);
            }
            if d.iter().all(|&d| d < 0.0) {
                return Err(ColliderError::FillsDomain);
            }
            return Ok(());
        }
        let gap = (min - self.translation).max(self.translation - max).max(Vec3::ZERO).length();
        if gap > self.bounding_radius() {
            return Err(ColliderError::OutsideDomain);
        }
        Ok(())
    }

    /// The radius of a ball about the translation that holds the shape (0 for a half-space).
    pub fn bounding_radius(&self) -> f32 {
        match self.shape {
            ColliderShape::Cuboid { half_extents } => half_extents.length(),
            ColliderShape::Sphere { radius } => radius,
            ColliderShape::Capsule { radius, half_height } => radius + half_height,
            ColliderShape::Cylinder { radius, half_height } => (radius * radius + half_height * half_height).sqrt(),
            ColliderShape::HalfSpace => 0.0,
            ColliderShape::Mesh(ref mesh) => mesh.bounding_radius(),
        }
    }

    /// The fastest a point of the solid's surface moves (m/s): `|v| + |omega| R` with `R` the
    /// shape's bounding radius about its centre (a half-space's rotation is not counted: it has
    /// no bound). The DFSPH time step keeps it, like the particles' speed, under `C h_min / dt`
    /// (`docs/architecture.md`, "Colliders"). Same `f32` operations as `collider_surface_speed`
    /// in `shaders/collider.wgsl`.
    pub fn surface_speed(&self) -> f32 {
        self.linear_velocity.length() + self.angular_velocity.length() * self.bounding_radius()
    }

    /// The collider at simulated time `t` (s): its [`motion`](Self::motion)'s displacement added
    /// to the translation and its velocity to `linear_velocity`; itself when it has none.
    pub fn at_time(&self, t: f64) -> Self {
        match self.motion {
            Some(m) => {
                let (offset, velocity) = m.at(t);
                Self { translation: self.translation + offset, linear_velocity: self.linear_velocity + velocity, ..self.clone() }
            }
            None => self.clone(),
        }
    }

    /// The collider moved on along its own velocities for `age` seconds: the translation by
    /// `linear_velocity age`, the rotation by `|angular_velocity| age` about the world axis of
    /// `angular_velocity` (applied after the current rotation), the velocities kept. What the GPU
    /// steps use between two posings when the host asks for it
    /// ([`GpuSimulation::set_collider_extrapolation`](crate::sim::engine::GpuSimulation::set_collider_extrapolation);
    /// the plugin's mode): `collider_advanced` in `shaders/collider.wgsl`, the same operations in
    /// `f32` (the device's `sin` and `cos` may differ in the last bits).
    /// `age <= 0` (or NaN) gives the collider as it is.
    pub fn advanced(&self, age: f32) -> Self {
        // NaN gives the collider unchanged.
        if age.is_nan() || age <= 0.0 {
            return self.clone();
        }
        let mut out = self.clone();
        out.translation = self.translation + self.linear_velocity * age;
        let w = self.angular_velocity.length();
        if w > 0.0 {
            let half = 0.5 * w * age;
            let axis = self.angular_velocity * (half.sin() / w);
            let turn = Quat::from_xyzw(axis.x, axis.y, axis.z, half.cos());
            out.rotation = (turn * self.rotation.normalize()).normalize();
        }
        out
    }

    /// The shape's checks, and a finite transform with a unit rotation, finite velocities, and
    /// friction and restitution in `[0, 1]`.
    pub fn validate(&self) -> Result<(), ColliderError> {
        self.shape.validate()?;
        let finite = [
            ("translation", self.translation.is_finite()),
            ("rotation", self.rotation.is_finite()),
            ("linear_velocity", self.linear_velocity.is_finite()),
            ("angular_velocity", self.angular_velocity.is_finite()),
            ("friction", self.friction.is_finite()),
            ("restitution", self.restitution.is_finite()),
        ];
        if let Some((field, _)) = finite.iter().find(|(_, ok)| !ok) {
            return Err(ColliderError::NotFinite { field });
        }
        let length = self.rotation.length();
        if (length - 1.0).abs() > 1e-3 {
            return Err(ColliderError::NotARotation { length });
        }
        for (field, value) in [("friction", self.friction), ("restitution", self.restitution)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(ColliderError::NotAShare { field, value });
            }
        }
        if let Some(m) = &self.motion {
            m.validate()?;
        }
        Ok(())
    }

    /// The signed distance of the world point `x` and the outward normal, in the world.
    pub fn distance(&self, x: Vec3) -> (f32, Vec3) {
        let (d, n) = self.shape.distance(self.rotation.inverse() * (x - self.translation));
        (d, self.rotation * n)
    }

    /// The solid's share of the kernel support of a particle at `x` with smoothing length `h`,
    /// `V` (dimensionless, 0 beyond `2h`, 1 deep inside), and its gradient `dV/dx` (1/m): the
    /// volume boundary's `rho0 V` and `rho0 grad V` (`docs/architecture.md`, "Colliders").
    ///
    /// The boundary begins [`BOUNDARY_OFFSET`] `h` inside the surface (never past the centre or
    /// the mid-plane: a thin plate keeps a share of zero or more). From
    /// [`kernel::boundary_volume`] (exact for a plane) and [`kernel::ball_share`] (exact for a
    /// ball, the sphere's): a capsule and a half-space take the plane through the nearest surface
    /// point; a cuboid is the product of
    /// its three slabs' shares (each exact: `V+ + V- - 1`), a cylinder of its radial share and its
    /// slab along the axis. A product is exact on a face and at an edge (a quarter of the
    /// support at a right-angled edge, by symmetry, where the nearest plane would count a half
    /// and overfill the corner's water: the solve would never reach rest density there).
    pub fn volume(&self, x: Vec3, h: f32) -> (f32, Vec3) {
        let p = self.rotation.inverse() * (x - self.translation);
        let o = BOUNDARY_OFFSET * h;
        // The share within the slab |p_k| < e (pulled in by o, at most to its mid-plane) and its
        // derivative along p_k.
        let slab = |pk: f32, e: f32| {
            let e = (e - o).max(0.0);
            let (vp, dp) = kernel::boundary_volume(pk - e, h);
            let (vm, dm) = kernel::boundary_volume(-pk - e, h);
            (vp + vm - 1.0, dp - dm)
        };
        let (v, g) = match self.shape {
            ColliderShape::Mesh(_) => {
                // The plane through the nearest surface point, as the half-space.
                let (d, n) = self.shape.distance(p);
                let (v, dv) = kernel::boundary_volume(d + o, h);
                (v, dv * n)
            }
            ColliderShape::Cuboid { half_extents: e } => {
                let (ax, dx) = slab(p.x, e.x);
                let (ay, dy) = slab(p.y, e.y);
                let (az, dz) = slab(p.z, e.z);
                (ax * ay * az, Vec3::new(dx * ay * az, ax * dy * az, ax * ay * dz))
            }
            ColliderShape::Cylinder { radius, half_height } => {
                let r = (p.x * p.x + p.z * p.z).sqrt();
                let radial = if r > 0.0 { Vec3::new(p.x / r, 0.0, p.z / r) } else { Vec3::X };
                let (ar, dr) = kernel::boundary_volume(r - (radius - o).max(0.0), h);
                let (ay, dy) = slab(p.y, half_height);
                (ar * ay, dr * ay * radial + Vec3::new(0.0, ar * dy, 0.0))
            }
            ColliderShape::Sphere { radius } => {
                let r = p.length();
                let (v, dv) = kernel::ball_share(r, (radius - o).max(0.0), h);
                (v, dv * if r > 0.0 { p / r } else { Vec3::Y })
            }
            ColliderShape::Capsule { radius, .. } => {
                let (d, n) = self.shape.distance(p);
                let (v, dv) = kernel::boundary_volume(d + o.min(radius), h);
                (v, dv * n)
            }
            ColliderShape::HalfSpace => {
                let (d, n) = self.shape.distance(p);
                let (v, dv) = kernel::boundary_volume(d + o, h);
                (v, dv * n)
            }
        };
        (v, self.rotation * g)
    }

    /// The solid's volume within the ball of `radius` about `x` (m^3) and its first moment
    /// `integral (y - x) dy` over that part (m^4), the solid taken as the half-space beyond the
    /// nearest surface point: what the surface measures (Eq 8's centre offset, the neighbour
    /// mass) count of the solid as if it were water at rest density, so that water touching a
    /// solid is not taken for a free surface (and split) for lack of neighbours there.
    ///
    /// For a plane at signed distance `t` within the ball: the cap's volume is
    /// `pi (R - t)^2 (2R + t) / 3` and its moment `pi (R^2 - t^2)^2 / 4` along `-n`.
    pub fn support_moments(&self, x: Vec3, radius: f32) -> (f32, Vec3) {
        let (d, n) = self.distance(x);
        if d >= radius {
            return (0.0, Vec3::ZERO);
        }
        let t = d.max(-radius);
        let pi = std::f32::consts::PI;
        let volume = pi * (radius - t) * (radius - t) * (2.0 * radius + t) / 3.0;
        let moment = -(pi * 0.25 * (radius * radius - t * t) * (radius * radius - t * t)) * n;
        (volume, moment)
    }

    /// The solid's velocity at the world point `x`.
    pub fn velocity_at(&self, x: Vec3) -> Vec3 {
        self.linear_velocity + self.angular_velocity.cross(x - self.translation)
    }

    /// `x` moved along the normal to `margin` outside the solid if it is closer (a new particle,
    /// a split child, placed next to it).
    pub fn contain(&self, x: Vec3, margin: f32) -> Vec3 {
        let (d, n) = self.distance(x);
        if d < margin {
            self.push_out(x + (margin - d) * n, n, margin).0
        } else {
            x
        }
    }

    /// After the first push out of the solid: a mesh's grid distance is not exact deep inside
    /// (its gradient blends directions near the medial surfaces), so a mesh collider pushes
    /// again, up to [`MESH_PUSHES`] times in all, while `x` is still closer than `margin`; an
    /// analytic shape's distance is exact and it is left as it is. Takes the first push's `x`
    /// and normal `n`; returns `x` and the normal of the last push (`collider_push_out`).
    fn push_out(&self, mut x: Vec3, mut n: Vec3, margin: f32) -> (Vec3, Vec3) {
        if let ColliderShape::Mesh(_) = self.shape {
            for _ in 1..MESH_PUSHES {
                let (d, normal) = self.distance(x);
                if d >= margin {
                    break;
                }
                x += (margin - d) * normal;
                n = normal;
            }
        }
        (x, n)
    }

    /// A contact after integration: a particle closer to the solid than `margin` (or inside it)
    /// is moved along the normal to `margin` outside; if it moves into the solid relative to the
    /// solid's motion, that normal relative velocity is reversed and scaled by the restitution
    /// and the tangential one damped by the friction. Returns whether it moved the particle.
    pub fn resolve(&self, x: &mut Vec3, v: &mut Vec3, margin: f32) -> bool {
        let (d, n) = self.distance(*x);
        if d >= margin {
            return false;
        }
        let (pushed, n) = self.push_out(*x + (margin - d) * n, n, margin);
        *x = pushed;
        let solid = self.velocity_at(*x);
        let relative = *v - solid;
        let vn = relative.dot(n);
        if vn < 0.0 {
            let tangential = relative - vn * n;
            *v = solid + tangential * (1.0 - self.friction) - self.restitution * vn * n;
        }
        true
    }
}

/// The GPU mirror of a [`PosedCollider`] (WGSL `GpuCollider`, field by field; 80 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCollider {
    /// `rotation` as `x, y, z, w`.
    pub rotation: [f32; 4],
    /// `translation`.
    pub translation: [f32; 3],
    /// The shape: 0 cuboid, 1 sphere, 2 capsule, 3 cylinder, 4 half-space, 5 mesh.
    pub kind: u32,
    /// The cuboid's half extents; the radius in `x` and the half height in `y` otherwise (a
    /// mesh: its bounding radius in `x`).
    pub size: [f32; 3],
    /// `friction`.
    pub friction: f32,
    /// `linear_velocity`.
    pub linear_velocity: [f32; 3],
    /// `restitution`.
    pub restitution: f32,
    /// `angular_velocity`.
    pub angular_velocity: [f32; 3],
    /// A mesh's first word in `ColliderSet::sdf` (its grid's header, [`mesh::MESH_HEADER_WORDS`]);
    /// 0 for the analytic shapes. Set by `GpuColliders::set`, which places the grids.
    pub sdf_offset: u32,
}

impl From<&PosedCollider> for GpuCollider {
    fn from(c: &PosedCollider) -> Self {
        let (kind, size) = match &c.shape {
            ColliderShape::Mesh(mesh) => (5, Vec3::new(mesh.bounding_radius(), 0.0, 0.0)),
            &ColliderShape::Cuboid { half_extents } => (0, half_extents),
            &ColliderShape::Sphere { radius } => (1, Vec3::new(radius, 0.0, 0.0)),
            &ColliderShape::Capsule { radius, half_height } => (2, Vec3::new(radius, half_height, 0.0)),
            &ColliderShape::Cylinder { radius, half_height } => (3, Vec3::new(radius, half_height, 0.0)),
            ColliderShape::HalfSpace => (4, Vec3::ZERO),
        };
        Self {
            // validate() accepts a rotation within 1e-3 of unit length: the GPU gets it exact.
            rotation: c.rotation.normalize().to_array(),
            translation: c.translation.to_array(),
            kind,
            size: size.to_array(),
            friction: c.friction,
            linear_velocity: c.linear_velocity.to_array(),
            restitution: c.restitution,
            angular_velocity: c.angular_velocity.to_array(),
            sdf_offset: 0,
        }
    }
}

#[cfg(test)]
mod tests;
