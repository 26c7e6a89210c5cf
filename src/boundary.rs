//! The **boundary seam**: how every pass meets solids, in one place (WGSL twin:
//! `shaders/boundary.wgsl`, prepended to every pass). The gathers take mirror images through
//! [`BoxBoundary::mirrors`], the update resolves contacts with [`BoxBoundary::resolve`], the split
//! keeps its children inside with [`BoxBoundary::contain`], and the merge rule measures its wall
//! clearance with [`box_distance`].
//!
//! Today the only solid is the domain box. Each wall is a **mirror** (free-slip ghost particles):
//! a particle within reach of a wall interacts with the mirror images of the particles near it
//! (position reflected, normal velocity reversed), corners with the combined reflections. A
//! particle that leaves the box is put back a small margin inside ([`FluidDomain::interior`]),
//! its outward velocity reversed and scaled by `wall_restitution`, its tangential velocity damped
//! by `wall_friction`. A collider (issue 11) becomes another case of these four functions, not an
//! edit to three passes and their twins.

use bevy::math::Vec3;

use crate::params::SphParams;
use crate::scene::FluidDomain;

/// A reflection `x -> sign * x + offset` (identity, or mirrors in one to three walls).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mirror {
    /// `-1` on the reflected axes, `1` elsewhere.
    pub sign: Vec3,
    /// `2 wall` on the reflected axes, `0` elsewhere.
    pub offset: Vec3,
}

impl Mirror {
    /// The identity.
    pub const IDENTITY: Self = Self { sign: Vec3::ONE, offset: Vec3::ZERO };

    /// The image of a position.
    #[inline]
    pub fn apply(&self, x: Vec3) -> Vec3 {
        self.sign * x + self.offset
    }

    /// The image of a velocity.
    #[inline]
    pub fn apply_velocity(&self, v: Vec3) -> Vec3 {
        self.sign * v
    }
}

/// The domain box as a boundary (WGSL `Boundary`, built by `domain_boundary` from the same
/// parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxBoundary {
    /// The walls' low corner (m).
    pub lo: Vec3,
    /// The walls' high corner (m).
    pub hi: Vec3,
    /// Where particles are kept: the walls less [`crate::scene::WALL_MARGIN`] of the largest side.
    pub interior: (Vec3, Vec3),
    /// `SphParams::wall_restitution`.
    pub restitution: f32,
    /// `SphParams::wall_friction`.
    pub friction: f32,
}

impl BoxBoundary {
    /// The walls of `domain` with the contact parameters of `sph`.
    pub fn new(domain: &FluidDomain, sph: &SphParams) -> Self {
        Self { lo: domain.min, hi: domain.max, interior: domain.interior(), restitution: sph.wall_restitution, friction: sph.wall_friction }
    }

    /// The mirrors (identity first, then axis by axis, as `boundary_mirror` numbers them) for a
    /// particle at `x` whose interactions reach `reach` metres: a wall counts when it is closer
    /// than `reach`.
    pub fn mirrors(&self, x: Vec3, reach: f32, out: &mut Vec<Mirror>) {
        out.clear();
        out.push(Mirror::IDENTITY);
        for axis in 0..3 {
            let n = out.len();
            for wall in [self.lo[axis], self.hi[axis]] {
                if (x[axis] - wall).abs() < reach {
                    for k in 0..n {
                        let mut m = out[k];
                        m.sign[axis] = -1.0;
                        m.offset[axis] = 2.0 * wall;
                        out.push(m);
                    }
                }
            }
        }
    }

    /// A contact after integration: a particle outside the interior is put back on it; moving
    /// outward, its normal velocity is reversed and scaled by the restitution and its tangential
    /// velocity damped by the friction.
    pub fn resolve(&self, x: &mut Vec3, v: &mut Vec3) {
        let (lo, hi) = self.interior;
        for axis in 0..3 {
            let outward = if x[axis] < lo[axis] {
                x[axis] = lo[axis];
                v[axis] < 0.0
            } else if x[axis] > hi[axis] {
                x[axis] = hi[axis];
                v[axis] > 0.0
            } else {
                false
            };
            if outward {
                v[axis] *= -self.restitution;
                for t in [(axis + 1) % 3, (axis + 2) % 3] {
                    v[t] *= 1.0 - self.friction;
                }
            }
        }
    }

    /// A new particle (a split child) placed inside.
    #[inline]
    pub fn contain(&self, x: Vec3) -> Vec3 {
        x.clamp(self.interior.0, self.interior.1)
    }
}

/// Distance from `x` to the nearest wall of the box `[lo, hi]` (m); `boundary_box_distance`
/// evaluates the same expression.
#[inline]
pub fn box_distance(lo: Vec3, hi: Vec3, x: Vec3) -> f32 {
    let a = x - lo;
    let b = hi - x;
    a.x.min(a.y).min(a.z).min(b.x.min(b.y).min(b.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> BoxBoundary {
        BoxBoundary::new(&FluidDomain::new(Vec3::ZERO, Vec3::ONE), &SphParams { wall_restitution: 0.5, wall_friction: 0.1, ..Default::default() })
    }

    #[test]
    fn mirrors_are_the_walls_within_reach_in_the_gpu_order() {
        let b = unit_box();
        let mut out = Vec::new();
        b.mirrors(Vec3::splat(0.5), 0.02, &mut out);
        assert_eq!(out, [Mirror::IDENTITY]);
        // Near the low x wall and the high z wall: identity, x, z, x and z.
        b.mirrors(Vec3::new(0.01, 0.5, 0.995), 0.02, &mut out);
        assert_eq!(out.len(), 4);
        assert_eq!(out[1].apply(Vec3::new(0.01, 0.5, 0.995)), Vec3::new(-0.01, 0.5, 0.995));
        assert!((out[3].apply(Vec3::new(0.01, 0.5, 0.995)) - Vec3::new(-0.01, 0.5, 1.005)).length() < 1e-6);
        assert_eq!(out[3].apply_velocity(Vec3::ONE), Vec3::new(-1.0, 1.0, -1.0));
        // boundary.wgsl numbers the images k = dx + 3 dy + 9 dz (digit 1 low wall, 2 high wall)
        // and visits them in increasing k: here 0, 1, 18, 19, the order above.
    }

    #[test]
    fn contacts_put_particles_back_inside_and_reflect_outward_motion() {
        let b = unit_box();
        let (mut x, mut v) = (Vec3::new(-0.1, 0.5, 1.2), Vec3::new(-2.0, 1.0, 3.0));
        b.resolve(&mut x, &mut v);
        let (lo, hi) = b.interior;
        assert_eq!(x, Vec3::new(lo.x, 0.5, hi.z));
        // x: reversed and halved; its tangentials (y, z) damped by 0.9; then z: reversed and
        // halved, its tangentials (x, y) damped again.
        assert!((v - Vec3::new(1.0 * 0.9, 1.0 * 0.9 * 0.9, -3.0 * 0.9 * 0.5)).length() < 1e-6, "{v}");
        // Moving inward already: put back, velocity untouched.
        let (mut x, mut v) = (Vec3::new(-0.1, 0.5, 0.5), Vec3::new(1.0, 0.0, 0.0));
        b.resolve(&mut x, &mut v);
        assert_eq!((x.x, v), (lo.x, Vec3::new(1.0, 0.0, 0.0)));
        assert_eq!(b.contain(Vec3::new(2.0, -1.0, 0.5)), Vec3::new(hi.x, lo.y, 0.5));
        assert!((box_distance(Vec3::ZERO, Vec3::ONE, Vec3::new(0.3, 0.9, 0.5)) - 0.1).abs() < 1e-6);
    }
}
