//! Typed errors of the GPU layer: what a simulation, a pass or a render grid could not be built
//! from, with the limit, the pipeline or the binding named.

use super::context::BufferKind;
use super::pipelines::PipelineError;

/// Why a binding could not be made by name ([`super::pipelines::Kernel::bind`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BindingProblem {
    /// No buffer was given for the WGSL variable.
    Missing,
    /// The buffer lacks the usage the declaration needs.
    Usage {
        /// The WGSL declaration.
        declared: BufferKind,
        /// The buffer's usages.
        usages: wgpu::BufferUsages,
    },
}

/// A binding of a kernel that could not be made.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BindingError {
    /// The kernel's label (`sph:pipeline:...`).
    pub kernel: &'static str,
    /// The WGSL variable.
    pub name: String,
    /// `@group`.
    pub group: u32,
    /// `@binding`.
    pub binding: u32,
    /// What is wrong.
    pub problem: BindingProblem,
}

impl std::fmt::Display for BindingError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Self { kernel, name, group, binding, problem } = self;
        match problem {
            BindingProblem::Missing => write!(f, "{kernel}: no buffer given for the WGSL binding `{name}` (@group({group}) @binding({binding}))"),
            BindingProblem::Usage { declared, usages } => write!(f, "{kernel}: `{name}` is declared {declared:?} but its buffer has usages {usages:?}"),
        }
    }
}

impl std::error::Error for BindingError {}

/// Why the GPU simulation (or one of its passes, an emitter or the render grid) could not be
/// created.
#[derive(Clone, Debug, PartialEq)]
pub enum GpuSimError {
    /// More particles than the capacity.
    OverCapacity {
        /// Particles given.
        particles: usize,
        /// Buffer capacity.
        capacity: u32,
    },
    /// A buffer would exceed the device's limit.
    BufferTooLarge {
        /// What.
        what: &'static str,
        /// Bytes needed.
        bytes: u64,
        /// The device's `max_storage_buffer_binding_size`.
        limit: u64,
    },
    /// A buffer given to a pass to hold its transient data is too small for it.
    BufferTooSmall {
        /// What the pass would keep there.
        what: &'static str,
        /// The buffer's size (bytes).
        bytes: u64,
        /// Bytes needed.
        needed: u64,
    },
    /// A hashed table whose size is not a power of two.
    TableSize {
        /// Which table.
        what: &'static str,
        /// The size given.
        size: u32,
    },
    /// A shader or pipeline of the set failed to build (it names the pipeline).
    Pipeline(PipelineError),
    /// A buffer could not be bound.
    Binding(BindingError),
    /// An emitter's nozzle holds no particle or more than one pass can emit.
    EmitterLayer {
        /// Particles in one layer.
        particles: usize,
        /// The most one layer may hold.
        max: usize,
    },
    /// An emitter's particles would be lighter than the scene's lightest (the neighbour grid is
    /// sized by it).
    EmitterTooLight {
        /// The emitter's particle mass (kg).
        mass: f32,
        /// Its spacing (m).
        spacing: f32,
        /// The scene's lightest particle (kg).
        lightest: f32,
    },
    /// The drains are invalid (degenerate, outside the domain, too many, or overlapping an
    /// emitter); the message names the drain.
    Drain(String),
    /// More colliders than one simulation holds.
    TooManyColliders {
        /// Colliders given.
        colliders: usize,
        /// [`MAX_COLLIDERS`](super::engine::MAX_COLLIDERS).
        max: usize,
    },
    /// A collider that fails [`crate::collider::PosedCollider::validate`].
    Collider {
        /// Its index in the list given.
        index: usize,
        /// What is wrong.
        error: crate::collider::ColliderError,
    },
    /// Colliders with the weakly compressible solver, whose passes do not read them.
    CollidersNeedDfsph,
}

impl std::fmt::Display for GpuSimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GpuSimError::OverCapacity { particles, capacity } => write!(f, "{particles} particles exceed the GPU capacity of {capacity}"),
            GpuSimError::BufferTooLarge { what, bytes, limit } => write!(
                f,
                "the {what} buffer needs {bytes} bytes, more than this device's max_storage_buffer_binding_size of {limit}"
            ),
            GpuSimError::BufferTooSmall { what, bytes, needed } => write!(f, "the buffer given for the {what} holds {bytes} bytes, {needed} needed"),
            GpuSimError::TableSize { what, size } => write!(f, "the {what} table needs a power-of-two size, not {size}"),
            GpuSimError::Pipeline(e) => write!(f, "GPU pipeline failed: {e}"),
            GpuSimError::Binding(e) => write!(f, "GPU binding failed: {e}"),
            GpuSimError::EmitterLayer { particles, max } => write!(f, "FluidEmitter: a layer of {particles} particles (allowed 1..={max})"),
            GpuSimError::EmitterTooLight { mass, spacing, lightest } => write!(
                f,
                "FluidEmitter: particles of {mass} kg (spacing {spacing}) are lighter than the scene's lightest ({lightest} kg): use a spacing at least the blocks'"
            ),
            GpuSimError::Drain(e) => write!(f, "{e}"),
            GpuSimError::TooManyColliders { colliders, max } => write!(f, "{colliders} colliders, more than the {max} one simulation holds"),
            GpuSimError::Collider { index, error } => write!(f, "collider {index}: {error}"),
            GpuSimError::CollidersNeedDfsph => write!(f, "colliders need the DFSPH solver (SphParams::solver = Dfsph); the weakly compressible passes do not read them"),
        }
    }
}

impl std::error::Error for GpuSimError {}

impl From<PipelineError> for GpuSimError {
    fn from(e: PipelineError) -> Self {
        GpuSimError::Pipeline(e)
    }
}

impl From<BindingError> for GpuSimError {
    fn from(e: BindingError) -> Self {
        GpuSimError::Binding(e)
    }
}
