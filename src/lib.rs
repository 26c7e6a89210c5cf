//! # bevy_adaptive_sph
//!
//! A real-time fluid for Bevy: Smoothed Particle Hydrodynamics (divergence-free by default, the
//! paper's weakly compressible model as an option) with adaptive sampling (particles split into four near the surface and merge deep inside), drawn by ray
//! casting a metaball isosurface, after Zhang, Solenthaler & Pajarola, *Adaptive Sampling and
//! Rendering of Fluids on the GPU* (2008).
//!
//! The crate has five layers:
//! - [`params`], [`scene`], [`control`]: the parameters and the scene as documented Bevy
//!   resources and components, validated with typed errors;
//! - [`kernel`]: every formula of the method in one place;
//! - [`reference`](mod@reference): the CPU reference solver, the whole adaptive step in plain Rust, the oracle the
//!   GPU passes are tested against;
//! - [`sim`]: the GPU engine (one WGSL compute shader per pass, each paired with its Rust driver)
//!   and [`AdaptiveSphPlugin`](sim::plugin::AdaptiveSphPlugin), which runs it in Bevy's render world;
//! - [`render`]: the metaball ray-cast material (section 6) and the GPU-built grid of surface
//!   metaballs it walks, plus helpers to render without a window ([`render::offscreen`]).
//!
//! ## Getting started (Bevy)
//! ```no_run
//! use bevy::prelude::*;
//! use bevy_adaptive_sph::prelude::*;
//!
//! App::new()
//!     .add_plugins((DefaultPlugins, AdaptiveSphPlugins))
//!     .insert_resource(SphParams { speed_of_sound: 30.0, ..default() })
//!     .add_systems(Startup, |mut commands: Commands| {
//!         commands.spawn(FluidDomain::new(Vec3::ZERO, Vec3::new(1.6, 0.8, 0.6)));
//!         commands.spawn(FluidBlock::new(Vec3::ZERO, Vec3::new(0.4, 0.6, 0.6)));
//!     })
//!     .add_systems(Update, |stats: Res<FluidStats>| info!("{} particles", stats.particles))
//!     .run();
//! ```
//! The simulation runs entirely on the GPU: the particle count, the dispatch sizes and the time
//! step live in GPU buffers; [`FluidStats`](stats::FluidStats) arrives asynchronously from a small
//! statistics buffer. [`SimulationControl`](control::SimulationControl) pauses, steps, paces and
//! resets: by default each frame takes the steps that keep the water at real speed, within a GPU
//! time budget per frame measured with timestamp queries ([`StepPacing`](control::StepPacing)); an invalid parameter change is refused (the previous value kept), logged, and reported
//! in [`ParamRejection`](control::ParamRejection).
//!
//! The fluid is drawn automatically in any app that renders 3-D (see [`render`]): a box around
//! the domain carries [`FluidMaterial`](render::FluidMaterial), whose fragment shader ray-casts the
//! surface metaballs and writes depth, so the water and the scene's objects hide each other. Tune
//! its look with [`MetaballParams`](params::MetaballParams); `debug_view` shows the particles
//! coloured like the paper's Fig. 9.
//!
//! ## Getting started (CPU reference)
//! ```no_run
//! use bevy_adaptive_sph::prelude::*;
//!
//! let scene = SceneDescription::dam_break(Some(8_000));
//! let mut solver = ReferenceSolver::new(&scene).expect("valid scene");
//! for _ in 0..100 {
//!     let stats = solver.step().expect("stable step");
//!     println!("t = {:.4} s, {} particles", stats.time, stats.particles);
//! }
//! ```
//!
//! ## The step (docs/architecture.md, "One step")
//! ```text
//! 1. bin      voxel = round((x - min) / s); inner particles -> 2 round((x - min) / 2s)
//! 2. merge    particles sharing a voxel -> one: m = sum m_i, x, v, rho mass-weighted
//! 3. interact d rho/dt = sum m v_ab . grad W                                (Eq 4)
//!             dv/dt = -sum m (P_a/rho_a^2 + P_b/rho_b^2 + Pi_ab) grad W    (Eq 2)
//!             P = B ((rho/rho0)^7 - 1), B = rho0 c_s^2 / 7                 (Eq 5)
//!             m_c = kappa(V of Eq 7) m for a larger neighbour, else m     (Eq 6-7)
//!             chi = sum m_c x / sum m_c                                     (Eq 8)
//! 4. update   symplectic Euler, walls, h = sigma (m/rho)^(1/3)              (Eq 3)
//!             surface: |x - chi| > t_s h or sum m_c / m < delta; inner: |x - chi| < t_i h
//!    split    surface and m > epsilon_m -> 4 children, m/4, tetrahedron of radius alpha h
//!             epsilon_m >= rho (sqrt(9/8) s / (alpha sigma))^3              (Eq 9)
//! 5. surface  compact the surface particles into the render buffer
//!
//! Still water: the mass correction weighs only the classification (Eq 8, delta), not Eq 2 and
//! Eq 4, where a pair factor below 1 makes a uniform pressure push at every interface between
//! particle sizes (see `reference::interact` and `AdaptiveParams::mass_correction_in_dynamics`).
//! then, per frame (render):
//!    grid     sort the surface metaballs (radius r_s = c1 h) into a uniform grid
//!    material per pixel: t_low = first S_p entry, t_high = first S'_p entry (radius c2 r_s),
//!             bisect F = sum H exp(-(d/r_s)^2 / (2 sigma^2)) = C on [t_low, t_high] (Eq 10-14)
//! ```
//!
//! ## Pressure solvers (docs/architecture.md, "Pressure solvers")
//! `SphParams::solver` picks what steps 3-4 do. `Wcsph` is the paper's weakly compressible model
//! above: the time step is bound by the speed of sound, `dt <= C h_min / (c_s + v_max)` (about
//! 0.1 ms at 5 mm). `Dfsph` (the default) is divergence-free SPH (Bender & Koschier 2017), on the
//! GPU and in the CPU reference, with `dt <= C h_min / v_max` (about 1 ms): at the same accuracy
//! it measured 6-7x the simulated seconds per wall second on lavapipe, 10-15x on the CPU reference over
//! the first steps and 5-7x over 0.3 s (README):
//! ```text
//! density    rho_a = (m_a W(0, h_a) + sum m_b W_ab) / lambda          (summed; lambda: lattice bias)
//! factor     alpha_a = rho_a / (|sum m_b grad W_ab|^2 + m_a sum m_b |grad W_ab|^2)
//! solves     k_a += alpha_a (D rho_a / Dt)           (divergence, until below divergence_tolerance)
//!            k_a += alpha_a (rho*_a - rho0) / dt^2   (constant density, until below solver_tolerance)
//!            v_a -= dt sum m_b (dk_a / rho_a + dk_b / rho_b) grad W_ab   (projected Jacobi, no tension)
//! ```
//! Both solves stop on the GPU once converged (no readback); iterations and the error reach
//! `FluidStats`.
//!
//! ## Solids (docs/architecture.md, "Colliders", "Triangle meshes", "Floating bodies")
//! Under DFSPH the water flows around [`FluidCollider`](sim::collider_sync::FluidCollider)
//! entities (a cuboid, sphere, capsule, cylinder, half-space or closed triangle mesh,
//! [`collider::ColliderShape`]; a mesh from the entity's `Mesh3d` through
//! [`FluidMeshCollider`](sim::collider_sync::FluidMeshCollider), from raw triangles or an OBJ
//! file through [`collider::ColliderMesh`]). Each is a volume boundary: its solid share of a
//! particle's kernel support counts as water at rest density,
//! ```text
//! density    rho_a += rho0 V_c(x_a, h_a)    V_c: the solid's share of the support (0 beyond 2h)
//! stiffness  v_a   -= scale (k_a / rho_a) rho0 grad V_c
//! force      F_c    = sum_a m_a (k'_a / dt + k_a) / rho_a rho0 grad V_c + contacts' -m_a dv_a / dt
//! ```
//! and a particle closer than `CONTACT_MARGIN h` is put back along the normal. A mesh is read
//! from a signed distance grid sampled once ([`sdf`]). The force on each collider comes back in
//! [`FluidForces`](sim::collider_sync::FluidForces); the `avian` feature couples rigid bodies
//! with it, and without a physics engine a [`FluidFloatingBody`](sim::collider_sync::FluidFloatingBody)
//! (or a scene file's `bodies`, [`body::FloatingBody`]) is integrated from it by the plugin and
//! the runner. The plugin poses the colliders once a frame; through the frame's steps the GPU
//! carries each on along its velocity, `x(t) = x_0 + v (t - t_0)` and a turn of `|omega| (t - t_0)`
//! ([`collider::PosedCollider::advanced`]), from the time its [`collider::PoseExtrapolation`]
//! names (a held dynamic body is not moved). [`FluidEmitter`](scene::FluidEmitter) pours water in and
//! [`FluidDrain`](drain::FluidDrain) takes it out, its mass counted in `FluidStats::removed_mass`.
//!
//! ## Precision (docs/architecture.md, "Precision")
//! [`Precision::Fp16`](sim::precision::Precision) is the paper's FP16 mode where it is safe:
//! each particle's `h` and solver warm start and most of the per-step interaction record are
//! stored in half precision (`pack2x16float`, no device feature; the flags share `h`'s word), so
//! a particle record is 40 bytes instead of 48 and an interaction record 28 instead of 48; position, velocity, density
//! and mass stay `f32` (they accumulate; mass stays exact). Insert the resource before the app
//! runs (`app.insert_resource(Precision::Fp16)`), or use `--precision fp16` in the runner.
//!
//! ## Feature flags
//! The simulation and the material are always built (bevy features `bevy_render`,
//! `bevy_core_pipeline`, `bevy_pbr`, `bevy_window`).
//! - `window`: winit on X11 with mouse and keyboard, for windowed apps (the examples);
//!   [`render::offscreen::headless_app`] then leaves winit out.
//! - `egui`: `ui::SphEguiPlugin`, the parameter panel with statistics and plots (implies
//!   `window`; doc comments become tooltips through bevy's `reflect_documentation`). Its logic is
//!   in [`panel`], which needs no feature.
//! - `avian`: `sim::avian::SphAvianPlugin`, which couples avian3d rigid bodies to the water (the
//!   water's force and torque on each body, the bodies as moving colliders).
#![deny(missing_docs)]

pub mod body;
pub mod boundary;
pub mod collider;
pub mod control;
pub mod drain;
pub mod gpu;
pub mod grid;
pub mod kernel;
pub mod neighbours;
pub mod output;
pub mod overrides;
pub mod panel;
pub mod params;
pub mod particle;
pub mod reference;
pub mod render;
pub mod scene;
pub mod sdf;
pub mod sim;
pub mod stats;
#[cfg(feature = "egui")]
pub mod ui;

/// The types most users need.
pub mod prelude {
    pub use crate::params::{AdaptiveParams, MetaballParams, ParamError, ParamWarning, PressureSolver, SphParams};
    pub use crate::sim::precision::Precision;
    pub use crate::particle::{Particle, ParticleFlags};
    pub use crate::reference::{ReferenceSolver, SolverError};
    pub use crate::scene::{BlockSampling, FluidBlock, FluidDomain, FluidEmitter, SceneDescription, SceneError};
    pub use crate::control::{FluidPipelines, ParamRejection, SimulationControl, SimulationStatus, StepPacing};
    pub use crate::render::{FluidMaterial, FluidRenderPlugin, FluidSurface};
    pub use crate::sim::plugin::{AdaptiveSphPlugin, AdaptiveSphPlugins, SphRenderSystems, SphSystems};
    pub use crate::sim::collider_sync::{FluidCollider, FluidColliderPath, FluidColliderVelocity, FluidFloatingBody, FluidForces, FluidMeshCollider, FluidMeshColliderRefused};
    pub use crate::body::FloatingBody;
    #[cfg(feature = "avian")]
    pub use crate::sim::avian::{avian_collider, SphAvianPlugin, SphAvianSystems};
    pub use crate::collider::{ColliderMotion, ColliderShape, PoseExtrapolation, PosedCollider};
    pub use crate::drain::{DrainShape, FluidDrain};
    pub use crate::stats::{AdaptivityMonitor, FluidStats, GpuPhaseTimes};
    #[cfg(feature = "egui")]
    pub use crate::ui::SphEguiPlugin;
}
