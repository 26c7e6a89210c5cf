//! The scene: the simulation box ([`FluidDomain`]), the initial water ([`FluidBlock`]), and a
//! serialisable [`SceneDescription`] (RON files in `assets/`) used by the headless runner and the
//! examples.

use std::fmt;
use std::path::Path;

use bevy::prelude::*;
use serde::{Deserialize, Serialize};

use crate::collider::{ColliderError, PosedCollider};
use crate::drain::FluidDrain;
use crate::kernel;
use crate::params::{AdaptiveParams, ParamError, SphParams};
use crate::particle::Particle;

mod builtin;

pub use crate::grid::MAX_VOXELS_PER_AXIS;

/// Fraction of the domain's largest side that particles keep from the walls.
pub const WALL_MARGIN: f32 = 1e-5;

/// The axis-aligned simulation box, with solid walls on all six sides, and the bucket grid over it.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Component, Debug)]
pub struct FluidDomain {
    /// Lower corner (m).
    pub min: Vec3,
    /// Upper corner (m).
    pub max: Vec3,
    /// Bucket cell size `s` (m): voxel spacing of the binning grid (section 5.1). It bounds the
    /// smallest split mass through Eq 9 and sets where inner particles merge (even voxels, `2s`).
    pub cell_size: f32,
}

impl FluidDomain {
    /// A box from `min` to `max` with a bucket cell of 1/100 of its smallest side.
    pub fn new(min: Vec3, max: Vec3) -> Self {
        let cell_size = (max - min).min_element().abs() / 100.0;
        Self { min, max, cell_size }
    }

    /// The same box with bucket cell size `s` (m).
    pub fn with_cell_size(mut self, s: f32) -> Self {
        self.cell_size = s;
        self
    }

    /// Side lengths (m).
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// Voxels per axis of the bucket grid: voxel centres at `min + i s`, `i = 0..n`.
    pub fn bucket_dims(&self) -> UVec3 {
        let n = (self.extent() / self.cell_size).floor() + Vec3::ONE;
        n.as_uvec3()
    }

    /// The box particles are kept in: the domain shrunk by [`WALL_MARGIN`] of its largest side on
    /// every wall (a particle exactly on a wall would coincide with its own mirror image). Used by
    /// the wall response and the split pass, on the CPU and (as `domain_interior` in
    /// `shaders/common.wgsl`) on the GPU.
    pub fn interior(&self) -> (Vec3, Vec3) {
        let margin = WALL_MARGIN * self.extent().max_element();
        (self.min + Vec3::splat(margin), self.max - Vec3::splat(margin))
    }

    /// Whether `p` lies inside the box (walls included).
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
}

/// How a [`FluidBlock`] is sampled.
#[derive(Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum BlockSampling {
    /// A cubic lattice with this spacing `dx` (m); each particle has mass `rho0 dx^3`.
    Spacing(f32),
    /// A cubic lattice whose spacing gives about this many particles.
    Count(u32),
}

/// A nozzle that pours water into the domain while the simulation runs (the plugin and the GPU
/// engine emit, and the CPU reference the same layers: `reference::emit`). Every time the simulated time advances by
/// `spacing / |velocity|` it adds one disc-shaped layer of particles, `radius` wide, across
/// `velocity` at `position`, each with the block lattice's mass `rho0 spacing^3` and the
/// emission velocity. Rate: about `pi radius^2 |velocity| / spacing^3` particles per second.
/// When the buffers are full the layer is counted as suppressed and the plugin grows them.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Component, Debug)]
pub struct FluidEmitter {
    /// Centre of the nozzle (m); inside the domain, at least `radius` from the walls.
    pub position: Vec3,
    /// Emission velocity (m/s); not zero.
    pub velocity: Vec3,
    /// Nozzle radius (m); at least `spacing / 2`.
    pub radius: f32,
    /// Particle spacing (m); not below the domain's bucket cell size.
    pub spacing: f32,
    /// Most particles to emit (0: until the capacity is reached).
    pub limit: u32,
}

impl FluidEmitter {
    /// A nozzle at `position` pouring at `velocity` with the given radius and spacing, no limit.
    pub fn new(position: Vec3, velocity: Vec3, radius: f32, spacing: f32) -> Self {
        Self { position, velocity, radius, spacing, limit: 0 }
    }

    /// Checks the emitter against the domain; the message names the problem.
    pub fn validate(&self, domain: &FluidDomain) -> Result<(), String> {
        let finite = self.position.is_finite() && self.velocity.is_finite() && self.radius.is_finite() && self.spacing.is_finite();
        if !finite {
            return Err("FluidEmitter: a coordinate, velocity, radius or spacing is NaN or infinite".into());
        }
        if self.velocity.length() <= 0.0 {
            return Err("FluidEmitter: velocity must not be zero".into());
        }
        if self.spacing < domain.cell_size {
            return Err(format!("FluidEmitter: spacing {} is below the bucket cell size {}", self.spacing, domain.cell_size));
        }
        if self.radius < 0.5 * self.spacing {
            return Err(format!("FluidEmitter: radius {} is below half the spacing {}", self.radius, self.spacing));
        }
        let (lo, hi) = domain.interior();
        let margin = Vec3::splat(self.radius);
        if !(self.position.cmpge(lo + margin).all() && self.position.cmple(hi - margin).all()) {
            return Err(format!("FluidEmitter: the nozzle at {} (radius {}) is not inside the domain", self.position, self.radius));
        }
        Ok(())
    }

    /// Two unit axes across the flow spanning the nozzle plane (`shaders/emit.wgsl`'s `axis_u`,
    /// `axis_w`).
    pub fn axes(&self) -> (Vec3, Vec3) {
        let dir = self.velocity.normalize();
        let helper = if dir.y.abs() < 0.9 { Vec3::Y } else { Vec3::X };
        let axis_u = dir.cross(helper).normalize();
        (axis_u, dir.cross(axis_u))
    }

    /// Time between layers, `spacing / |velocity|` (s).
    pub fn period(&self) -> f32 {
        self.spacing / self.velocity.length()
    }

    /// One layer's particles, as `shaders/emit.wgsl` writes them: the block lattice's mass
    /// `rho0 spacing^3`, `h` from Eq 3 at `rho0`, the emission velocity, no flags.
    pub fn layer(&self, sph: &SphParams) -> Vec<Particle> {
        let (u, w) = self.axes();
        let mass = sph.rest_density * self.spacing.powi(3);
        let h = crate::kernel::smoothing_length(mass, sph.rest_density, sph.sigma);
        self.layer_offsets()
            .into_iter()
            .map(|o| Particle::new(self.position + u * o[0] + w * o[1], self.velocity, mass, sph.rest_density, h))
            .collect()
    }

    /// The offsets of one layer's particles in the nozzle plane: a square lattice of `spacing`
    /// clipped to the disc.
    pub fn layer_offsets(&self) -> Vec<[f32; 2]> {
        let n = (self.radius / self.spacing).floor() as i32;
        let mut offsets = Vec::new();
        for j in -n..=n {
            for i in -n..=n {
                let o = [i as f32 * self.spacing, j as f32 * self.spacing];
                if o[0] * o[0] + o[1] * o[1] <= self.radius * self.radius {
                    offsets.push(o);
                }
            }
        }
        offsets
    }
}

/// A box of water present at the start, sampled on a cubic lattice.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Component, Debug)]
pub struct FluidBlock {
    /// Lower corner (m).
    pub min: Vec3,
    /// Upper corner (m).
    pub max: Vec3,
    /// Lattice spacing or target particle count.
    pub sampling: BlockSampling,
    /// Initial velocity (m/s).
    #[serde(default)]
    pub velocity: Vec3,
    /// Start with the hydrostatic density profile of Eq 5 instead of `rho0` everywhere (avoids the
    /// initial pressure wave). Default: true.
    #[serde(default = "default_true")]
    pub hydrostatic: bool,
}

fn default_true() -> bool {
    true
}

impl FluidBlock {
    /// A block from `min` to `max` at a spacing of 1/20 of its smallest side.
    pub fn new(min: Vec3, max: Vec3) -> Self {
        let dx = (max - min).min_element().abs() / 20.0;
        Self { min, max, sampling: BlockSampling::Spacing(dx), velocity: Vec3::ZERO, hydrostatic: true }
    }

    /// The same block sampled at spacing `dx` (m).
    pub fn with_spacing(mut self, dx: f32) -> Self {
        self.sampling = BlockSampling::Spacing(dx);
        self
    }

    /// The same block sampled with about `n` particles.
    pub fn with_count(mut self, n: u32) -> Self {
        self.sampling = BlockSampling::Count(n);
        self
    }

    /// The lattice spacing (m) this block is sampled at.
    pub fn spacing(&self) -> f32 {
        match self.sampling {
            BlockSampling::Spacing(dx) => dx,
            BlockSampling::Count(n) => {
                let v = (self.max - self.min).element_product().abs();
                (v / n.max(1) as f32).cbrt()
            }
        }
    }

    /// Lattice points per axis.
    pub fn lattice_dims(&self) -> UVec3 {
        let dx = self.spacing();
        // A small tolerance so that a block of exactly k spacings gets k points, not k - 1.
        ((self.max - self.min) / dx + Vec3::splat(1e-3)).floor().max(Vec3::ZERO).as_uvec3()
    }

    /// Number of particles this block produces.
    pub fn particle_count(&self) -> u64 {
        let d = self.lattice_dims();
        d.x as u64 * d.y as u64 * d.z as u64
    }
}

/// A complete scene: domain, blocks and the parameters tuned for it. Stored as RON in `assets/`.
#[derive(Resource, Reflect, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[reflect(Resource, Debug)]
pub struct SceneDescription {
    /// Short name (used for output folders and the panel's preset list).
    pub name: String,
    /// The simulation box.
    pub domain: FluidDomain,
    /// The initial water.
    pub blocks: Vec<FluidBlock>,
    /// SPH parameters for this scene (missing fields take their defaults).
    #[serde(default)]
    pub sph: SphParams,
    /// Adaptive-sampling parameters for this scene (missing fields take their defaults).
    #[serde(default)]
    pub adaptive: AdaptiveParams,
    /// Solids the water flows around (`docs/architecture.md`, "Colliders"; none by default), on
    /// both backends under the DFSPH solver (the weakly compressible one refuses them).
    /// Lattice points closer than half a spacing to a collider are not spawned. A collider that
    /// meets a wall should cross it (contacts resolve the walls last).
    #[serde(default)]
    pub colliders: Vec<PosedCollider>,
    /// Nozzles that pour water while the scene runs (none by default), on both backends. Their
    /// spacing must not be finer than the finest block's (the neighbour grid is sized by the
    /// lightest initial particle).
    #[serde(default)]
    pub emitters: Vec<FluidEmitter>,
    /// Regions that remove the water entering them (none by default; [`crate::drain`]), on both
    /// backends; at most [`MAX_DRAINS`](crate::drain::MAX_DRAINS), none overlapping an emitter.
    #[serde(default)]
    pub drains: Vec<FluidDrain>,
    /// Free rigid bodies the water carries (the `level` scene's crates; default none): the runner
    /// integrates them after every step ([`crate::body::FloatingBody::integrate`]), an app as
    /// [`FluidFloatingBody`](crate::sim::collider_sync::FluidFloatingBody) entities (or avian
    /// bodies, the `level` example). Their colliders follow `colliders` in the engines' list.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bodies: Vec<crate::body::FloatingBody>,
}

/// Why a scene was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneError {
    /// A coordinate or size is NaN or infinite.
    NotFinite(&'static str),
    /// The domain has a side that is not larger than four bucket cells.
    DomainTooSmall {
        /// Side lengths (m).
        extent: Vec3,
        /// Bucket cell size (m).
        cell_size: f32,
    },
    /// The bucket grid would need more than [`MAX_VOXELS_PER_AXIS`] voxels along an axis (its
    /// keys hold 21 bits per axis; nothing is stored per voxel, so the volume itself is free).
    TooManyVoxels {
        /// Voxels needed along the longest axis.
        voxels: u64,
        /// The limit.
        limit: u64,
    },
    /// Block `index` has zero or negative volume.
    EmptyBlock(usize),
    /// Block `index` is not inside the domain.
    BlockOutsideDomain(usize),
    /// Block `index` is sampled more finely than the bucket grid resolves: particles would share
    /// voxels and merge at once.
    SpacingBelowCell {
        /// Block index.
        index: usize,
        /// Its lattice spacing (m).
        spacing: f32,
        /// The bucket cell size (m).
        cell_size: f32,
    },
    /// Block `index` is smaller than one lattice spacing and holds no particle.
    NoParticles(usize),
    /// The scene has more particles than the capacity.
    OverCapacity {
        /// Particles in the scene.
        particles: u64,
        /// `AdaptiveParams::particle_capacity`.
        capacity: u32,
    },
    /// A parameter is invalid.
    Param(ParamError),
    /// The RON text could not be read or parsed.
    Parse(String),
    /// A scene file could not be written.
    Write(String),
    /// A scene name that is neither built in nor a file.
    Unknown(String),
    /// Collider `index` is degenerate.
    Collider {
        /// Its index in `colliders`.
        index: usize,
        /// Why.
        error: ColliderError,
    },
    /// Floating body `index` is invalid.
    Body {
        /// Its index in `bodies`.
        index: usize,
        /// Why.
        error: crate::body::BodyError,
    },
    /// Emitter `index` is invalid (outside the domain, degenerate, finer than the blocks).
    Emitter {
        /// Its index in `emitters`.
        index: usize,
        /// Why.
        error: String,
    },
    /// The drains are invalid (degenerate, outside the domain, too many, or one overlaps an
    /// emitter); the message names the drain.
    Drain(String),
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneError::NotFinite(what) => write!(f, "scene: {what} is not a finite number"),
            SceneError::DomainTooSmall { extent, cell_size } => write!(
                f,
                "scene: domain of size {extent} m is too small: every side must exceed 4 bucket cells ({cell_size} m each)"
            ),
            SceneError::TooManyVoxels { voxels, limit } => write!(
                f,
                "scene: the bucket grid needs {voxels} voxels along an axis, more than its keys hold ({limit}); use a larger cell_size"
            ),
            SceneError::EmptyBlock(i) => write!(f, "scene: block {i} has zero volume (min must be below max on every axis)"),
            SceneError::BlockOutsideDomain(i) => write!(f, "scene: block {i} is not inside the domain"),
            SceneError::SpacingBelowCell { index, spacing, cell_size } => write!(
                f,
                "scene: block {index} spacing {spacing} m is below the bucket cell size {cell_size} m, so neighbouring particles would share a voxel and merge"
            ),
            SceneError::NoParticles(i) => write!(f, "scene: block {i} is smaller than its lattice spacing and holds no particle"),
            SceneError::OverCapacity { particles, capacity } => write!(
                f,
                "scene: {particles} particles exceed the capacity of {capacity} (AdaptiveParams.particle_capacity)"
            ),
            SceneError::Param(e) => write!(f, "scene: {e}"),
            SceneError::Parse(msg) => write!(f, "scene: {msg}"),
            SceneError::Write(msg) => write!(f, "scene: {msg}"),
            SceneError::Collider { index, error } => write!(f, "scene: collider {index}: {error}"),
            SceneError::Body { index, error } => write!(f, "scene: body {index}: {error}"),
            SceneError::Emitter { index, error } => write!(f, "scene: emitter {index}: {error}"),
            SceneError::Drain(error) => write!(f, "scene: {error}"),
            SceneError::Unknown(name) => write!(
                f,
                "scene: '{name}' is neither a built-in scene ({}) nor a readable .ron file",
                SceneDescription::BUILTIN.join(", ")
            ),
        }
    }
}

impl std::error::Error for SceneError {}

impl From<ParamError> for SceneError {
    fn from(e: ParamError) -> Self {
        SceneError::Param(e)
    }
}

impl SceneDescription {
    /// A built-in scene by name, or else a RON file at that path.
    pub fn resolve(name_or_path: &str, particles: Option<u32>) -> Result<Self, SceneError> {
        if let Some(scene) = Self::builtin(name_or_path, particles) {
            return Ok(scene);
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            return Self::load(path);
        }
        Err(SceneError::Unknown(name_or_path.to_string()))
    }

    /// Parses a scene from RON text.
    pub fn from_ron(text: &str) -> Result<Self, SceneError> {
        ron::from_str(text).map_err(|e| SceneError::Parse(format!("invalid RON: {e}")))
    }

    /// The scene as pretty RON text.
    pub fn to_ron(&self) -> String {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default()).expect("scene types serialise to RON")
    }

    /// Reads a scene from a RON file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError::Parse(format!("cannot read {}: {e}", path.display())))?;
        // Mesh colliders' OBJ paths are taken from the scene file's folder.
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        crate::collider::mesh::with_mesh_dir(dir, || Self::from_ron(&text))
    }

    /// Writes the scene as a RON file (a preset `load` and the runner's `--scene` read back).
    pub fn save(&self, path: &Path) -> Result<(), SceneError> {
        std::fs::write(path, self.to_ron()).map_err(|e| SceneError::Write(format!("cannot write {}: {e}", path.display())))
    }

    /// Total number of particles of all blocks.
    pub fn particle_count(&self) -> u64 {
        self.blocks.iter().map(FluidBlock::particle_count).sum()
    }

    /// The smallest lattice spacing of all blocks (m).
    pub fn min_spacing(&self) -> f32 {
        self.blocks.iter().map(FluidBlock::spacing).fold(f32::INFINITY, f32::min)
    }

    /// Checks the domain, the blocks and the parameters.
    pub fn validate(&self) -> Result<(), SceneError> {
        let d = &self.domain;
        if !(d.min.is_finite() && d.max.is_finite()) {
            return Err(SceneError::NotFinite("domain corner"));
        }
        if !d.cell_size.is_finite() {
            return Err(SceneError::NotFinite("domain cell_size"));
        }
        if d.cell_size <= 0.0 || d.extent().cmple(Vec3::splat(4.0 * d.cell_size)).any() {
            return Err(SceneError::DomainTooSmall { extent: d.extent(), cell_size: d.cell_size });
        }
        let longest = (d.extent() / d.cell_size).floor().max_element() as u64 + 1;
        if longest > MAX_VOXELS_PER_AXIS as u64 {
            return Err(SceneError::TooManyVoxels { voxels: longest, limit: MAX_VOXELS_PER_AXIS as u64 });
        }
        self.sph.validate()?;
        self.adaptive.validate(&self.sph, d.cell_size)?;
        let tol = 1e-5 * d.extent().max_element();
        for (i, b) in self.blocks.iter().enumerate() {
            if !(b.min.is_finite() && b.max.is_finite() && b.velocity.is_finite()) {
                return Err(SceneError::NotFinite("block corner or velocity"));
            }
            if b.max.cmple(b.min).any() {
                return Err(SceneError::EmptyBlock(i));
            }
            if b.min.cmplt(d.min - Vec3::splat(tol)).any() || b.max.cmpgt(d.max + Vec3::splat(tol)).any() {
                return Err(SceneError::BlockOutsideDomain(i));
            }
            let dx = b.spacing();
            if !dx.is_finite() || dx <= 0.0 {
                return Err(SceneError::NotFinite("block spacing"));
            }
            if dx < d.cell_size {
                return Err(SceneError::SpacingBelowCell { index: i, spacing: dx, cell_size: d.cell_size });
            }
            if b.particle_count() == 0 {
                return Err(SceneError::NoParticles(i));
            }
        }
        for (index, c) in self.colliders.iter().enumerate() {
            c.validate().and_then(|()| c.check_domain(d.min, d.max)).map_err(|error| SceneError::Collider { index, error })?;
        }
        for (index, b) in self.bodies.iter().enumerate() {
            b.validate()
                .and_then(|()| b.collider.check_domain(d.min, d.max).map_err(crate::body::BodyError::Collider))
                .map_err(|error| SceneError::Body { index, error })?;
        }
        let finest = self.min_spacing();
        for (index, e) in self.emitters.iter().enumerate() {
            e.validate(d).map_err(|error| SceneError::Emitter { index, error })?;
            if e.spacing < finest * (1.0 - 1e-6) {
                let error = format!("spacing {} is finer than the finest block's {finest} (the neighbour grid is sized by the lightest initial particle)", e.spacing);
                return Err(SceneError::Emitter { index, error });
            }
        }
        crate::drain::validate_drains(&self.drains, &self.emitters, d).map_err(SceneError::Drain)?;
        let particles = self.particle_count();
        if particles > self.adaptive.particle_capacity as u64 {
            return Err(SceneError::OverCapacity { particles, capacity: self.adaptive.particle_capacity });
        }
        Ok(())
    }

    /// The colliders then the floating bodies' colliders, at their initial poses: what the engines
    /// are given (a body's pose changes as the runner or the plugin integrates it).
    pub fn solids(&self) -> impl Iterator<Item = &PosedCollider> {
        self.colliders.iter().chain(self.bodies.iter().map(|b| &b.collider))
    }

    /// Spawns the scene as entities for [`AdaptiveSphPlugin`](crate::sim::plugin::AdaptiveSphPlugin):
    /// the domain, the blocks, each collider (a
    /// [`FluidCollider`](crate::sim::collider_sync::FluidCollider) at its pose, with a
    /// [`FluidColliderPath`](crate::sim::collider_sync::FluidColliderPath) if it moves), the emitters and
    /// the drains, then the floating bodies (each a
    /// [`FluidCollider`](crate::sim::collider_sync::FluidCollider) with a
    /// [`FluidFloatingBody`](crate::sim::collider_sync::FluidFloatingBody)); returns them (the
    /// domain first). The parameters are the caller's to insert
    /// (`self.sph` and `self.adaptive` as resources).
    pub fn spawn(&self, commands: &mut Commands) -> Vec<Entity> {
        use crate::sim::collider_sync::FluidCollider;
        let mut out = vec![commands.spawn(self.domain).id()];
        out.extend(self.blocks.iter().map(|b| commands.spawn(*b).id()));
        out.extend(self.colliders.iter().map(|c| {
            let collider = FluidCollider { shape: c.shape.clone(), friction: c.friction, restitution: c.restitution };
            let mut entity = commands.spawn((collider, Transform::from_translation(c.translation).with_rotation(c.rotation)));
            if let Some(motion) = c.motion {
                entity.insert(crate::sim::collider_sync::FluidColliderPath { rest: c.translation, motion });
            }
            entity.id()
        }));
        out.extend(self.emitters.iter().map(|e| commands.spawn(*e).id()));
        out.extend(self.drains.iter().map(|d| commands.spawn(*d).id()));
        out.extend(self.bodies.iter().map(|b| {
            let c = &b.collider;
            let collider = FluidCollider { shape: c.shape.clone(), friction: c.friction, restitution: c.restitution };
            let velocity = crate::sim::collider_sync::FluidColliderVelocity { linear: c.linear_velocity, angular: c.angular_velocity };
            let body = crate::sim::collider_sync::FluidFloatingBody { density: b.density };
            commands.spawn((collider, velocity, body, Transform::from_translation(c.translation).with_rotation(c.rotation))).id()
        }));
        out
    }

    /// Validates the scene and samples its blocks into particles (block by block, lattice order
    /// x fastest, then y, then z).
    pub fn spawn_particles(&self) -> Result<Vec<Particle>, SceneError> {
        self.validate()?;
        let sph = &self.sph;
        let b_const = sph.tait_b();
        let g = sph.gravity.length();
        let up = if g > 0.0 { -sph.gravity / g } else { Vec3::Y };
        let mut out = Vec::with_capacity(self.particle_count() as usize);
        for block in &self.blocks {
            let dx = block.spacing();
            let dims = block.lattice_dims();
            let mass = sph.rest_density * dx * dx * dx;
            // The free surface is the block's highest corner along -g.
            let corners = [block.min, block.max];
            let mut top = f32::NEG_INFINITY;
            for cx in corners {
                for cy in corners {
                    for cz in corners {
                        top = top.max(Vec3::new(cx.x, cy.y, cz.z).dot(up));
                    }
                }
            }
            for k in 0..dims.z {
                for j in 0..dims.y {
                    for i in 0..dims.x {
                        let p = block.min + (UVec3::new(i, j, k).as_vec3() + Vec3::splat(0.5)) * dx;
                        // Half a spacing, less a little: a face on a lattice mid-plane keeps the
                        // points half a spacing from it on every side, whatever the round-off.
                        if self.solids().any(|c| c.distance(p).0 < (0.5 - 1e-3) * dx) {
                            continue;
                        }
                        let density = if block.hydrostatic {
                            let depth = (top - p.dot(up)).max(0.0);
                            kernel::tait_density(sph.rest_density * g * depth, sph.rest_density, b_const, sph.gamma)
                        } else {
                            sph.rest_density
                        };
                        let h = kernel::smoothing_length(mass, density, sph.sigma);
                        out.push(Particle::new(p, block.velocity, mass, density, h));
                    }
                }
            }
        }
        Ok(out)
    }
}


#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_scenes_are_valid_and_sized() {
        for name in SceneDescription::BUILTIN {
            let scene = SceneDescription::builtin(name, None).unwrap();
            scene.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            let n = scene.particle_count();
            assert!(n > 1000, "{name}: {n}");
        }
        let dam = SceneDescription::dam_break(Some(8000));
        assert_eq!(dam.particle_count(), 20 * 40 * 10);
        let paper = SceneDescription::paper(Some(19_964));
        let n = paper.particle_count() as f64;
        assert!((n - 19_964.0).abs() / 19_964.0 < 0.05, "paper scene has {n} particles");
    }

    #[test]
    fn ron_round_trip() {
        let scene = SceneDescription::dam_break(Some(2000));
        let text = scene.to_ron();
        let back = SceneDescription::from_ron(&text).unwrap();
        assert_eq!(scene, back);
        // The level: colliders with a motion, an emitter and a drain.
        let level = SceneDescription::level(None);
        let text = level.to_ron();
        assert!(text.contains("Oscillate") && text.contains("emitters") && text.contains("drains"), "{text}");
        assert_eq!(SceneDescription::from_ron(&text).unwrap(), level);
        let paddle = level.colliders.iter().find(|c| c.motion.is_some()).unwrap();
        let quarter = paddle.at_time(2.5 / 4.0);
        assert!((quarter.translation.x - paddle.translation.x - 0.08).abs() < 1e-5 && quarter.linear_velocity.length() < 1e-5);
        let start = paddle.at_time(0.0);
        assert!((start.linear_velocity.x - 0.08 * std::f32::consts::TAU / 2.5).abs() < 1e-5);
        // Missing parameter sections take their defaults.
        let minimal = "(name: \"m\", domain: (min: (0, 0, 0), max: (1, 1, 1), cell_size: 0.01), \
                       blocks: [(min: (0, 0, 0), max: (0.2, 0.2, 0.2), sampling: Spacing(0.02))])";
        let m = SceneDescription::from_ron(minimal).unwrap();
        assert_eq!(m.sph, SphParams::default());
        assert!(m.blocks[0].hydrostatic);
        assert_eq!(m.particle_count(), 1000);
        assert!(matches!(SceneDescription::from_ron("(name: 3)"), Err(SceneError::Parse(_))));
    }

    #[test]
    fn asset_presets_load_and_validate() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "ron") {
                let scene = SceneDescription::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                scene.validate().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert!(scene.particle_count() > 0);
                names.push(scene.name.clone());
            }
        }
        names.sort();
        assert_eq!(names, ["dam_break", "hydrostatic", "paper", "ramp"]);
        // The ramp preset's mesh collider comes from the OBJ file beside it (a relative path
        // from the scene file's folder), recorded resolved, and no particle starts inside it.
        let ramp = SceneDescription::load(&dir.join("ramp.ron")).unwrap();
        let crate::collider::ColliderShape::Mesh(mesh) = &ramp.colliders[0].shape else { panic!("{:?}", ramp.colliders[0].shape) };
        assert_eq!((mesh.mesh().triangles.len(), mesh.source()), (8, Some(dir.join("ramp.obj").as_path())));
        assert!(ramp.to_ron().contains("ramp.obj"));
        assert_eq!(SceneDescription::from_ron(&ramp.to_ron()).unwrap(), ramp, "the resolved path reads back");
        let at = ramp.colliders[0].translation;
        let particles = ramp.spawn_particles().unwrap();
        assert!(particles.iter().all(|p| !mesh.contains_exactly(p.position - at)));
        // The dam-break preset is the built-in scene.
        assert_eq!(SceneDescription::load(&dir.join("dam_break.ron")).unwrap(), SceneDescription::dam_break(None));
    }

    #[test]
    fn bad_scenes_are_refused() {
        let base = SceneDescription::dam_break(Some(2000));
        let mut s = base.clone();
        s.blocks[0].max.x = 10.0;
        assert_eq!(s.validate(), Err(SceneError::BlockOutsideDomain(0)));
        let mut s = base.clone();
        s.blocks[0].max.y = s.blocks[0].min.y;
        assert_eq!(s.validate(), Err(SceneError::EmptyBlock(0)));
        let mut s = base.clone();
        s.blocks[0].sampling = BlockSampling::Spacing(base.domain.cell_size * 0.5);
        assert!(matches!(s.validate(), Err(SceneError::SpacingBelowCell { index: 0, .. })));
        let mut s = base.clone();
        s.adaptive.particle_capacity = 100;
        assert!(matches!(s.validate(), Err(SceneError::OverCapacity { capacity: 100, .. })));
        let mut s = base.clone();
        s.domain.max = Vec3::splat(base.domain.cell_size * 2.0);
        assert!(matches!(s.validate(), Err(SceneError::DomainTooSmall { .. })));
        let mut s = base.clone();
        s.domain.cell_size = 1e-7;
        assert!(matches!(s.validate(), Err(SceneError::TooManyVoxels { .. })));
        // A large box is accepted: nothing is proportional to its volume (a 20 m x 5 m x 20 m
        // level around the dam-break block: 2.5 * 10^11 voxels of 2 mm).
        let mut s = base.clone();
        s.domain.max = Vec3::new(20.0, 5.0, 20.0);
        assert!(s.validate().is_ok(), "{:?}", s.validate());
        let mut s = base.clone();
        s.domain.min.x = f32::NAN;
        assert!(matches!(s.validate(), Err(SceneError::NotFinite(_))));
        let mut s = base.clone();
        s.sph.speed_of_sound = 0.0;
        assert!(matches!(s.validate(), Err(SceneError::Param(_))));
        let mut s = base.clone();
        s.blocks[0].max = s.blocks[0].min + Vec3::splat(1e-4);
        assert_eq!(s.validate(), Err(SceneError::NoParticles(0)));
        let msg = SceneError::OverCapacity { particles: 9, capacity: 4 }.to_string();
        assert!(msg.contains("capacity"));
        assert!(SceneDescription::resolve("no_such_scene", None).unwrap_err().to_string().contains("dam_break"));
    }

    #[test]
    fn the_still_tank_touches_every_wall_at_any_resolution() {
        // A gap between the lattice and a wall is a free surface: the tank would not start at rest.
        for n in [500, 2000, 4000, 6000, 9000, 20_000, 60_000] {
            let scene = SceneDescription::hydrostatic(Some(n));
            let dx = scene.blocks[0].spacing();
            let ps = scene.spawn_particles().unwrap();
            let (lo, hi) = ps.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(p.position), hi.max(p.position)));
            let gap_lo = lo - scene.domain.min;
            let gap_hi = Vec3::new(scene.domain.max.x, scene.blocks[0].max.y, scene.domain.max.z) - hi;
            for gap in [gap_lo, gap_hi] {
                assert!((gap - Vec3::splat(0.5 * dx)).abs().max_element() < 1e-3 * dx, "{n} particles: gaps {gap_lo} / {gap_hi}, dx {dx}");
            }
            let count = ps.len() as f32;
            assert!(count > 0.6 * n as f32 && count < 1.6 * n as f32, "{n} particles asked, {count} made");
        }
    }

    #[test]
    fn spawned_particles_fill_the_block_hydrostatically() {
        let scene = SceneDescription::hydrostatic(Some(2000));
        let ps = scene.spawn_particles().unwrap();
        assert_eq!(ps.len() as u64, scene.particle_count());
        let rho0 = scene.sph.rest_density;
        for p in &ps {
            assert!(scene.blocks[0].min.cmple(p.position).all() && p.position.cmple(scene.blocks[0].max).all());
            assert!(p.density >= rho0 && p.density < 1.01 * rho0);
        }
        // Deeper is denser.
        let low = ps.iter().min_by(|a, b| a.position.y.total_cmp(&b.position.y)).unwrap();
        let high = ps.iter().max_by(|a, b| a.position.y.total_cmp(&b.position.y)).unwrap();
        assert!(low.density > high.density);
    }
}
