//! The **divergence-free SPH** pressure solver (Bender & Koschier 2015, 2017), selected by
//! [`SphParams::solver`] = [`PressureSolver::Dfsph`](crate::params::PressureSolver): the reference
//! twin of the GPU passes to come, and the `--solver dfsph` of the CPU backend.
//!
//! One step, after the merge and before the split (paper's adaptive scheme unchanged around it):
//!
//! ```text
//! neighbour lists   pairs (a, b) with r < 2 max(h_a, h_b), walls' mirror images included,
//!                   grad W_ab = kappa_ab (dW/dr(r, h_a) + dW/dr(r, h_b)) / 2 (x_a - x_b) / r
//! density           rho_a = (m_a W(0, h_a) + sum_b m_b kappa_ab (W(r, h_a) + W(r, h_b)) / 2) / lambda
//!                   (lambda: the kernel sum of the cubic lattice, `kernel::lattice_sum(sigma)`, ~1.009)
//! factor            alpha_a = rho_a / (|sum_b m_b grad W_ab|^2 + m_a sum_b m_b |grad W_ab|^2)
//! divergence solve  v_a -= sum_b m_b (k'_a / rho_a + k'_b / rho_b) grad W_ab,
//!                   k'_a += alpha_a D rho_a / Dt, D rho_a / Dt = sum_b m_b (v_a - v_b) . grad W_ab
//!                   until mean(max(D rho / Dt, 0)) dt / rho0 < divergence_tolerance
//! time step         dt = min(time_step, C h_min / v_max, 0.25 sqrt(h_min / a_max)),
//!                   v_max counting the colliders' surface speed
//! non-pressure      v* = v + dt (g + viscosity)       (Monaghan's Pi_ab, as the WCSPH solver,
//!                                                       on the step's starting velocities, in the gather)
//! density solve     rho*_a = rho_a - t_a + dt sum_b m_b (v*_a - v*_b) . grad W_ab   (t_a: tolerated jump, below)
//!                   k_a += alpha_a (rho*_a - (1 - g) max(rho_a - t_a - rho0, 0) - rho0) / dt^2   (g: STATIC_RELEASE)
//!                   v*_a -= dt sum_b m_b (dk_a / rho_a + dk_b / rho_b) grad W_ab
//!                   until mean(max(rho* - rho0, 0)) / rho0 < solver_tolerance
//! positions         x += dt v*, walls (the boundary seam), classify (Eq 8, delta), h by Eq 3
//! ```
//!
//! `kappa_ab` is the Eq 6-7 pair factor when `AdaptiveParams::mass_correction_in_dynamics` is
//! set (1 otherwise, the default, as in the WCSPH solver); the mass centre and the delta sum that
//! classify particles use the neighbourhood correction exactly as [`super::interact`] does.
//!
//! **Derivation of `alpha` with unequal masses.** A stiffness `k_a` moves `a` by
//! `-dt k_a / rho_a sum_b m_b grad W_ab` and each neighbour `b` by `+dt m_a k_a / rho_a grad W_ab`;
//! the predicted density of `a` then changes by `-dt^2 k_a / rho_a (|sum_b m_b grad W_ab|^2 + m_a
//! sum_b m_b |grad W_ab|^2)`. Setting that to `-(rho*_a - rho0)` gives the factor above (with equal
//! masses, Bender & Koschier's). The stiffness is the pressure over the density, `k = P / rho`.
//!
//! **Only compression.** Both solves are projected: a stiffness never drops below zero (no
//! tension), but an iteration may lower it where it overshot; the errors count only compression.
//! The free surface, where the summed density is deficient, gets no pressure, as in DFSPH.
//! The divergence solve skips particles with fewer than [`SPARSE_NEIGHBOURS`] neighbours.
//!
//! **Warm start.** The constant-density solve starts from half the stiffness of the last step
//! ([`Particle::warm_start`]`[0]`; [`DENSITY_WARM_START`], measured); split children inherit
//! their parent's (it is intensive), merges take the mass-weighted mean, so a still tank keeps
//! most of its hydrostatic pressure from step to step. The divergence solve starts cold.
//!
//! **Relaxation.** The Jacobi increments are relaxed by [`RELAXATION`]: with this kernel's wide
//! support the unrelaxed iteration diverges (see there). A compressed packing can still take the
//! relaxed iteration past its stability bound; the [`Safeguard`] sees the error grow and cuts the
//! relaxation of the rest of that solve.
//!
//! **Static compression, released by half a step.** The compression a particle already has at
//! the start of the step (`rho_a - t_a - rho0`, the summed density above rest) is aimed at only by
//! [`STATIC_RELEASE`] per step (Baumgarte-style, as the position correction of rigid-body contact
//! solvers); the compression the step's velocities would add is aimed at in full, and the
//! tolerance is checked on the whole predicted compression, so the mean density error stays below
//! the tolerance. Removing the static compression within one step is what made the resting tank
//! breathe: a few Jacobi iterations cannot rebuild the low-frequency (hydrostatic) part of the
//! halved warm start, so the tank sank until its error met the tolerance, and the step that met it
//! threw the whole tank up (`tests/validation/dfsph.rs`, the 3,456-particle tank: v_max 0.055-0.079
//! m/s over 0.3-1.0 s before, at most 0.016 after).
//!
//! **Smoothing length.** `h = sigma (m / rho0)^(1/3)`: Eq 3 at the rest density, which the solve
//! holds to its tolerance. Eq 3 with the summed density would feed a compression back into the
//! sum (a smaller `h` raises the particle's own `m W(0, h)`), and at the free surface, where the
//! sum lacks the missing neighbours, it would swell the support.
//!
//! **Adaptivity.** The solve runs between the merge and the split on the particle set of that
//! step: merged and split particles enter it with their own mass and `h`, the density is summed
//! afresh each step, the stiffness warm start is carried as described. A merge or split changes
//! its products' summed density at once; a rise of more than [`JUMP_THRESHOLD`] of `rho0` in one
//! step is tolerated (`t_a`, [`Particle::warm_start`]`[1]`) and released by [`JUMP_RELEASE`] a
//! step, so the products are not kicked. See `docs/architecture.md` ("Pressure solvers").

use bevy::math::Vec3;
use rayon::prelude::*;

use super::interact::{dynamics_correction, for_each_neighbour, monaghan_pi, neighbourhood_correction, Interaction, InteractionConstants};
use super::neighbors::NeighbourGrid;
use crate::boundary::{BoxBoundary, Mirror};
use super::solids::{add_forces, solid_terms, solve_forces, zero_forces};
use crate::collider::{ColliderForce, PosedCollider, CONTACT_MARGIN};
use crate::kernel;
use crate::params::{AdaptiveParams, SphParams};
use crate::particle::{Particle, ParticleFlags};

/// Particles with fewer neighbours than this get no divergence correction (a sparse surface
/// particle's velocity divergence is not that of a continuum; SPlisHSPlasH uses 20 in 3-D).
pub const SPARSE_NEIGHBOURS: u32 = 20;

/// The fewest iterations of the constant-density solve (Bender & Koschier: 2).
pub const MIN_DENSITY_ITERATIONS: u32 = 2;

/// The fewest iterations of the divergence solve.
pub const MIN_DIVERGENCE_ITERATIONS: u32 = 1;

/// The relaxation of the Jacobi increments. With the ~70 neighbours of `sigma = 1.3` the largest
/// eigenvalue of the diagonally scaled operator is about 3.7 (test
/// `the_relaxation_keeps_the_jacobi_iteration_stable`), so the unrelaxed iteration diverges (and
/// so would 0.55: `0.55 * 3.7 > 2`); `0.45 * 3.7 = 1.67 < 2`. Measured on the `hydrostatic` tank (3,456 and 8,192
/// particles, fixed, 1 s, CPU reference, with [`STATIC_RELEASE`]): 0.45 took 5.3 and 9.7
/// iterations a step where 0.35 took 6.9 and 12.6, equally still after 0.3 s.
pub const RELAXATION: f32 = 0.45;

/// The share of a particle's static compression (its summed density above `rho0` at the start
/// of the step, less the tolerated jump) that the constant-density solve aims to remove in one
/// step (see the module docs). Measured on the `hydrostatic` tank (CPU reference, fixed
/// sampling, largest v_max over 0.3-1.0 s): 0.5 keeps the 3,456- and 8,192-particle tanks at
/// 0.016 and 0.022 m/s (kinetic energy at most 2.2e-5 and 2.8e-5 J, mean density of the inner
/// particles 0.10% above `rho0`); 1 (the whole compression at once, with the relaxation then
/// 0.35) let them breathe at 0.079 and 0.078 m/s (1.1e-3 and 1.9e-3 J).
pub const STATIC_RELEASE: f32 = 0.5;

/// The share of the last constant-density solve's stiffness that starts the next one. Measured
/// on the `hydrostatic` tank (2,000 particles, 1.2 s, CPU reference): with the whole stiffness the
/// tank keeps a kinetic energy of 6.3e-4 J (v_max 0.05-0.1 m/s), with half of it 2.7e-5 J (v_max
/// 0.02-0.03 m/s, the weakly compressible solver's 3.8e-5 J and 0.019 m/s); SPlisHSPlasH also
/// starts from half.
pub const DENSITY_WARM_START: f32 = 0.5;

/// A summed density that rose by more than this share of `rho0` since the particle's last step
/// (a merge or split made it: their products' sums jump by 1-8%, a moving particle's by far less
/// than the solve's tolerance) is not removed at once: the excess is tolerated and released over
/// the following steps ([`JUMP_RELEASE`]). Removing it within one 1 ms step kicked the products
/// at 0.1-0.5 m/s and stirred the adaptive still tank.
pub const JUMP_THRESHOLD: f32 = 0.003;

/// The share of a tolerated density excess released (left for the solve to remove) each step.
pub const JUMP_RELEASE: f32 = 0.2;

/// The Chebyshev weight of iteration `iteration` of a solve (Wang 2015) from the previous
/// iteration's `omega`, for the estimated spectral radius `rho` of the relaxed Jacobi iteration
/// (`SphParams::solver_acceleration`): 1, then `2 / (2 - rho^2)`, then `4 / (4 - rho^2 omega)`,
/// falling towards the optimal relaxation `2 / (1 + sqrt(1 - rho^2))`. With `rho = 0` every
/// weight is exactly 1. The GPU's `dfsph_check` computes the same sequence (to round-off, where
/// it fuses operations).
pub fn chebyshev_weight(iteration: u32, omega: f32, rho: f32) -> f32 {
    let r2 = rho * rho;
    match iteration {
        0 => 1.0,
        1 => 2.0 / (2.0 - r2),
        _ => 4.0 / (4.0 - r2 * omega),
    }
}

/// One particle's projected, relaxed Jacobi update of its stiffness `k` toward `target`, with
/// the solve's relaxation `relaxation` ([`RELAXATION`] unless the [`Safeguard`] lowered it), the
/// Chebyshev weight `omega` and its previous increment `previous` (the semi-iterative
/// extrapolation `k + omega (k_jacobi - k) + (omega - 1) (k - k_before)`; exactly the plain update
/// at `omega = 1`); the GPU's `finish_rates` is the same.
pub fn jacobi_update(k: f32, target: f32, relaxation: f32, omega: f32, previous: f32) -> f32 {
    if omega == 1.0 {
        (k + relaxation * target).max(0.0)
    } else {
        (k + omega * (relaxation * target) + (omega - 1.0) * previous).max(0.0)
    }
}

/// What the [`Safeguard`] does to the relaxation when it sees the iteration diverge.
pub const SAFEGUARD_FACTOR: f32 = 0.5;

/// The divergence safeguard of a solve's relaxed Jacobi iteration. The relaxed iteration
/// converges while `RELAXATION * lambda_max(D^-1 A) < 2`; on the lattice `lambda_max` is about
/// 3.7 (1.67 with the relaxation), but a compressed packing raises it: in the dam break's collapsing
/// column at 3,255 particles (step 112, particles by the back wall near the floor, 0.44 h from
/// their nearest neighbour where the lattice has 0.77 h) it reached 4.8 (2.16 with the
/// relaxation), and the iteration's highest mode, a checkerboard of alternating stiffness, grew by
/// 8% an iteration until the step threw particles at 10^5 m/s. The mode alternates, so the mean
/// error zigzags; it grows when an error exceeds the one two iterations before (the same phase).
/// Then the relaxation of the rest of the solve is multiplied by [`SAFEGUARD_FACTOR`] (stable up
/// to twice the `lambda_max` each time), and two more iterations are watched before the next cut.
/// A converging solve's errors fall from one same-phase iteration to the next, so it never
/// fires there. The GPU's `dfsph_check` keeps the same words (`SOLVER_RELAXATION`,
/// `SOLVER_ERRORS`, `SOLVER_WATCHED`) and decides alike.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Safeguard {
    /// The relaxation of the next update.
    pub relaxation: f32,
    /// The last two errors (the latest first).
    errors: [f32; 2],
    /// Errors seen since the start or the last cut.
    watched: u32,
}

impl Default for Safeguard {
    fn default() -> Self {
        Self { relaxation: RELAXATION, errors: [0.0; 2], watched: 0 }
    }
}

impl Safeguard {
    /// After an iteration that did not converge, with its mean error.
    pub fn observe(&mut self, error: f32) {
        if self.watched >= 2 && error > self.errors[1] {
            self.relaxation *= SAFEGUARD_FACTOR;
            self.watched = 0;
        }
        self.errors = [error, self.errors[0]];
        self.watched += 1;
    }
}

/// The fixed point of the solves' error sums: a particle's error (dimensionless, at most 1) counts
/// `round(error * ERROR_SCALE)`; the sum of these integers is exact in any order, which the GPU,
/// summing with atomics, needs (`SOLVER_ERROR_*` words). The resolution of the mean is far below any
/// tolerance (1e-6 per particle).
pub const ERROR_SCALE: f32 = 1_048_576.0;

/// A particle's error in the fixed point of [`ERROR_SCALE`] (errors above 1 count as 1).
#[inline]
fn quantised_error(error: f32) -> u64 {
    (error.min(1.0) * ERROR_SCALE).round() as u64
}

/// One neighbour of a particle, kept for the solver's iterations.
#[derive(Clone, Copy, Debug)]
struct Pair {
    /// The neighbour's index (bits 3..) and, in bits 0-2, the mirror it is seen through: bit `a`
    /// set reverses its vectors' component `a` (16 bytes a pair: the iterations stream them).
    jf: u32,
    /// `m_b grad W_ab` (with the pair factor), kg/m^4.
    mgrad: Vec3,
}

impl Pair {
    #[inline]
    fn j(&self) -> usize {
        (self.jf >> 3) as usize
    }

    #[inline]
    fn flip(&self) -> u32 {
        self.jf & 7
    }
}

#[inline]
fn flip(v: Vec3, bits: u32) -> Vec3 {
    Vec3::new(
        if bits & 1 != 0 { -v.x } else { v.x },
        if bits & 2 != 0 { -v.y } else { v.y },
        if bits & 4 != 0 { -v.z } else { v.z },
    )
}

#[inline]
fn flip_bits(m: &Mirror) -> u32 {
    (m.sign.x < 0.0) as u32 | ((m.sign.y < 0.0) as u32) << 1 | ((m.sign.z < 0.0) as u32) << 2
}

/// How one solve ended.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    /// Iterations run.
    pub iterations: u32,
    /// The last measured mean error (dimensionless, see the module docs).
    pub error: f32,
    /// Whether the error reached the tolerance within the iteration cap.
    pub converged: bool,
    /// The relaxation the solve ended with: [`RELAXATION`], or less where the [`Safeguard`] cut it.
    pub relaxation: f32,
}

/// What a DFSPH step did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DfsphReport {
    /// The time step taken (s).
    pub dt: f32,
    /// The divergence solve.
    pub divergence: SolveReport,
    /// The constant-density solve.
    pub density: SolveReport,
}

/// The per-particle quantities of one solve.
struct Fields {
    /// Neighbour lists.
    pairs: Vec<Vec<Pair>>,
    /// Summed density (kg/m^3).
    rho: Vec<f32>,
    /// `alpha` of the module docs; 0 for a particle without neighbours.
    alpha: Vec<f32>,
    /// The colliders' density gradient `g_a = sum_c rho0 grad V_c` (kg/m^4; the volume
    /// boundary, `docs/architecture.md` "Colliders"); zero away from colliders.
    solid_gradient: Vec<Vec3>,
    /// `f_a = sum_c rho0 grad V_c . v_c(x_a)`, the solids' motion in the density rate (kg/m^3/s).
    solid_flux: Vec<f32>,
}

/// The constants of a DFSPH step.
#[derive(Clone, Copy, Debug)]
pub struct DfsphConstants {
    /// The gathers' constants (rest density, viscosity, speed of sound, mass correction).
    pub interaction: InteractionConstants,
    /// Gravity (m/s^2).
    pub gravity: Vec3,
    /// `SphParams::sigma`.
    pub sigma: f32,
    /// `SphParams::time_step`: the largest step (s).
    pub max_time_step: f32,
    /// `SphParams::courant`.
    pub courant: f32,
    /// `SphParams::solver_tolerance`.
    pub tolerance: f32,
    /// `SphParams::divergence_tolerance`.
    pub divergence_tolerance: f32,
    /// `SphParams::solver_max_iterations`.
    pub max_iterations: u32,
    /// `SphParams::solver_acceleration`: the spectral radius of the Chebyshev weights (0: none).
    pub acceleration: f32,
}

impl DfsphConstants {
    /// From the parameters.
    pub fn new(sph: &SphParams, adaptive: &AdaptiveParams) -> Self {
        Self {
            interaction: InteractionConstants::new(sph, adaptive),
            gravity: sph.gravity,
            sigma: sph.sigma,
            max_time_step: sph.time_step,
            courant: sph.courant,
            tolerance: sph.solver_tolerance,
            divergence_tolerance: sph.divergence_tolerance,
            max_iterations: sph.solver_max_iterations,
            acceleration: sph.solver_acceleration,
        }
    }
}

/// The neighbour lists, summed densities, factors and classification measures of a particle set
/// (`grid` built over the same positions and `h`). Fills `interactions`, whose `acceleration` is
/// the viscous one (Monaghan's `Pi_ab` on the step's starting velocities).
#[allow(clippy::too_many_arguments)]
fn gather(
    particles: &[Particle],
    grid: &NeighbourGrid,
    boundary: &BoxBoundary,
    colliders: &[PosedCollider],
    k: &InteractionConstants,
    sigma: f32,
    scratch: &mut DfsphScratch,
    interactions: &mut Vec<Interaction>,
) -> Fields {
    // The summation's bias on the cubic lattice the scenes are sampled on (see `lattice_sum`).
    let k_norm = 1.0 / kernel::lattice_sum(sigma);
    // The lists of the last step keep their allocations.
    let mut lists = std::mem::take(&mut scratch.pairs);
    lists.resize_with(particles.len(), Vec::new);
    let rows: Vec<(f32, f32, Interaction, Vec3, f32)> = lists
        .par_iter_mut()
        .enumerate()
        .with_min_len(128)
        .map_init(Vec::new, |mirror_buf, (i, pairs)| {
            let a = &particles[i];
            let (xa, ha) = (a.position, a.h);
            let support_a2 = (kernel::SUPPORT * ha) * (kernel::SUPPORT * ha);
            pairs.clear();
            let (mut rho, mut sum_grad, mut sum_grad2) = (a.mass * kernel::kernel(0.0, ha) * k_norm, Vec3::ZERO, 0.0f32);
            let (mut chi, mut msum, mut viscous) = (Vec3::ZERO, 0.0f32, Vec3::ZERO);
            let (mut own, mut own_grad2, mut own_flipped) = (Vec3::ZERO, 0.0f32, Vec3::ZERO);
            let (candidates, slots) = for_each_neighbour(i, particles, grid, boundary, mirror_buf, |j, mirror, xb, r_vec, r2| {
                let b = &particles[j];
                let r = r2.sqrt();
                let mb = b.mass * dynamics_correction(k, ha, b.h, r);
                let (wa, da) = kernel::kernel_and_derivative(r, ha);
                let (wb, db) = kernel::kernel_and_derivative(r, b.h);
                rho += mb * 0.5 * (wa + wb) * k_norm;
                let grad = (0.5 * (da + db) / r) * r_vec;
                let mgrad = mb * grad;
                sum_grad += mgrad;
                sum_grad2 += mgrad.dot(grad);
                pairs.push(Pair { jf: (j as u32) << 3 | flip_bits(mirror), mgrad });
                if j == i {
                    // One of the particle's own mirror images (near a wall, up to seven in a
                    // corner): it moves with the particle, reflected, so its pair responds to the
                    // particle's stiffness twice (see the module docs).
                    own += mgrad;
                    own_grad2 += mgrad.dot(mgrad) / a.mass;
                    own_flipped += flip(mgrad, flip_bits(mirror));
                }
                // Monaghan's viscosity on the step's starting velocities, as in the WCSPH force pass.
                let vr = (a.velocity - mirror.apply_velocity(b.velocity)).dot(r_vec);
                viscous -= monaghan_pi(k, vr, r2, ha, b.h, a.density, b.density) * mgrad;
                if r2 < support_a2 {
                    let mc = b.mass * neighbourhood_correction(k, ha, b.h, r);
                    chi += mc * (xb - xa);
                    msum += mc;
                }
            });
            // The colliders' volume boundary: rho0 V of the support is solid (after the lattice
            // normalisation: the integral has no lattice bias), its gradient rho0 grad V; the
            // solid counts as water at rest in the surface measures (Eq 8, delta).
            let solid = solid_terms(colliders, xa, ha, k.rest_density);
            rho += solid.density;
            chi += solid.moment;
            msum += solid.mass;
            let (solid_gradient, solid_flux) = (solid.gradient, solid.flux);
            // push = the particle's own displacement per unit stiffness, counted for its images
            // and the solids (which mirror its stiffness once); flip(push) . m grad W = push .
            // flip(m grad W) (a reflection is symmetric).
            let push = sum_grad + own + solid_gradient;
            let sum_grad2 = sum_grad2 - own_grad2;
            let denominator = push.dot(sum_grad + solid_gradient) + a.mass * sum_grad2 - push.dot(own_flipped);
            let alpha = if denominator > 0.0 && denominator.is_finite() { rho / denominator } else { 0.0 };
            let inter = Interaction {
                acceleration: viscous,
                density_rate: 0.0,
                centre_offset: if msum > 0.0 { -chi / msum } else { Vec3::ZERO },
                neighbour_mass: msum / a.mass,
                neighbours: pairs.len() as u32,
                candidates,
                slots,
                _pad: 0,
            };
            (rho, alpha, inter, solid_gradient, solid_flux)
        })
        .collect();
    let n = rows.len();
    let mut fields = Fields {
        pairs: lists,
        rho: Vec::with_capacity(n),
        alpha: Vec::with_capacity(n),
        solid_gradient: Vec::with_capacity(n),
        solid_flux: Vec::with_capacity(n),
    };
    interactions.clear();
    for (rho, alpha, inter, g, f) in rows {
        fields.rho.push(rho);
        fields.alpha.push(alpha);
        fields.solid_gradient.push(g);
        fields.solid_flux.push(f);
        interactions.push(inter);
    }
    fields
}

/// Storage a solver keeps between DFSPH steps (the neighbour lists' allocations).
#[derive(Clone, Debug, Default)]
pub struct DfsphScratch {
    pairs: Vec<Vec<Pair>>,
}

/// `sum_b m_b (v_a - v_b) . grad W_ab` for every particle (the velocity divergence's density rate).
fn density_rates(fields: &Fields, v: &[Vec3], out: &mut [f32]) {
    out.par_iter_mut().enumerate().with_min_len(256).for_each(|(i, rate)| {
        let va = v[i];
        let fluid: f32 = fields.pairs[i].iter().map(|p| (va - flip(v[p.j()], p.flip())).dot(p.mgrad)).sum();
        *rate = fluid + va.dot(fields.solid_gradient[i]) - fields.solid_flux[i];
    });
}

/// `v_a -= scale sum_b m_b (dk_a / rho_a + dk_b / rho_b) grad W_ab`.
fn apply_stiffness(fields: &Fields, dk: &[f32], scale: f32, v: &mut [Vec3]) {
    v.par_iter_mut().enumerate().with_min_len(256).for_each(|(i, va)| {
        let ka = dk[i] / fields.rho[i];
        let mut dv = ka * fields.solid_gradient[i];
        for p in &fields.pairs[i] {
            let j = p.j();
            dv += (ka + dk[j] / fields.rho[j]) * p.mgrad;
        }
        *va -= scale * dv;
    });
}

/// A projected Jacobi solve: `residual(rates) -> per-particle target increments`. Shared by both
/// solves; see the module docs. `stiffness` holds the warm start on entry and the result on exit.
#[allow(clippy::too_many_arguments)]
fn solve(
    fields: &Fields,
    v: &mut [Vec3],
    stiffness: &mut [f32],
    scale: f32,
    min_iterations: u32,
    max_iterations: u32,
    tolerance: f32,
    acceleration: f32,
    step: impl Fn(usize, f32) -> (f32, f32) + Sync,
) -> SolveReport {
    let n = v.len();
    // The warm start acts first (a cold start has nothing to apply).
    if stiffness.iter().any(|k| *k != 0.0) {
        apply_stiffness(fields, stiffness, scale, v);
    }
    let mut rates = vec![0.0f32; n];
    let mut dk = vec![0.0f32; n];
    let mut report = SolveReport::default();
    let mut omega = 1.0f32;
    let mut guard = Safeguard::default();
    while report.iterations < max_iterations {
        let relaxation = guard.relaxation;
        omega = chebyshev_weight(report.iterations, omega, acceleration);
        density_rates(fields, v, &mut rates);
        // (increment, error) per particle from its rate.
        let error_sum: u64 = dk
            .par_iter_mut()
            .zip(stiffness.par_iter_mut())
            .enumerate()
            .with_min_len(512)
            .map(|(i, (d, k))| {
                let (target, error) = step(i, rates[i]);
                // `d` holds the previous iteration's increment (0 at the first).
                let next = jacobi_update(*k, target, relaxation, omega, *d);
                *d = next - *k;
                *k = next;
                quantised_error(error)
            })
            .sum();
        // As the GPU's dfsph_check: the fixed-point sum, then the mean in f32.
        report.error = if n > 0 { error_sum as f32 / ERROR_SCALE / n as f32 } else { 0.0 };
        if report.error <= tolerance && report.iterations >= min_iterations {
            report.converged = true;
            break;
        }
        guard.observe(report.error);
        apply_stiffness(fields, &dk, scale, v);
        report.iterations += 1;
    }
    report.relaxation = guard.relaxation;
    // An error measured before the last correction is the solve's figure; if it was never below
    // the tolerance, the solve did not converge.
    report
}

/// One DFSPH step over `particles` (see the module docs): the velocities, positions, densities,
/// `h`, flags and warm starts are advanced; `interactions` gets the classification measures (and
/// the neighbour counts) that the split reads. `previous_dt` scales the divergence tolerance.
// The solver's state (particles, scratch, the interactions the split reads) and its inputs: one
// call per step from `ReferenceSolver::dfsph_phase`, the twin of the pass sequence.
#[allow(clippy::too_many_arguments)]
pub fn step(
    particles: &mut [Particle],
    grid: &NeighbourGrid,
    boundary: &BoxBoundary,
    k: &DfsphConstants,
    adaptive: &AdaptiveParams,
    previous_dt: f32,
    scratch: &mut DfsphScratch,
    interactions: &mut Vec<Interaction>,
) -> DfsphReport {
    step_with_colliders(particles, grid, boundary, &[], k, adaptive, previous_dt, scratch, interactions).0
}

/// [`step`] with solids besides the walls: their volume boundary in the density, the factor, the
/// rates and the stiffness' velocity change (`docs/architecture.md`, "Colliders"), and a contact
/// projection after the walls' ([`PosedCollider::resolve`] at [`CONTACT_MARGIN`] of `h`).
/// Returns the report and the fluid's force on each collider ([`ColliderForce`]: the reaction to
/// the boundary's share of both solves' velocity changes, `m_a (k'_a / dt + k_a) / rho_a g_a`, and
/// to the contacts' `m_a dv_a / dt`).
#[allow(clippy::too_many_arguments)]
pub fn step_with_colliders(
    particles: &mut [Particle],
    grid: &NeighbourGrid,
    boundary: &BoxBoundary,
    colliders: &[PosedCollider],
    k: &DfsphConstants,
    adaptive: &AdaptiveParams,
    previous_dt: f32,
    scratch: &mut DfsphScratch,
    interactions: &mut Vec<Interaction>,
) -> (DfsphReport, Vec<ColliderForce>) {
    let rho0 = k.interaction.rest_density;
    let fields = gather(particles, grid, boundary, colliders, &k.interaction, k.sigma, scratch, interactions);
    let n = particles.len();
    let mut v: Vec<Vec3> = particles.iter().map(|p| p.velocity).collect();
    let mut report = DfsphReport::default();

    // Divergence solve: k' in m^2/s, v -= sum m (k'_a/rho_a + k'_b/rho_b) grad W (no dt).
    // The divergence solve starts cold (its warm start measured alike at 0 and 0.5).
    let mut kv = vec![0.0f32; n];
    // The tolerated density excess (see JUMP_THRESHOLD): the last step's, less its release, or the
    // jump of this step's sum above the threshold; never more than the particle's compression.
    let tolerated: Vec<f32> = particles
        .iter()
        .zip(&fields.rho)
        .map(|(p, &rho)| {
            let jump = rho - p.density - JUMP_THRESHOLD * rho0;
            (p.warm_start[1] * (1.0 - JUMP_RELEASE)).max(jump).min(rho - rho0).max(0.0)
        })
        .collect();
    let dt_estimate = previous_dt.clamp(1e-7, k.max_time_step);
    report.divergence = solve(&fields, &mut v, &mut kv, 1.0, MIN_DIVERGENCE_ITERATIONS, k.max_iterations, k.divergence_tolerance, k.acceleration, |i, rate| {
        if interactions[i].neighbours < SPARSE_NEIGHBOURS {
            // No correction; the projection takes the stiffness to zero.
            return (f32::NEG_INFINITY, 0.0);
        }
        (fields.alpha[i] * rate, rate.max(0.0) * dt_estimate / rho0)
    });

    // Non-pressure accelerations: gravity and the viscosity of the gather.
    let accel = |i: usize| interactions[i].acceleration;

    // The time step from the flow, not the speed of sound.
    let (mut h_min, mut v_max, mut a_max) = (f32::INFINITY, 0.0f32, k.gravity.length());
    for i in 0..n {
        h_min = h_min.min(particles[i].h);
        v_max = v_max.max(v[i].length());
        a_max = a_max.max((accel(i) + k.gravity).length());
    }
    // The colliders' surfaces, like the particles, move at most C h_min per step.
    for c in colliders {
        v_max = v_max.max(c.surface_speed());
    }
    let mut dt = k.max_time_step;
    if h_min.is_finite() {
        if v_max > 0.0 {
            dt = dt.min(k.courant * h_min / v_max);
        }
        if a_max > 0.0 {
            dt = dt.min(0.25 * (h_min / a_max).sqrt());
        }
    }
    report.dt = dt;
    for (vi, inter) in v.iter_mut().zip(interactions.iter()) {
        *vi += dt * (inter.acceleration + k.gravity);
    }

    // Constant-density solve: k in m^2/s^2 (P / rho), v -= dt sum m (dk_a/rho_a + dk_b/rho_b) grad W.
    let mut kd: Vec<f32> = particles.iter().map(|p| DENSITY_WARM_START * p.warm_start[0].max(0.0)).collect();
    let inv_dt2 = 1.0 / (dt * dt);
    report.density = solve(&fields, &mut v, &mut kd, dt, MIN_DENSITY_ITERATIONS, k.max_iterations, k.tolerance, k.acceleration, |i, rate| {
        let start = fields.rho[i] - tolerated[i];
        let predicted = start + dt * rate;
        let aim = predicted - (1.0 - STATIC_RELEASE) * (start - rho0).max(0.0);
        (fields.alpha[i] * (aim - rho0) * inv_dt2, (predicted - rho0).max(0.0) / rho0)
    });

    // The reaction of the colliders' share of both solves' velocity changes.
    let nc = colliders.len();
    let mut forces = solve_forces(colliders, particles, &fields.rho, &kv, &kd, dt, rho0);

    // Positions, walls, contacts, classification, density and h.
    let (rho_lo, rho_hi) = (0.5 * rho0, 2.0 * rho0);
    let contacts = particles.par_iter_mut().enumerate().with_min_len(512).fold(|| zero_forces(nc), |mut acc, (i, p)| {
        let inter = &interactions[i];
        let class = super::update::classify(p, inter, adaptive);
        let mut vel = v[i];
        let mut x = p.position + dt * vel;
        boundary.resolve(&mut x, &mut vel);
        if !colliders.is_empty() {
            for (c, f) in colliders.iter().zip(acc.iter_mut()) {
                let before = vel;
                if c.resolve(&mut x, &mut vel, CONTACT_MARGIN * p.h) {
                    // The solid took the momentum the particle lost.
                    f.add(-p.mass * (vel - before) / dt, x, c.translation);
                }
            }
            // A collider against a wall may push a particle out of the box: the walls win.
            boundary.resolve(&mut x, &mut vel);
        }
        p.position = x;
        p.velocity = vel;
        p.flags = (p.flags & !(ParticleFlags::SURFACE | ParticleFlags::INNER)) | class;
        p.density = fields.rho[i].clamp(rho_lo, rho_hi);
        p.h = kernel::smoothing_length(p.mass, rho0, k.sigma);
        p.warm_start = [kd[i], tolerated[i]];
        acc
    });
    let contacts = contacts.reduce(|| zero_forces(nc), add_forces);
    if nc > 0 {
        forces = add_forces(forces, contacts);
    }
    scratch.pairs = fields.pairs;
    (report, forces)
}

#[cfg(test)]
mod tests;
