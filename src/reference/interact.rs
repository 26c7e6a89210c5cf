//! Pass 3, **interact** (paper section 5.3 step 3), in gather form: for each particle `a`, over all
//! neighbours `b` with `|x_a - x_b| < 2 max(h_a, h_b)`:
//!
//! ```text
//! kappa_ab   = mass correction of Eq 6-7 (1 for equal particles)
//! m_c,b      = kappa_ab m_b if h_b > h_a, else m_b      (the neighbourhood weight, Eq 6)
//! grad W_ab  = (dW/dr(r, h_a) + dW/dr(r, h_b)) / 2 * (x_a - x_b) / r
//! d rho_a/dt = sum_b m_b (v_a - v_b) . grad W_ab                                    (Eq 4)
//! dv_a/dt    = -sum_b m_b (P_a / rho_a^2 + P_b / rho_b^2 + Pi_ab) grad W_ab        (Eq 2, Eq 5)
//! Pi_ab      = -alpha c_s mu_ab / rho_ab  if v_ab . x_ab < 0, else 0                (Monaghan)
//! mu_ab      = h_ab (v_ab . x_ab) / (r^2 + 0.01 h_ab^2)
//! chi_a      = sum m_c,b x_b / sum m_c,b  over r < 2 h_a                             (Eq 8)
//! ```
//!
//! **Where the mass correction goes.** The paper applies Eq 6-7 to every contribution. We apply it
//! to the neighbourhood measures that classify particles (Eq 8 and the delta sum), where its
//! purpose (a large neighbour must not dominate a small particle's mass centre, Fig. 1) holds, and
//! not to Eq 2 and Eq 4 (unless `AdaptiveParams::mass_correction_in_dynamics`): any pair factor below
//! 1 breaks the discrete identity `sum_b m_b / rho_b grad W_ab = 0` across an interface between
//! particle sizes, so a uniform pressure pushes there (three times harder than without it, see the
//! test `the_pair_factor_triples_the_push_of_a_uniform_pressure_at_a_size_interface`), and a resting
//! adaptive tank churns with speeds of order `sqrt(P / rho0)`. The averaged kernel already handles
//! unequal `h` consistently (the usual variable-h SPH, Monaghan 2005). Only larger neighbours are
//! discounted in Eq 8: discounting the smaller children of a split made the parents beside them look
//! like surface particles and split too, layer after layer.
//!
//! The pair terms of Eq 2 and Eq 4 are bitwise symmetric in `a, b`, so pair forces are equal and
//! opposite.
//!
//! **Two gathers.** The paper evaluates Eq 4 and Eq 2 in one pass and then advances both `rho` and
//! `v` from the same old state. For the acoustic mode of the fluid that is the explicit Euler
//! method, which amplifies every pressure wave at any time step (we measured a still tank blowing up
//! within 0.1 s even at a Courant number of 0.1). We therefore gather twice: [`interact_density`]
//! computes `d rho/dt` (and Eq 8) from `x^n, v^n`; the density is advanced; [`interact_forces`]
//! then computes Eq 2 with the new pressures. In `(rho, v)` this is the symplectic Euler method,
//! stable under the usual CFL bound.
//!
//! **Walls.** Each wall of the domain is a mirror: a particle within reach of a wall also interacts
//! with the mirror images of the particles near it (position reflected, normal velocity reversed),
//! including its own image. This is the free-slip ghost-particle boundary; it keeps the density
//! and pressure of wall particles consistent and counts walls as full neighbourhoods for Eq 8, so
//! the floor is not mistaken for a free surface. Corners use the combined reflections.

use bevy::math::Vec3;
use rayon::prelude::*;

use super::neighbors::NeighbourGrid;
use crate::kernel;
use crate::params::{AdaptiveParams, SphParams};
use crate::particle::Particle;
use crate::boundary::{BoxBoundary, Mirror};

pub use crate::particle::Interaction;

/// Constants of the interaction, derived once per step from the parameters.
#[derive(Clone, Copy, Debug)]
pub struct InteractionConstants {
    /// Rest density `rho0`.
    pub rest_density: f32,
    /// Tait `B`.
    pub b: f32,
    /// Tait `gamma`.
    pub gamma: f32,
    /// Speed of sound `c_s`.
    pub speed_of_sound: f32,
    /// Artificial viscosity `alpha`.
    pub viscosity: f32,
    /// Weigh neighbours by the Eq 6-7 mass correction in the neighbourhood measures (Eq 8 and the
    /// delta sum): a larger neighbour counts with `kappa`, an equal or smaller one fully.
    pub mass_correction: bool,
    /// Also apply the pair factor `kappa` in the continuity (Eq 4) and momentum (Eq 2) equations,
    /// the paper's literal reading.
    pub mass_correction_in_dynamics: bool,
}

impl InteractionConstants {
    /// From the SPH parameters.
    pub fn new(sph: &SphParams, adaptive: &AdaptiveParams) -> Self {
        Self {
            rest_density: sph.rest_density,
            b: sph.tait_b(),
            gamma: sph.gamma,
            speed_of_sound: sph.speed_of_sound,
            viscosity: sph.viscosity,
            mass_correction: adaptive.mass_correction,
            mass_correction_in_dynamics: adaptive.mass_correction_in_dynamics,
        }
    }
}


/// Calls `f(j, mirror, x_b, r_vec, r2)` for every neighbour `b` of particle `i` (real particles
/// and wall mirror images: `x_b` is the image's position, `mirror` maps `b`'s vectors onto it)
/// with `0 < r < 2 max(h_a, h_b)`, in the order (level, mirror, z, y, x, index) that the GPU's
/// `neighbours.wgsl` follows; returns the candidates (particles of the visited cells, tested by
/// distance) and the table slots read. Every gather of the reference (both WCSPH passes, the
/// DFSPH neighbour lists) goes through it.
#[inline]
pub(crate) fn for_each_neighbour(
    i: usize,
    particles: &[Particle],
    grid: &NeighbourGrid,
    boundary: &BoxBoundary,
    mirror_buf: &mut Vec<Mirror>,
    mut f: impl FnMut(usize, &Mirror, Vec3, Vec3, f32),
) -> (u32, u32) {
    let a = &particles[i];
    let (xa, ha) = (a.position, a.h);
    let (mut candidates, mut slots) = (0u32, 0u32);
    for (level, lv) in grid.levels().levels.iter().enumerate() {
        if lv.h_hi <= 0.0 {
            continue;
        }
        let radius = kernel::SUPPORT * ha.max(lv.h_hi);
        boundary.mirrors(xa, radius, mirror_buf);
        for (mi, mirror) in mirror_buf.iter().enumerate() {
            slots += grid.for_each_in_sphere(level, mirror.apply(xa), radius, |j| {
                candidates += 1;
                let j = j as usize;
                if mi == 0 && j == i {
                    return;
                }
                let b = &particles[j];
                let xb = mirror.apply(b.position);
                let r_vec = xa - xb;
                let r2 = r_vec.length_squared();
                let support = kernel::SUPPORT * ha.max(b.h);
                if r2 >= support * support || r2 == 0.0 {
                    return;
                }
                f(j, mirror, xb, r_vec, r2);
            });
        }
    }
    (candidates, slots)
}

/// The density pass: fills `density_rate` (Eq 4), `centre_offset` (Eq 8), `neighbour_mass`,
/// `neighbours` and `candidates` of each particle from positions and velocities. `grid` must be
/// built over the same positions and `h`.
pub fn interact_density(particles: &[Particle], grid: &NeighbourGrid, boundary: &BoxBoundary, k: &InteractionConstants) -> Vec<Interaction> {
    (0..particles.len())
        .into_par_iter()
        .with_min_len(256)
        .map_init(Vec::new, |mirror_buf, i| {
            let a = &particles[i];
            let (xa, va, ha) = (a.position, a.velocity, a.h);
            let support_a2 = (kernel::SUPPORT * ha) * (kernel::SUPPORT * ha);
            let (mut drho, mut chi, mut msum, mut neighbours) = (0.0f32, Vec3::ZERO, 0.0f32, 0u32);
            let (candidates, slots) = for_each_neighbour(i, particles, grid, boundary, mirror_buf, |j, mirror, xb, r_vec, r2| {
                let b = &particles[j];
                let vb = mirror.apply_velocity(b.velocity);
                neighbours += 1;
                let r = r2.sqrt();
                let mb = b.mass * dynamics_correction(k, ha, b.h, r);
                let grad = kernel::kernel_derivative_sym(r, ha, b.h) / r; // grad W = grad * r_vec
                drho += mb * grad * (va - vb).dot(r_vec);
                if r2 < support_a2 {
                    let mc = b.mass * neighbourhood_correction(k, ha, b.h, r);
                    chi += mc * (xb - xa); // sum m_c (x_b - x_a)
                    msum += mc;
                }
            });
            Interaction {
                acceleration: Vec3::ZERO,
                density_rate: drho,
                centre_offset: if msum > 0.0 { -chi / msum } else { Vec3::ZERO },
                neighbour_mass: msum / a.mass,
                neighbours,
                candidates,
                slots,
                _pad: 0,
            }
        })
        .collect()
}

/// The force pass: writes the pressure + viscosity acceleration (Eq 2 with Eq 5 and `Pi_ab`) into
/// `interactions[i].acceleration`, from the densities (already advanced by the density pass).
pub fn interact_forces(
    particles: &[Particle],
    grid: &NeighbourGrid,
    boundary: &BoxBoundary,
    k: &InteractionConstants,
    interactions: &mut [Interaction],
) {
    let pressure_terms: Vec<f32> = particles
        .iter()
        .map(|p| kernel::tait_pressure(p.density, k.rest_density, k.b, k.gamma) / (p.density * p.density))
        .collect();
    interactions.par_iter_mut().enumerate().with_min_len(256).for_each_init(Vec::new, |mirror_buf, (i, out)| {
        let a = &particles[i];
        let (va, ha, pa) = (a.velocity, a.h, pressure_terms[i]);
        let mut acc = Vec3::ZERO;
        for_each_neighbour(i, particles, grid, boundary, mirror_buf, |j, mirror, _xb, r_vec, r2| {
            let b = &particles[j];
            let vb = mirror.apply_velocity(b.velocity);
            let r = r2.sqrt();
            let mb = b.mass * dynamics_correction(k, ha, b.h, r);
            let grad = kernel::kernel_derivative_sym(r, ha, b.h) / r;
            let vr = (va - vb).dot(r_vec);
            let pi = monaghan_pi(k, vr, r2, ha, b.h, a.density, b.density);
            acc -= mb * (pa + pressure_terms[j] + pi) * grad * r_vec;
        });
        out.acceleration = acc;
    });
}

/// Both passes on a fixed state (density pass, then the force pass with the same densities);
/// used by tests and tools that want all terms of one configuration.
pub fn interact(particles: &[Particle], grid: &NeighbourGrid, boundary: &BoxBoundary, k: &InteractionConstants) -> Vec<Interaction> {
    let mut out = interact_density(particles, grid, boundary, k);
    interact_forces(particles, grid, boundary, k, &mut out);
    out
}

/// Monaghan's artificial viscosity `Pi_ab` (module docs) for `vr = v_ab . x_ab`; 0 for a
/// receding pair. Shared by the WCSPH force pass and the DFSPH gather.
#[inline]
pub(crate) fn monaghan_pi(k: &InteractionConstants, vr: f32, r2: f32, ha: f32, hb: f32, rho_a: f32, rho_b: f32) -> f32 {
    if vr < 0.0 {
        let h_ab = 0.5 * (ha + hb);
        let mu = h_ab * vr / (r2 + 0.01 * h_ab * h_ab);
        -k.viscosity * k.speed_of_sound * mu / (0.5 * (rho_a + rho_b))
    } else {
        0.0
    }
}

/// The pair factor of Eq 2 and Eq 4: 1, or `kappa` when the correction is applied to the dynamics.
#[inline]
pub(crate) fn dynamics_correction(k: &InteractionConstants, ha: f32, hb: f32, r: f32) -> f32 {
    if k.mass_correction_in_dynamics { kernel::mass_correction(ha, hb, r) } else { 1.0 }
}

/// The weight of neighbour `b` in `a`'s neighbourhood measures (Eq 8, delta).
#[inline]
pub(crate) fn neighbourhood_correction(k: &InteractionConstants, ha: f32, hb: f32, r: f32) -> f32 {
    if k.mass_correction { kernel::neighbourhood_mass_correction(ha, hb, r) } else { 1.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::merge::momentum_scale;
    use bevy::prelude::default;
    use crate::scene::FluidDomain;

    /// The domain's walls (the interaction uses their mirrors only).
    fn walls(domain: &FluidDomain) -> BoxBoundary {
        BoxBoundary::new(domain, &SphParams::default())
    }

    fn cloud(n: usize, seed: u64) -> Vec<Particle> {
        let mut s = seed;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| {
                let x = Vec3::new(0.4 + 0.2 * rnd(), 0.4 + 0.2 * rnd(), 0.4 + 0.2 * rnd());
                let v = Vec3::new(rnd(), rnd(), rnd()) - Vec3::splat(0.5);
                let m = if rnd() < 0.3 { 4e-3 } else { 1e-3 };
                let rho = 1000.0 + 10.0 * rnd();
                Particle::new(x, v, m, rho, kernel::smoothing_length(m, rho, 1.3))
            })
            .collect()
    }

    #[test]
    fn pair_forces_are_equal_and_opposite() {
        // Far from the walls, internal forces sum to zero (momentum conservation).
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::ONE, cell_size: 0.01 };
        let ps = cloud(2000, 11);
        let grid = NeighbourGrid::build(&ps, &domain);
        let k = InteractionConstants::new(&SphParams::default(), &AdaptiveParams { mass_correction_in_dynamics: true, ..AdaptiveParams::default() });
        let out = interact(&ps, &grid, &walls(&domain), &k);
        let total: bevy::math::DVec3 = ps.iter().zip(&out).map(|(p, o)| (p.mass * o.acceleration).as_dvec3()).sum();
        let scale: f64 = ps.iter().zip(&out).map(|(p, o)| (p.mass * o.acceleration.length()) as f64).sum();
        assert!(scale > 0.0);
        assert!(total.length() < 1e-5 * scale, "net internal force {total} vs scale {scale}");
        // And the density rate of a rigid translation is zero.
        let moved: Vec<Particle> = ps.iter().map(|p| Particle { velocity: Vec3::new(0.3, -0.2, 0.1), ..*p }).collect();
        let out = interact(&moved, &grid, &walls(&domain), &k);
        assert!(out.iter().all(|o| o.density_rate.abs() < 1e-2), "rigid motion changes density");
        let _ = momentum_scale(&ps);
    }

    #[test]
    fn matches_brute_force_sum() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::ONE, cell_size: 0.01 };
        let ps = cloud(400, 5);
        let grid = NeighbourGrid::build(&ps, &domain);
        let k = InteractionConstants::new(&SphParams::default(), &AdaptiveParams { mass_correction: false, ..AdaptiveParams::default() });
        let out = interact(&ps, &grid, &walls(&domain), &k);
        for i in [0usize, 17, 123] {
            let a = &ps[i];
            let (mut n, mut drho) = (0u32, 0.0f64);
            for (j, b) in ps.iter().enumerate() {
                let r = a.position.distance(b.position);
                if j != i && r < 2.0 * a.h.max(b.h) {
                    n += 1;
                    let g = kernel::kernel_derivative_sym(r, a.h, b.h) / r;
                    drho += (b.mass * g * (a.velocity - b.velocity).dot(a.position - b.position)) as f64;
                }
            }
            assert_eq!(out[i].neighbours, n);
            assert!((out[i].density_rate as f64 - drho).abs() < 1e-3 * (1.0 + drho.abs()));
        }
    }

    /// A coarse cubic lattice under a fine one (14 spacings where the coarse one has 8: near the
    /// `4^(-1/3)` size ratio of a split), in a box of mirror walls at a uniform pressure: the only
    /// inhomogeneity is the interface between sizes.
    fn two_size_lattice(dx: f32, density: f32) -> (FluidDomain, Vec<Particle>) {
        let n = 8;
        let l = n as f32 * dx;
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::splat(l), cell_size: dx / 4.0 };
        let fine = l / 14.0;
        let mut ps = Vec::new();
        for (spacing, y0, layers) in [(dx, 0.0, n / 2), (fine, 0.5 * l, ((0.5 * l) / fine).round() as u32)] {
            let m = 1000.0 * spacing * spacing * spacing;
            let across = (l / spacing).round() as u32;
            for k in 0..across {
                for j in 0..layers {
                    for i in 0..across {
                        let x = Vec3::new(i as f32 + 0.5, 0.0, k as f32 + 0.5) * spacing + Vec3::new(0.0, y0 + (j as f32 + 0.5) * spacing, 0.0);
                        ps.push(Particle::new(x, Vec3::ZERO, m, density, kernel::smoothing_length(m, density, 1.3)));
                    }
                }
            }
        }
        (domain, ps)
    }

    #[test]
    fn the_pair_factor_triples_the_push_of_a_uniform_pressure_at_a_size_interface() {
        // The main cause of the churning adaptive tank: with the Eq 6-7 pair factor in Eq 2, a
        // uniform pressure pushes about three times harder across an interface between particle
        // sizes (measured: 0.54 against 0.18 P/(rho h); what remains without it is the kernel
        // average's error at an abrupt jump of h, which a split's gradual layer does not show).
        let dx = 0.01;
        let density = 1003.0;
        let (domain, ps) = two_size_lattice(dx, density);
        let sph = SphParams::default();
        let grid = NeighbourGrid::build(&ps, &domain);
        let pressure = kernel::tait_pressure(density, sph.rest_density, sph.tait_b(), sph.gamma);
        let scale = pressure / (density * 1.3 * dx); // P / (rho h): the acceleration of an O(1) imbalance
        let interface = 0.5 * domain.max.y;
        let mean_push = |in_dynamics: bool| {
            let k = InteractionConstants::new(&sph, &AdaptiveParams { mass_correction_in_dynamics: in_dynamics, ..default() });
            let out = interact(&ps, &grid, &walls(&domain), &k);
            let near: Vec<f32> = ps
                .iter()
                .zip(&out)
                .filter(|(p, _)| (p.position.y - interface).abs() < 2.0 * dx)
                .map(|(_, o)| o.acceleration.length())
                .collect();
            near.iter().sum::<f32>() / near.len() as f32 / scale
        };
        let with_factor = mean_push(true);
        let without = mean_push(false);
        println!("mean |a| within 2 dx of the interface, in units of P/(rho h): {with_factor:.4} with the pair factor, {without:.4} without");
        assert!(with_factor > 0.05, "the pair factor should push at the interface: {with_factor}");
        assert!(without < 0.5 * with_factor, "without the pair factor the interface should push far less: {without} vs {with_factor}");
    }

    #[test]
    fn walls_push_back() {
        let domain = FluidDomain { min: Vec3::ZERO, max: Vec3::ONE, cell_size: 0.01 };
        // A compressed particle next to the floor is pushed up by its mirror image.
        let mut p = Particle::new(Vec3::new(0.5, 0.004, 0.5), Vec3::ZERO, 1e-3, 1010.0, 0.013);
        p.velocity.y = -0.1;
        let grid = NeighbourGrid::build(&[p], &domain);
        let out = interact(&[p], &grid, &walls(&domain), &InteractionConstants::new(&SphParams::default(), &AdaptiveParams { mass_correction_in_dynamics: true, ..AdaptiveParams::default() }));
        assert!(out[0].acceleration.y > 0.0);
        assert!(out[0].density_rate > 0.0, "approaching the wall compresses");
        assert_eq!(out[0].neighbours, 1);
    }
}
