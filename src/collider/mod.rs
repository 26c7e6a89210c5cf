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
use bevy::reflect::Reflect;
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
mod tests {
    use super::*;

    /// A closed triangular prism (a ramp): the triangle (-0.1, -0.05), (0.1, -0.05), (-0.1, 0.08)
    /// in x-y, from z = -0.07 to 0.07; its grid at a 1 cm cell.
    pub(crate) fn prism() -> ColliderMesh {
        let tri = [(-0.1, -0.05), (0.1, -0.05), (-0.1, 0.08)];
        let vertices = [-0.07f32, 0.07].iter().flat_map(|&z| tri.iter().map(move |&(x, y)| Vec3::new(x, y, z))).collect();
        // Caps (0 1 2) and (3 5 4), then each side quad as two triangles.
        let mut triangles = vec![[0, 2, 1], [3, 4, 5]];
        for (a, b) in [(0u32, 1u32), (1, 2), (2, 0)] {
            triangles.push([a, b, b + 3]);
            triangles.push([a, b + 3, a + 3]);
        }
        ColliderMesh::new(crate::sdf::TriangleMesh { vertices, triangles }, 0.01).unwrap_or_else(|e| panic!("{e}"))
    }

    fn shapes() -> [ColliderShape; 5] {
        [
            ColliderShape::Cuboid { half_extents: Vec3::new(0.1, 0.05, 0.2) },
            ColliderShape::Sphere { radius: 0.1 },
            ColliderShape::Capsule { radius: 0.05, half_height: 0.1 },
            ColliderShape::Cylinder { radius: 0.08, half_height: 0.05 },
            ColliderShape::HalfSpace,
        ]
    }

    /// A deterministic spread of points around the origin.
    fn points() -> impl Iterator<Item = Vec3> {
        (0..400u32).map(|i| {
            let f = |k: u32| ((i.wrapping_mul(2_654_435_761).wrapping_add(k * 40_503) % 10_007) as f32 / 10_007.0) * 0.6 - 0.3;
            Vec3::new(f(1), f(2), f(3))
        })
    }

    #[test]
    fn distances_match_known_points_and_their_gradient_is_the_normal() {
        let cases: [(ColliderShape, Vec3, f32); 9] = [
            (shapes()[0].clone(), Vec3::new(0.3, 0.0, 0.0), 0.2),
            (shapes()[0].clone(), Vec3::new(0.0, 0.01, 0.0), -0.04),
            (shapes()[0].clone(), Vec3::new(0.13, 0.09, 0.0), 0.05),
            (shapes()[1].clone(), Vec3::new(0.0, 0.0, -0.25), 0.15),
            (shapes()[2].clone(), Vec3::new(0.0, 0.2, 0.0), 0.05),
            (shapes()[2].clone(), Vec3::new(0.03, 0.05, 0.0), -0.02),
            (shapes()[3].clone(), Vec3::new(0.0, 0.0, 0.1), 0.02),
            (shapes()[3].clone(), Vec3::new(0.0, -0.08, 0.0), 0.03),
            (shapes()[4].clone(), Vec3::new(5.0, -0.3, 2.0), -0.3),
        ];
        for (shape, p, d) in cases {
            assert!((shape.distance(p).0 - d).abs() < 1e-6, "{shape:?} at {p}: {} instead of {d}", shape.distance(p).0);
        }
        // The normal is a unit vector and, away from edges and medial surfaces, the gradient.
        let e = 1e-4;
        for shape in shapes() {
            for p in points() {
                let (d, n) = shape.distance(p);
                assert!((n.length() - 1.0).abs() < 1e-5, "{shape:?} at {p}: |n| = {}", n.length());
                let grad = Vec3::new(
                    shape.distance(p + Vec3::X * e).0 - shape.distance(p - Vec3::X * e).0,
                    shape.distance(p + Vec3::Y * e).0 - shape.distance(p - Vec3::Y * e).0,
                    shape.distance(p + Vec3::Z * e).0 - shape.distance(p - Vec3::Z * e).0,
                ) / (2.0 * e);
                // Where the gradient is a unit vector the function is smooth there; compare.
                if (grad.length() - 1.0).abs() < 1e-2 {
                    assert!((grad - n).length() < 2e-2, "{shape:?} at {p} (d {d}): gradient {grad}, normal {n}");
                }
            }
        }
    }

    #[test]
    fn a_posed_collider_measures_in_its_own_frame() {
        let rotation = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let c = PosedCollider { rotation, ..PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.3, 0.1, 0.1) }, Vec3::new(1.0, 0.0, 0.0)) };
        // Rotated a quarter turn about z, the long axis points along world y.
        let (d, n) = c.distance(Vec3::new(1.0, 0.5, 0.0));
        assert!((d - 0.2).abs() < 1e-5 && (n - Vec3::Y).length() < 1e-5, "{d} {n}");
        let (d, n) = c.distance(Vec3::new(1.3, 0.0, 0.0));
        assert!((d - 0.2).abs() < 1e-5 && (n - Vec3::X).length() < 1e-5, "{d} {n}");
    }

    #[test]
    fn a_contact_puts_the_particle_outside_and_reflects_the_relative_velocity() {
        let mut c = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.1 }, Vec3::ZERO);
        c.linear_velocity = Vec3::new(1.0, 0.0, 0.0);
        c.restitution = 0.5;
        c.friction = 0.25;
        // Inside the moving ball, moving slower than it along +x (into it, relative to it).
        let (mut x, mut v) = (Vec3::new(0.09, 0.0, 0.0), Vec3::new(0.2, 0.4, 0.0));
        assert!(c.resolve(&mut x, &mut v, 0.001));
        assert!((c.distance(x).0 - 0.001).abs() < 1e-6, "at {x}");
        // Relative velocity (-0.8, 0.4, 0): normal -0.8 -> +0.4, tangential 0.4 -> 0.3.
        assert!((v - Vec3::new(1.0 + 0.4, 0.3, 0.0)).length() < 1e-5, "{v}");
        // Outside and moving away: untouched.
        let (mut x2, mut v2) = (Vec3::new(0.3, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0));
        assert!(!c.resolve(&mut x2, &mut v2, 0.001));
        assert_eq!((x2, v2), (Vec3::new(0.3, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0)));
        // Every point of a cloud ends outside every shape, whichever way it moved.
        for shape in shapes().into_iter().chain([ColliderShape::Mesh(prism())]) {
            let c = PosedCollider { rotation: Quat::from_rotation_x(0.4), ..PosedCollider::fixed(shape.clone(), Vec3::new(0.01, 0.02, 0.0)) };
            for p in points() {
                let (mut x, mut v) = (p, Vec3::new(0.0, -1.0, 0.0));
                c.resolve(&mut x, &mut v, 0.002);
                assert!(c.distance(x).0 >= 0.002 - 1e-5, "{shape:?}: {p} -> {x} at {}", c.distance(x).0);
                assert!(v.is_finite());
            }
        }
    }

    #[test]
    fn degenerate_colliders_are_refused_with_the_field_named() {
        let bad = [
            (ColliderShape::Sphere { radius: 0.0 }, "radius"),
            (ColliderShape::Sphere { radius: f32::NAN }, "radius"),
            (ColliderShape::Cuboid { half_extents: Vec3::new(0.1, -0.1, 0.1) }, "half_extents.y"),
            (ColliderShape::Capsule { radius: 0.1, half_height: -1.0 }, "half_height"),
            (ColliderShape::Cylinder { radius: 0.1, half_height: 0.0 }, "half_height"),
        ];
        for (shape, field) in bad {
            let e = shape.validate().unwrap_err();
            assert!(e.to_string().contains(field), "{shape:?}: {e}");
        }
        assert!(ColliderShape::Capsule { radius: 0.1, half_height: 0.0 }.validate().is_ok());
        let mut c = PosedCollider::fixed(ColliderShape::HalfSpace, Vec3::ZERO);
        assert!(c.validate().is_ok());
        c.translation.x = f32::INFINITY;
        assert!(c.validate().unwrap_err().to_string().contains("translation"));
        c.translation.x = 0.0;
        c.rotation = Quat::from_xyzw(0.0, 0.0, 0.0, 2.0);
        assert!(matches!(c.validate(), Err(ColliderError::NotARotation { .. })));
        c.rotation = Quat::IDENTITY;
        c.friction = 1.5;
        assert!(c.validate().unwrap_err().to_string().contains("friction"));
    }

    /// The solid's share of the support against a fine lattice sum of the kernel over the solid:
    /// exact on faces and at edges, close everywhere within the support; its gradient is the
    /// share's finite difference.
    #[test]
    fn the_solid_share_matches_a_lattice_integral() {
        let h = 0.01;
        // h / 20: the faces, pulled in by BOUNDARY_OFFSET h, lie on cell boundaries.
        let dy = h / 20.0;
        let reach = (kernel::SUPPORT * h / dy).ceil() as i32;
        let integral = |c: &PosedCollider, x: Vec3| {
            let mut sum = 0.0f64;
            for i in -reach..=reach {
                for j in -reach..=reach {
                    for k in -reach..=reach {
                        let y = x + dy * Vec3::new(i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5);
                        // The volume boundary begins BOUNDARY_OFFSET h inside the surface.
                        if c.distance(y).0 < -BOUNDARY_OFFSET * h {
                            sum += kernel::kernel((y - x).length(), h) as f64;
                        }
                    }
                }
            }
            (sum * (dy as f64).powi(3)) as f32
        };
        let cube = PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.05, 0.03, 0.04) }, Vec3::ZERO);
        let cylinder = PosedCollider::fixed(ColliderShape::Cylinder { radius: 0.04, half_height: 0.03 }, Vec3::ZERO);
        let ball = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.04 }, Vec3::ZERO);
        // Thinner than the offset: the boundary collapses to nothing, never below zero.
        let plate = PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.001, 0.05, 0.05) }, Vec3::ZERO);
        let e = 0.005;
        // (collider, point, what, tolerance)
        let cases = [
            (&cube, Vec3::new(0.05 + e, 0.0, 0.0), "cuboid face, outside", 2e-3),
            (&cube, Vec3::new(0.05 - e, 0.0, 0.0), "cuboid face, inside", 2e-3),
            (&cube, Vec3::new(0.05, 0.03, 0.0), "cuboid edge", 2e-3),
            (&cube, Vec3::new(0.05 + e, 0.03 + e, 0.0), "cuboid beyond an edge", 1e-2),
            (&cube, Vec3::new(0.05 + e, 0.03 - e, 0.0), "cuboid beside an edge", 1e-2),
            (&cube, Vec3::new(0.05, 0.03, 0.04), "cuboid corner", 2e-3),
            (&cube, Vec3::new(0.05 + e, 0.03 + e, 0.04 + e), "cuboid beyond a corner", 1e-2),
            (&cylinder, Vec3::new(0.04 + e, 0.0, 0.0), "cylinder side (curvature uncorrected)", 2e-2),
            (&cylinder, Vec3::new(0.04, 0.03, 0.0), "cylinder rim", 2e-2),
            (&cylinder, Vec3::new(0.0, 0.03 + e, 0.0), "cylinder cap", 2e-3),
            (&ball, Vec3::new(0.04 + e, 0.0, 0.0), "sphere", 4e-3),
            (&ball, Vec3::new(0.04 - e, 0.0, 0.0), "sphere, inside", 4e-3),
            (&ball, Vec3::new(0.0, 0.0, 0.005), "sphere, deep inside", 4e-3),
            (&plate, Vec3::new(0.004, 0.0, 0.0), "plate thinner than the offset", 1e-6),
        ];
        for (c, x, what, tolerance) in cases {
            let (v, g) = c.volume(x, h);
            let lattice = integral(c, x);
            println!("{what}: share {v:.4}, lattice {lattice:.4}");
            assert!((v - lattice).abs() < tolerance, "{what}: share {v} vs lattice {lattice}");
            let step = 1e-4;
            for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
                let fd = (c.volume(x + step * axis, h).0 - c.volume(x - step * axis, h).0) / (2.0 * step);
                assert!((fd - g.dot(axis)).abs() < 1e-2 * g.length().max(1.0), "{what}: gradient {g} vs difference {fd} along {axis}");
            }
        }
        // The surface measures' solid volume and moment within the support ball, on a face.
        for x in [Vec3::new(0.05 + e, 0.0, 0.0), Vec3::new(0.05 - e, 0.0, 0.0), Vec3::new(0.05 + 1.8 * h, 0.0, 0.0)] {
            let radius = kernel::SUPPORT * h;
            let (mut volume, mut moment) = (0.0f64, Vec3::ZERO);
            for i in -reach..=reach {
                for j in -reach..=reach {
                    for k in -reach..=reach {
                        let y = x + dy * Vec3::new(i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5);
                        if (y - x).length() < radius && cube.distance(y).0 < 0.0 {
                            volume += (dy as f64).powi(3);
                            moment += dy.powi(3) * (y - x);
                        }
                    }
                }
            }
            let (v, m) = cube.support_moments(x, radius);
            println!("support moments at {x}: {v:.3e} m^3 / {m} vs lattice {volume:.3e} / {moment}");
            assert!((v as f64 - volume).abs() < 0.02 * radius.powi(3) as f64, "volume {v} vs {volume}");
            assert!((m - moment).length() < 0.02 * radius.powi(4), "moment {m} vs {moment}");
        }
        // Beyond the support nothing; deep inside everything.
        assert_eq!(cube.volume(Vec3::new(0.05 + 2.0 * h, 0.0, 0.0), h), (0.0, Vec3::ZERO));
        assert_eq!(cube.volume(Vec3::ZERO, h).0, 1.0);
    }

    #[test]
    fn the_wgsl_twin_measures_as_the_cpu_does() {
        // Every shape, posed and moving, at a cloud of points with several h: the GPU's distance,
        // normal, solid velocity, boundary volume and solid share against this module and kernel.rs.
        use crate::sim::context::GpuContext;
        let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
        // The analytic shapes and two meshes (the prism twice: one grid placed once).
        let mut all: Vec<ColliderShape> = shapes().to_vec();
        all.push(ColliderShape::Mesh(prism()));
        all.push(ColliderShape::Mesh(ColliderMesh::new(crate::sdf::TriangleMesh::cuboid(Vec3::new(0.05, 0.1, 0.07)), 0.015).unwrap()));
        all.push(all[5].clone());
        let colliders: Vec<PosedCollider> = all
            .into_iter()
            .enumerate()
            .map(|(k, shape)| PosedCollider {
                rotation: Quat::from_euler(bevy::math::EulerRot::XYZ, 0.3 * k as f32, 0.7, -0.2 * k as f32),
                linear_velocity: Vec3::new(0.5, -0.2, 0.1 * k as f32),
                angular_velocity: Vec3::new(0.0, 2.0, 1.0),
                ..PosedCollider::fixed(shape, Vec3::new(0.02 * k as f32, -0.01, 0.03))
            })
            .collect();
        let points: Vec<[f32; 4]> = points().enumerate().map(|(i, p)| [p.x, p.y, p.z, 0.004 + 0.002 * (i % 5) as f32]).collect();
        let mut set = crate::sim::colliders::GpuColliders::new(&ctx);
        assert!(set.set(&ctx, &colliders).unwrap_or_else(|e| panic!("{e}")), "the grids outgrow the empty buffer");
        let probe = r#"
@group(0) @binding(0) var<storage, read> colliders: ColliderSet;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out: array<vec4<f32>>;
@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lid: u32) {
    let np = arrayLength(&points);
    let total = np * colliders.count;
    for (var i = lid; i < total; i += 256u) {
        let p = points[i % np];
        let c = colliders.items[i / np];
        out[6u * i] = collider_distance(c, p.xyz);
        out[6u * i + 1u] = vec4<f32>(collider_velocity_at(c, p.xyz), 0.0);
        out[6u * i + 2u] = vec4<f32>(boundary_volume(collider_distance(c, p.xyz).x, p.w), 0.0, 0.0);
        out[6u * i + 3u] = collider_volume(c, p.xyz, p.w);
        out[6u * i + 4u] = collider_support_moments(c, p.xyz, 2.0 * p.w);
        out[6u * i + 5u] = vec4<f32>(collider_contain(c, p.xyz, p.w), 0.0);
    }
}
"#;
        let source = crate::sim::shader::with_colliders(probe);
        let pipeline = ctx.compute_pipeline("sph:test:collider", &source, "main").unwrap_or_else(|e| panic!("{e}"));
        let c_buf = &set.buffer;
        let p_buf = ctx.storage_init("sph:test:points", &points);
        let n = colliders.len() * points.len();
        let out = ctx.storage("sph:test:out", (6 * n * 16) as u64, wgpu::BufferUsages::empty());
        let group = ctx.bind_group("sph:test:collider", &pipeline.get_bind_group_layout(0), &[(0, c_buf), (1, &p_buf), (2, &out)]);
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:test:collider") });
        GpuContext::pass(&mut encoder, "sph:test:collider", &pipeline, &group, None);
        ctx.queue.submit([encoder.finish()]);
        let got: Vec<[f32; 4]> = ctx.read_back(&out, 6 * n);
        for (ci, c) in colliders.iter().enumerate() {
            for (pi, p) in points.iter().enumerate() {
                let i = ci * points.len() + pi;
                let x = Vec3::new(p[0], p[1], p[2]);
                let (d, nrm) = c.distance(x);
                let (v, dv) = crate::kernel::boundary_volume(d, p[3]);
                let (g, gv, gb, gs, gm, gc) = (got[6 * i], got[6 * i + 1], got[6 * i + 2], got[6 * i + 3], got[6 * i + 4], got[6 * i + 5]);
                let ctx_msg = format!("{:?} at {x}", c.shape);
                assert!((g[0] - d).abs() < 1e-5, "{ctx_msg}: distance {} vs {d}", g[0]);
                // The normal jumps across medial surfaces (two faces equally near), where round-off
                // may pick either face: compare where the CPU normal is the same a step away.
                let steady = [Vec3::X, Vec3::Y, Vec3::Z].iter().all(|e| (c.distance(x + 1e-4 * *e).1 - nrm).length() < 1e-3 && (c.distance(x - 1e-4 * *e).1 - nrm).length() < 1e-3);
                if steady {
                    assert!((Vec3::new(g[1], g[2], g[3]) - nrm).length() < 1e-4, "{ctx_msg}: normal {g:?} vs {nrm}");
                }
                assert!((Vec3::new(gv[0], gv[1], gv[2]) - c.velocity_at(x)).length() < 1e-5, "{ctx_msg}: velocity");
                assert!((gb[0] - v).abs() < 1e-5 && (gb[1] - dv).abs() < 1e-4 * dv.abs().max(1.0), "{ctx_msg}: volume {gb:?} vs {v} {dv}");
                let (sv, sg) = c.volume(x, p[3]);
                let gs_grad = Vec3::new(gs[1], gs[2], gs[3]);
                assert!((gs[0] - sv).abs() < 1e-5 && (gs_grad - sg).length() < 1e-4 * sg.length().max(1.0), "{ctx_msg}: solid share {gs:?} vs {sv} {sg}");
                let (mv, mm) = c.support_moments(x, 2.0 * p[3]);
                let scale = (2.0 * p[3]).powi(3);
                // The contact push (a mesh's repeated pushes included) lands where the CPU's does.
                let contained = c.contain(x, p[3]);
                assert!((Vec3::new(gc[0], gc[1], gc[2]) - contained).length() < 1e-5, "{ctx_msg}: contain {gc:?} vs {contained}");
                assert!((gm[0] - mv).abs() < 1e-5 * scale && (Vec3::new(gm[1], gm[2], gm[3]) - mm).length() < 1e-5 * scale * p[3], "{ctx_msg}: moments {gm:?} vs {mv} {mm}");
            }
        }
    }

}
