//! **Drains**: regions that remove the water entering them, so that an emitter and a drain can
//! run a fountain or a river for as long as a game runs, at a steady particle count.
//!
//! A particle whose position lies in a [`FluidDrain`] at the end of a step (after the update, in
//! the split pass) is removed: it takes no output slot of the split's compaction, and its mass is
//! added to [`FluidStats::removed_mass`](crate::stats::FluidStats::removed_mass), so that
//!
//! ```text
//! initial mass + emitted mass = live mass + removed mass      (to round-off)
//! ```
//!
//! The drains act on the positions before the split writes: a split child placed inside a drain
//! goes at the next step (so a particle can be inside a drain after a step only if it is such a
//! child).
//!
//! The CPU twin is [`crate::reference::split::split`] (the particles are dropped in index order,
//! their masses summed in `f64`); the GPU pass is `shaders/split.wgsl` with `shaders/drain.wgsl`
//! (a second compaction over the drained flags; the removed particles are written past the new
//! live count and their masses summed by one workgroup, compensated, into the step state).
//!
//! Drains are given in world coordinates, like [`FluidEmitter`]s: as components (the plugin
//! validates them against the domain and leaves out, with an error naming the entity, one that is
//! degenerate, wholly outside the domain, or overlapping an emitter), or in a
//! [`SceneDescription`](crate::scene::SceneDescription)'s `drains`.

use bevy::prelude::*;
use serde::{Deserialize, Serialize};

use crate::scene::{FluidDomain, FluidEmitter};

/// Most drains in one simulation (they live in a uniform buffer).
pub const MAX_DRAINS: usize = 16;

/// The region of a [`FluidDrain`], centred on its `centre`.
#[derive(Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Debug)]
pub enum DrainShape {
    /// An axis-aligned box with these half extents (m, each > 0).
    Cuboid {
        /// Half the box's side lengths (m).
        half_extents: Vec3,
    },
    /// A ball of this radius (m, > 0).
    Sphere {
        /// Radius (m).
        radius: f32,
    },
}

/// A region that removes the particles entering it (see the [module docs](self)).
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Component, Debug)]
pub struct FluidDrain {
    /// Centre of the region (m, world coordinates).
    pub centre: Vec3,
    /// Its shape.
    pub shape: DrainShape,
}

impl FluidDrain {
    /// An axis-aligned box drain from its corners (`min < max` on every axis).
    pub fn cuboid(min: Vec3, max: Vec3) -> Self {
        Self { centre: 0.5 * (min + max), shape: DrainShape::Cuboid { half_extents: 0.5 * (max - min) } }
    }

    /// A ball drain.
    pub fn sphere(centre: Vec3, radius: f32) -> Self {
        Self { centre, shape: DrainShape::Sphere { radius } }
    }

    /// Whether a particle at `x` is removed. The same `f32` operations as `drain_contains` in
    /// `shaders/drain.wgsl` (boundaries included).
    #[inline]
    pub fn contains(&self, x: Vec3) -> bool {
        let d = x - self.centre;
        match self.shape {
            DrainShape::Cuboid { half_extents } => d.abs().cmple(half_extents).all(),
            DrainShape::Sphere { radius } => d.dot(d) <= radius * radius,
        }
    }

    /// The distance from `x` to the region (0 inside).
    pub fn distance(&self, x: Vec3) -> f32 {
        let d = x - self.centre;
        match self.shape {
            DrainShape::Cuboid { half_extents } => (d.abs() - half_extents).max(Vec3::ZERO).length(),
            DrainShape::Sphere { radius } => (d.length() - radius).max(0.0),
        }
    }

    /// The region's axis-aligned bounds.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let half = match self.shape {
            DrainShape::Cuboid { half_extents } => half_extents,
            DrainShape::Sphere { radius } => Vec3::splat(radius),
        };
        (self.centre - half, self.centre + half)
    }

    /// Checks the drain against the domain: finite, of positive size, and reaching into the
    /// domain's interior (a drain wholly outside it would remove nothing). The message names the
    /// problem.
    pub fn validate(&self, domain: &FluidDomain) -> Result<(), String> {
        let size_ok = match self.shape {
            DrainShape::Cuboid { half_extents } => {
                if !half_extents.is_finite() {
                    return Err("FluidDrain: a half extent is NaN or infinite".into());
                }
                half_extents.cmpgt(Vec3::ZERO).all()
            }
            DrainShape::Sphere { radius } => {
                if !radius.is_finite() {
                    return Err("FluidDrain: the radius is NaN or infinite".into());
                }
                radius > 0.0
            }
        };
        if !self.centre.is_finite() {
            return Err("FluidDrain: the centre is NaN or infinite".into());
        }
        if !size_ok {
            return Err(format!("FluidDrain: the size must be positive ({:?})", self.shape));
        }
        let (lo, hi) = self.bounds();
        let (dlo, dhi) = domain.interior();
        if lo.cmpgt(dhi).any() || hi.cmplt(dlo).any() {
            return Err(format!("FluidDrain: the region at {} ({:?}) is wholly outside the domain", self.centre, self.shape));
        }
        Ok(())
    }

    /// Whether the drain would swallow what `emitter` pours at once: the region comes within one
    /// spacing of the nozzle's disc (its bounding ball of radius `radius + spacing`).
    pub fn overlaps_emitter(&self, emitter: &FluidEmitter) -> bool {
        self.distance(emitter.position) <= emitter.radius + emitter.spacing
    }
}

/// Checks a set of drains against the domain and the emitters, and their number; the message
/// names the drain by its index (and the emitter it overlaps).
pub fn validate_drains(drains: &[FluidDrain], emitters: &[FluidEmitter], domain: &FluidDomain) -> Result<(), String> {
    if drains.len() > MAX_DRAINS {
        return Err(format!("{} drains: at most {MAX_DRAINS} are supported", drains.len()));
    }
    for (i, d) in drains.iter().enumerate() {
        d.validate(domain).map_err(|e| format!("drain {i}: {e}"))?;
        if let Some(j) = emitters.iter().position(|e| d.overlaps_emitter(e)) {
            return Err(format!("drain {i} overlaps emitter {j}: it would remove the water as it is poured"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain() -> FluidDomain {
        FluidDomain::new(Vec3::ZERO, Vec3::ONE)
    }

    #[test]
    fn regions_contain_their_inside_and_boundary_only() {
        let b = FluidDrain::cuboid(Vec3::new(0.2, 0.0, 0.2), Vec3::new(0.4, 0.1, 0.6));
        assert!(b.contains(Vec3::new(0.3, 0.05, 0.5)));
        assert!(b.contains(Vec3::new(0.4, 0.1, 0.6)), "corner included");
        assert!(!b.contains(Vec3::new(0.41, 0.05, 0.5)));
        assert!((b.distance(Vec3::new(0.5, 0.05, 0.5)) - 0.1).abs() < 1e-6);
        let s = FluidDrain::sphere(Vec3::splat(0.5), 0.1);
        assert!(s.contains(Vec3::new(0.5, 0.59, 0.5)) && !s.contains(Vec3::new(0.5, 0.61, 0.5)));
        assert_eq!(s.bounds(), (Vec3::splat(0.4), Vec3::splat(0.6)));
    }

    #[test]
    fn degenerate_outside_and_overlapping_drains_are_refused() {
        let d = domain();
        assert!(FluidDrain::sphere(Vec3::splat(0.5), 0.1).validate(&d).is_ok());
        // Reaching into the domain from outside is fine: the part inside drains.
        assert!(FluidDrain::cuboid(Vec3::new(-0.2, 0.0, 0.0), Vec3::new(0.1, 1.0, 1.0)).validate(&d).is_ok());
        for (drain, words) in [
            (FluidDrain::sphere(Vec3::splat(0.5), 0.0), "positive"),
            (FluidDrain::sphere(Vec3::splat(0.5), -1.0), "positive"),
            (FluidDrain::sphere(Vec3::splat(0.5), f32::NAN), "NaN"),
            (FluidDrain::sphere(Vec3::new(f32::NAN, 0.5, 0.5), 0.1), "NaN"),
            (FluidDrain::cuboid(Vec3::splat(0.5), Vec3::new(0.6, 0.5, 0.6)), "positive"),
            (FluidDrain::sphere(Vec3::splat(3.0), 0.5), "wholly outside"),
        ] {
            let err = drain.validate(&d).unwrap_err();
            assert!(err.contains(words), "{err}");
        }
        let emitter = FluidEmitter::new(Vec3::new(0.5, 0.8, 0.5), Vec3::new(0.0, -1.0, 0.0), 0.05, 0.02);
        let near = FluidDrain::sphere(Vec3::new(0.5, 0.65, 0.5), 0.09);
        let far = FluidDrain::cuboid(Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.2, 0.1, 0.2));
        assert!(near.overlaps_emitter(&emitter) && !far.overlaps_emitter(&emitter));
        let err = validate_drains(&[far, near], &[emitter], &d).unwrap_err();
        assert!(err.contains("drain 1 overlaps emitter 0"), "{err}");
        assert!(validate_drains(&[far], &[emitter], &d).is_ok());
        let err = validate_drains(&[far; MAX_DRAINS + 1], &[], &d).unwrap_err();
        assert!(err.contains("at most"), "{err}");
    }
}
