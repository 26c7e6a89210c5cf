//! Rendering: the fluid surface as a ray-cast metaball isosurface (paper section 6), inside Bevy's
//! scene, with depth.
//!
//! ## Theory
//! Only surface particles are rendered. Each is a metaball
//! ```text
//!   f_p(x) = H exp(-(d / r_s)^2 / (2 sigma_m^2)),   d = |x - x_p| < r_s = c1 h_p      (Eq 10)
//!   F(x) = sum_p f_p(x) = C,   C = f(c2)                                           (Eq 11)
//!   f(c2) / f(1) = c3  =>  sigma_m = sqrt((1 - c2^2) / (2 ln c3))                   (Eq 12)
//!   |f'(c2)| = c4      =>  H = c4 sigma_m^2 / (c2 exp(-c2^2 / (2 sigma_m^2)))       (Eq 13)
//! ```
//! A lone metaball's surface is the sphere of radius `c2 r_s`; inside the sphere `S'_p` of that
//! radius `F >= C` whatever the neighbours. Per pixel, along the ray `x(t) = E + R t`:
//! `t_low` is the first entry into a support sphere `S_p`, `t_high` the first entry into an inner
//! sphere `S'_p`; the metaballs entered before `t_high` are the ones that matter, and
//! `F(x(t)) = C` (Eq 14) is solved by bisection on `[t_low, t_high]`. When no `S'_p` is hit the ray
//! steps from `t_low` by `Delta` ([`MetaballParams::march_steps`](crate::params::MetaballParams)
//! times) before giving up.
//!
//! ## Pipeline
//! 1. The simulation's last pass writes the surface list (`vec4(position, h)` per surface
//!    particle) on the GPU.
//! 2. [`grid::RenderGrid`] (compute, every frame, after the steps and before the cameras) sorts the
//!    metaballs into a uniform grid: each cell lists every metaball whose `S_p` overlaps it.
//! 3. [`material::FluidMaterial`] on the proxy box of the grid: its fragment shader walks the grid
//!    cells along the ray (3-D DDA) to bracket the ray, evaluates `F` at a point from the one cell
//!    holding it, bisects, shades with the analytic normal `-grad F` (Schlick Fresnel reflection of
//!    the sky colour, Beer-Lambert absorption through the thickness found by casting back from the
//!    far side, Blinn-Phong specular from the scene's directional lights) and writes
//!    `@builtin(frag_depth)`, so the fluid and the scene occlude each other.
//!
//! The debug view ([`MetaballParams::debug_view`](crate::params::MetaballParams)) puts every
//! particle in the grid as a small sphere coloured by its flags, like the paper's Fig. 9.
//!
//! The cost follows the surface: inner particles are not in the grid, so a deeper body of water
//! with the same free surface costs the same to draw.

pub mod grid;
pub mod material;
pub mod offscreen;
pub mod plugin;
pub mod reference;

pub use material::FluidMaterial;
pub use plugin::{FluidRenderPlugin, FluidSurface};
