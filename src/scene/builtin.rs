//! The built-in scenes (`SceneDescription::BUILTIN`): the paper's and the validation's tanks, the
//! `obstacle` dam break and the `level`, each sized by a particle count.

use bevy::prelude::*;

use super::{BlockSampling, FluidBlock, FluidDomain, FluidEmitter, SceneDescription};
use crate::collider::{ColliderShape, PosedCollider};
use crate::drain::FluidDrain;
use crate::params::{AdaptiveParams, SphParams};

impl SceneDescription {
    /// Names of the built-in scenes.
    pub const BUILTIN: [&'static str; 5] = ["dam_break", "hydrostatic", "obstacle", "paper", "level"];

    /// Side `a` of the dam-break column (m).
    pub const DAM_BREAK_A: f32 = 0.1;

    /// Martin & Moyce (1952) dam break, `n^2 = 2`: a column `a` wide and `2a` high (`a = 0.1` m) at
    /// the back wall of a tank `6a` long, `3a` high and `0.5a` deep; x along the tank, y up.
    /// `particles` sets the resolution (default 8,000).
    pub fn dam_break(particles: Option<u32>) -> Self {
        let a = Self::DAM_BREAK_A;
        let block_max = Vec3::new(a, 2.0 * a, 0.5 * a);
        let dx = lattice_spacing(block_max, particles.unwrap_or(8_000));
        Self::from_parts("dam_break", Vec3::new(6.0 * a, 3.0 * a, 0.5 * a), block_max, dx)
    }

    /// A still tank, filled to 2/3 of its height over the whole floor: at rest the pressure is
    /// `rho0 g (H - y)`. `particles` sets the resolution (default 4,000).
    pub fn hydrostatic(particles: Option<u32>) -> Self {
        let domain_max = Vec3::new(0.2, 0.3, 0.05);
        let block_max = Vec3::new(0.2, 0.2, 0.05);
        // The water must touch every wall: a lattice that stops short of a wall leaves a gap that
        // is a free surface, and the "still" tank starts as a small dam break into it (at 6,000
        // particles the plain spacing left 0.9 spacings at x = 0.2). The spacing therefore divides
        // the depth (0.05 m) exactly, which also divides the 0.2 m sides.
        let dx0 = lattice_spacing(block_max, particles.unwrap_or(4_000));
        let dx = block_max.z / (block_max.z / dx0).round().max(1.0);
        let mut scene = Self::from_parts("hydrostatic", domain_max, block_max, dx);
        // A still tank needs more damping to settle: the cubic start lattice is not the
        // arrangement particles take under pressure, and at 0.1 it reorganises after ~0.4 s even
        // with fixed sampling (6,000 particles: RMS speed 0.012 m/s at 0.48 s). At 0.3 the
        // reorganisation comes later and weaker (same run: below 0.004 m/s to 0.7 s; on the GPU
        // path it peaks at RMS 0.005 m/s near 0.93 s), delayed, not removed.
        scene.sph.viscosity = 0.3;
        scene
    }

    /// The obstacle of [`SceneDescription::obstacle`] (m): a box on the floor, x in
    /// `[0.6635, 0.8245]`, y in `[0, 0.161]`, z in `[0.2985, 0.7015]`.
    pub const OBSTACLE_BOX: (Vec3, Vec3) = (Vec3::new(0.6635, 0.0, 0.2985), Vec3::new(0.8245, 0.161, 0.7015));

    /// A dam break thrown at a box on the floor (after the MARIN experiment of Kleefsman et al.
    /// 2005, the SPHERIC benchmark 2): a tank x in `[0, 3.22]`, y in `[0, 1]`, z in `[0, 1]`
    /// (y up), the water x in `[1.992, 3.22]`, y in `[0, 0.55]` over the full width, the box
    /// [`SceneDescription::OBSTACLE_BOX`] (a collider reaching through the floor, so that water
    /// sliding along the floor meets its side, not its bottom face). `particles` sets the
    /// resolution (default 20,000); the spacing divides the width, and the water touches the far
    /// wall (its near face lies within a spacing of x = 1.992).
    pub fn obstacle(particles: Option<u32>) -> Self {
        let (water_min, water_max) = (Vec3::new(1.992, 0.0, 0.0), Vec3::new(3.22, 0.55, 1.0));
        let dx0 = lattice_spacing(water_max - water_min, particles.unwrap_or(20_000));
        let dx = 1.0 / (1.0 / dx0).round().max(1.0);
        let nx = ((water_max.x - water_min.x) / dx).round().max(1.0);
        let mut scene = Self::from_parts("obstacle", Vec3::new(3.22, 1.0, 1.0), water_max - water_min, dx);
        scene.blocks[0].min = Vec3::new(water_max.x - nx * dx, 0.0, 0.0);
        scene.blocks[0].max = water_max;
        let (lo, hi) = Self::OBSTACLE_BOX;
        let half = 0.5 * (hi - lo);
        // Through the floor: the top at 0.161, the bottom 0.161 below it.
        let centre = Vec3::new(lo.x + half.x, 0.0, lo.z + half.z);
        scene.colliders.push(PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(half.x, hi.y, half.z) }, centre));
        scene
    }

    /// The paper's benchmark block: a column twice as high as it is wide and deep, holding about
    /// `particles` particles at a 1 cm spacing (default 6,992, Table 1/2), at one end of a tank
    /// four times its width and 1.5 times its height.
    pub fn paper(particles: Option<u32>) -> Self {
        let n = particles.unwrap_or(6_992).max(1) as f32;
        let dx = 0.01;
        // nx * (2 nx) * nx = n
        let nx = (n / 2.0).cbrt().round().max(1.0);
        let ny = (n / (nx * nx)).round().max(1.0);
        let block_max = Vec3::new(nx, ny, nx) * dx;
        let domain_max = Vec3::new(4.0 * block_max.x, 1.5 * block_max.y, block_max.z);
        Self::from_parts("paper", domain_max, block_max, dx)
    }

    fn from_parts(name: &str, domain_max: Vec3, block_max: Vec3, dx: f32) -> Self {
        // s = dx / 2.5: surface particles can split once (Eq 9 with alpha = 0.4, sigma = 1.3) and
        // inner particles meet on even voxels 2s apart, so merging happens in the bulk.
        let domain = FluidDomain { min: Vec3::ZERO, max: domain_max, cell_size: dx / 2.5 };
        let block = FluidBlock {
            min: Vec3::ZERO,
            max: block_max,
            sampling: BlockSampling::Spacing(dx),
            velocity: Vec3::ZERO,
            hydrostatic: true,
        };
        // c_s = 10 v_max with v_max = sqrt(2 g H) over the fluid height (at least 20 m/s).
        let sph = SphParams { speed_of_sound: (10.0 * (2.0 * 9.81 * block_max.y).sqrt()).max(20.0), ..SphParams::default() };
        Self { name: name.to_string(), domain, blocks: vec![block], sph, adaptive: AdaptiveParams::default(), colliders: Vec::new(), emitters: Vec::new(), drains: Vec::new(), bodies: Vec::new() }
    }

    /// A small level (y up; 2 m x 1 m x 0.5 m): a nozzle pours onto a landing at the top of three
    /// steps (cuboids through the floor and the side walls), the water runs down them into a
    /// pool on the floor, around a pillar (a cylinder), is pushed by a paddle swinging along x
    /// (a cuboid with a [`ColliderMotion`](crate::collider::ColliderMotion), 0.08 m every 2.5 s),
    /// and leaves through a drain along the far wall's foot. `particles` sets the initial pool's
    /// count (default 6,000) and with it the spacing of the pool and the nozzle. Two crates
    /// (0.1 x 0.06 x 0.1 m, 400 and 600 kg/m^3) float in the pool as
    /// [`bodies`](SceneDescription::bodies) (avian bodies in the `level` example).
    pub fn level(particles: Option<u32>) -> Self {
        use crate::collider::ColliderMotion;
        let (pool_min, pool_max) = (Vec3::new(1.1, 0.0, 0.0), Vec3::new(1.88, 0.1, 0.5));
        let dx = lattice_spacing(pool_max - pool_min, particles.unwrap_or(6_000));
        let mut scene = Self::from_parts("level", Vec3::new(2.0, 1.0, 0.5), pool_max - pool_min, dx);
        scene.blocks[0].min = pool_min;
        scene.blocks[0].max = pool_max;
        // The landing and three steps down along +x, each 0.1 m lower; through the floor, the
        // back wall and the side walls (contacts resolve the walls last).
        let steps = [(-0.05, 0.5, 0.45), (0.5, 0.7, 0.35), (0.7, 0.9, 0.25), (0.9, 1.1, 0.15)];
        for (x0, x1, top) in steps {
            let half = Vec3::new(0.5 * (x1 - x0), top, 0.3);
            scene.colliders.push(PosedCollider::fixed(ColliderShape::Cuboid { half_extents: half }, Vec3::new(0.5 * (x0 + x1), 0.0, 0.25)));
        }
        scene.colliders.push(PosedCollider::fixed(ColliderShape::Cylinder { radius: 0.05, half_height: 0.3 }, Vec3::new(1.3, 0.25, 0.25)));
        let paddle = ColliderShape::Cuboid { half_extents: Vec3::new(0.015, 0.1, 0.18) };
        scene.colliders.push(PosedCollider {
            motion: Some(ColliderMotion::Oscillate { amplitude: Vec3::new(0.08, 0.0, 0.0), period: 2.5 }),
            ..PosedCollider::fixed(paddle, Vec3::new(1.62, 0.12, 0.25))
        });
        scene.emitters.push(FluidEmitter::new(Vec3::new(0.12, 0.6, 0.25), Vec3::new(1.0, -0.3, 0.0), 0.05, dx));
        scene.drains.push(FluidDrain::cuboid(Vec3::new(1.9, 0.0, 0.0), Vec3::new(2.0, 0.05, 0.5)));
        let crate_shape = ColliderShape::Cuboid { half_extents: Vec3::new(0.05, 0.03, 0.05) };
        for (at, density) in [(Vec3::new(1.25, 0.12, 0.1), 400.0), (Vec3::new(1.45, 0.12, 0.38), 600.0)] {
            scene.bodies.push(crate::body::FloatingBody::new(crate_shape.clone(), at, density));
        }
        scene
    }

    /// A built-in scene by name, with an optional particle count.
    pub fn builtin(name: &str, particles: Option<u32>) -> Option<Self> {
        match name {
            "dam_break" => Some(Self::dam_break(particles)),
            "hydrostatic" => Some(Self::hydrostatic(particles)),
            "obstacle" => Some(Self::obstacle(particles)),
            "paper" => Some(Self::paper(particles)),
            "level" => Some(Self::level(particles)),
            _ => None,
        }
    }
}

/// Spacing of a cubic lattice putting about `n` particles into a box of size `size`.
fn lattice_spacing(size: Vec3, n: u32) -> f32 {
    (size.element_product() / n.max(1) as f32).cbrt()
}
