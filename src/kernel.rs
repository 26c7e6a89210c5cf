//! Every formula of the method in one place: the SPH kernel, the Tait equation of state, the adaptive
//! smoothing length, the mass correction, the split-mass bound and the metaball functions.
//!
//! These are plain `f32` functions so that the CPU reference solver, the tests and (later) the WGSL
//! library `shaders/common.wgsl` share one statement of each equation. Equation numbers refer to
//! Zhang, Solenthaler & Pajarola, *Adaptive Sampling and Rendering of Fluids on the GPU* (2008).
//!
//! ## Kernel
//! We use the Wendland C2 kernel with support radius `2h`, matching the paper's neighbourhood radius
//! `r_p = 2 h_p` (section 3). With `q = r / h`:
//!
//! ```text
//! W(r, h)     = 21 / (16 pi h^3) * (1 - q/2)^4 * (2q + 1)        for 0 <= q <= 2, else 0
//! dW/dr(r, h) = -105 / (16 pi h^4) * q * (1 - q/2)^3
//! ```
//!
//! Wendland C2 has no pairing instability and a positive-definite Fourier transform, which matters
//! with the 70+ neighbours that `sigma = 1.3` gives. Unequal smoothing lengths are symmetrised by
//! averaging: `W_ab = (W(r, h_a) + W(r, h_b)) / 2` (same for the gradient), so pair forces are equal
//! and opposite.

use std::f32::consts::PI;

/// Ratio of the kernel support radius to the smoothing length `h` (the paper's `r_p = 2 h_p`).
pub const SUPPORT: f32 = 2.0;

/// Wendland C2 kernel `W(r, h)` in 3-D, support `2h`. Unit: 1/m^3.
#[inline]
pub fn kernel(r: f32, h: f32) -> f32 {
    let q = r / h;
    if q >= SUPPORT {
        return 0.0;
    }
    let t = 1.0 - 0.5 * q;
    let t2 = t * t;
    21.0 / (16.0 * PI * h * h * h) * t2 * t2 * (2.0 * q + 1.0)
}

/// Radial derivative `dW/dr (r, h)` of [`kernel`] (non-positive). Unit: 1/m^4.
///
/// The gradient with respect to particle `a` is `dW/dr * (x_a - x_b) / r`.
#[inline]
pub fn kernel_derivative(r: f32, h: f32) -> f32 {
    let q = r / h;
    if q >= SUPPORT {
        return 0.0;
    }
    let t = 1.0 - 0.5 * q;
    -105.0 / (16.0 * PI * h * h * h * h) * q * t * t * t
}

/// [`kernel`] and [`kernel_derivative`] at once (one division, shared powers): `(W, dW/dr)`.
#[inline]
pub fn kernel_and_derivative(r: f32, h: f32) -> (f32, f32) {
    let inv_h = 1.0 / h;
    let q = r * inv_h;
    if q >= SUPPORT {
        return (0.0, 0.0);
    }
    let t = 1.0 - 0.5 * q;
    let t3 = t * t * t;
    let c = 21.0 / (16.0 * PI) * inv_h * inv_h * inv_h;
    (c * t3 * t * (2.0 * q + 1.0), -5.0 * c * inv_h * q * t3)
}

/// The share of a particle's kernel support beyond a plane at signed distance `d` (m) from it,
/// `V(d, h) = integral of W(|y - x|, h) over the half-space beyond the plane` (dimensionless,
/// `0` for `d >= 2h`, `1/2` on the plane, `1` for `d <= -2h`), and its derivative `dV/dd` (1/m).
/// The volume boundary of colliders (`docs/architecture.md`, "Colliders") adds `rho0 V` to a
/// particle's summed density.
///
/// With `s = r / h`, `a = |d| / h`, swapping the order of integration over the plane's parallel
/// slices: `V(a) = 2 pi h^3 integral_a^2 W(s h, h) s (s - a) ds` and `dV/da = -2 pi h^3
/// integral_a^2 W(s h, h) s ds`; the integrands are polynomials of degree 7 and 6, so the 4-point
/// Gauss-Legendre rule on `[a, 2]` is exact (to round-off). For `d < 0`, `V = 1 - V(-d)`.
pub fn boundary_volume(d: f32, h: f32) -> (f32, f32) {
    // Gauss-Legendre nodes and weights on [-1, 1].
    const NODES: [f32; 4] = [-0.861_136_3, -0.339_981_04, 0.339_981_04, 0.861_136_3];
    const WEIGHTS: [f32; 4] = [0.347_854_85, 0.652_145_16, 0.652_145_16, 0.347_854_85];
    let a = (d.abs() / h).min(SUPPORT);
    let (mid, half) = (0.5 * (SUPPORT + a), 0.5 * (SUPPORT - a));
    let (mut v, mut dv) = (0.0f32, 0.0f32);
    for (x, w) in NODES.iter().zip(WEIGHTS) {
        let s = mid + half * x;
        let t = 1.0 - 0.5 * s;
        // 2 pi h^3 W(s h, h) = 21/8 (1 - s/2)^4 (2 s + 1)
        let f = 21.0 / 8.0 * t * t * t * t * (2.0 * s + 1.0) * s;
        v += w * f * (s - a);
        dv -= w * f;
    }
    let (v, dv) = (v * half, dv * half / h);
    if d < 0.0 {
        (1.0 - v, dv)
    } else {
        (v, dv)
    }
}

/// The share of a particle's kernel support inside a ball of `radius` whose centre is `r` (m)
/// from it (dimensionless, as [`boundary_volume`] for a plane), and its derivative `dV/dr` (1/m):
/// exact for the curved surface, where the nearest plane overcounts (by 8% of the share at a
/// radius of 4 h).
///
/// Over shells of radius `s` about the particle: `V = integral_0^2h 4 pi s^2 W(s) F(s) ds`, with
/// `F = (1 + clamp(c, -1, 1)) / 2` the shell's share inside the ball, `c = (R^2 - r^2 - s^2) /
/// (2 r s)`; `dV/dr = integral 2 pi s^2 W(s) dc/dr ds` where `|c| < 1`, `dc/dr = -(R^2 + r^2 -
/// s^2) / (2 r^2 s)`. Each piece between the kinks `|R - r|` and `R + r` takes the 8-point
/// Gauss-Legendre rule.
pub fn ball_share(r: f32, radius: f32, h: f32) -> (f32, f32) {
    const NODES: [f32; 8] = [-0.960_289_85, -0.796_666_5, -0.525_532_4, -0.183_434_64, 0.183_434_64, 0.525_532_4, 0.796_666_5, 0.960_289_85];
    const WEIGHTS: [f32; 8] = [0.101_228_54, 0.222_381_03, 0.313_706_65, 0.362_683_78, 0.362_683_78, 0.313_706_65, 0.222_381_03, 0.101_228_54];
    let support = SUPPORT * h;
    let r = r.max(1e-6 * h);
    let inner = (radius - r).abs().min(support);
    let outer = (radius + r).min(support);
    // Shells within |R - r|: wholly inside the ball (the particle inside it) or wholly outside.
    let mut v = if r < radius { shell_integral(inner, h) } else { 0.0 };
    let mut dv = 0.0f32;
    if outer > inner {
        let (mid, half) = (0.5 * (outer + inner), 0.5 * (outer - inner));
        for (x, w) in NODES.iter().zip(WEIGHTS) {
            let s = mid + half * x;
            let shell = 4.0 * PI * s * s * kernel(s, h);
            // (R - r)(R + r): no cancellation for a ball much larger than h.
            let c = (((radius - r) * (radius + r) - s * s) / (2.0 * r * s)).clamp(-1.0, 1.0);
            v += w * half * shell * 0.5 * (1.0 + c);
            dv += w * half * shell * 0.5 * (-(radius * radius + (r - s) * (r + s)) / (2.0 * r * r * s));
        }
    }
    (v, dv)
}

/// `integral_0^a 4 pi s^2 W(s, h) ds`: the kernel's share within the radius `a` (m); the
/// integrand is a polynomial of degree 7 in `s`, so the 4-point Gauss-Legendre rule is exact.
fn shell_integral(a: f32, h: f32) -> f32 {
    const NODES: [f32; 4] = [-0.861_136_3, -0.339_981_04, 0.339_981_04, 0.861_136_3];
    const WEIGHTS: [f32; 4] = [0.347_854_85, 0.652_145_16, 0.652_145_16, 0.347_854_85];
    let q = (a / h).min(SUPPORT);
    let half = 0.5 * q;
    NODES
        .iter()
        .zip(WEIGHTS)
        .map(|(x, w)| {
            let s = half * (1.0 + x);
            let t = 1.0 - 0.5 * s;
            w * half * 21.0 / 4.0 * s * s * t * t * t * t * (2.0 * s + 1.0)
        })
        .sum()
}

/// Symmetrised kernel derivative `(dW/dr(r, h_a) + dW/dr(r, h_b)) / 2`; bitwise symmetric in `h_a, h_b`.
#[inline]
pub fn kernel_derivative_sym(r: f32, h_a: f32, h_b: f32) -> f32 {
    0.5 * (kernel_derivative(r, h_a) + kernel_derivative(r, h_b))
}

/// The kernel sum of a cubic lattice, `dx^3 sum_j W(|x_j|, sigma dx)` over the lattice points
/// (the particle itself included), for a smoothing length of `sigma` spacings (dimensionless,
/// independent of `dx`). A summed density `m sum W` of a lattice sampled at `m = rho0 dx^3` is
/// `rho0` times this: about 1.009 at `sigma = 1.3` with this kernel. The divergence-free solver
/// divides its summed densities by it, so that a lattice at rest density is at rest.
pub fn lattice_sum(sigma: f32) -> f32 {
    let reach = (SUPPORT * sigma).ceil() as i32;
    let mut sum = 0.0f64;
    for k in -reach..=reach {
        for j in -reach..=reach {
            for i in -reach..=reach {
                let r = ((i * i + j * j + k * k) as f32).sqrt();
                sum += kernel(r, sigma) as f64;
            }
        }
    }
    sum as f32
}

/// Tait pressure constant `B = rho0 c_s^2 / gamma` (Eq 5 with the paper's `gamma = 7`). Unit: Pa.
#[inline]
pub fn tait_b(rest_density: f32, speed_of_sound: f32, gamma: f32) -> f32 {
    rest_density * speed_of_sound * speed_of_sound / gamma
}

/// Tait equation of state, Eq 5: `P = B ((rho / rho0)^gamma - 1)`. Unit: Pa.
///
/// Near rest `(rho / rho0)^gamma - 1` cancels badly in `f32` (a 1e-3 compression keeps only four
/// digits). For integer `gamma` (the paper's 7) we evaluate it as the binomial polynomial in
/// `e = (rho - rho0) / rho0`, `(1 + e)^n - 1 = e (C(n,1) + e (C(n,2) + ... + e C(n,n)))`, which has
/// no cancellation; the WGSL twin does the same, so CPU and GPU agree to a few ulps.
#[inline]
pub fn tait_pressure(density: f32, rest_density: f32, b: f32, gamma: f32) -> f32 {
    let e = (density - rest_density) / rest_density;
    b * power_minus_one(e, gamma)
}

/// `(1 + e)^gamma - 1`, by the binomial Horner form for integer `gamma` in [1, 15].
#[inline]
pub fn power_minus_one(e: f32, gamma: f32) -> f32 {
    if gamma == gamma.round() && (1.0..=15.0).contains(&gamma) {
        let n = gamma as u32;
        // Coefficients C(n, k) for k = n down to 1: acc = C(n, k) + e acc.
        let mut coeff = 1.0f32; // C(n, n)
        let mut acc = 0.0f32;
        let mut k = n;
        while k >= 1 {
            acc = coeff + e * acc;
            // C(n, k - 1) = C(n, k) k / (n - k + 1)
            coeff = coeff * k as f32 / (n - k + 1) as f32;
            k -= 1;
        }
        e * acc
    } else {
        (1.0 + e).powf(gamma) - 1.0
    }
}

/// Inverse of [`tait_pressure`]: the density at which the pressure is `p` (used for hydrostatic
/// initial conditions). Unit: kg/m^3.
#[inline]
pub fn tait_density(p: f32, rest_density: f32, b: f32, gamma: f32) -> f32 {
    rest_density * (1.0 + p / b).max(0.0).powf(1.0 / gamma)
}

/// Adaptive smoothing length, Eq 3: `h = sigma (m / rho)^(1/3)`. Unit: m.
#[inline]
pub fn smoothing_length(mass: f32, density: f32, sigma: f32) -> f32 {
    sigma * (mass / density).cbrt()
}

/// Volume of a ball of radius `r`. Unit: m^3.
#[inline]
pub fn ball_volume(r: f32) -> f32 {
    4.0 / 3.0 * PI * r * r * r
}

/// Eq 7: volume of the intersection of two balls of radii `r1`, `r2` whose centres are `d` apart.
///
/// Eq 7 is the lens volume and holds only for partial overlap; it is clamped to the smaller ball's
/// volume when one ball contains the other (`d <= |r1 - r2|`) and to 0 when they do not meet
/// (`d >= r1 + r2`). Symmetric in `r1, r2`. Unit: m^3.
#[inline]
pub fn intersection_volume(r1: f32, r2: f32, d: f32) -> f32 {
    if d >= r1 + r2 {
        return 0.0;
    }
    if d <= (r1 - r2).abs() {
        return ball_volume(r1.min(r2));
    }
    let s = r1 + r2 - d;
    let diff = r1 - r2;
    PI * s * s * (d * d + 2.0 * d * (r1 + r2) - 3.0 * diff * diff) / (12.0 * d)
}

/// Mass-correction factor of Eq 6-7 for a pair with smoothing lengths `h_a`, `h_b` at distance `d`:
/// the corrected mass of the heavier (larger) particle as seen by the smaller one is
/// `m_c = kappa * m`, and the same factor scales the pair's interaction in both directions so that
/// pair forces stay equal and opposite.
///
/// ```text
/// kappa = V(2 h_small, 2 h_large, d) / V(2 h_large, 2 h_large, d)     (V from Eq 7)
/// ```
///
/// Eq 6 makes the corrected mass proportional to the volume `V` of the neighbourhood spheres'
/// intersection. Dividing by the whole sphere `4/3 pi (2 h)^3` as Eq 6 literally does would also
/// shrink every interaction between equal particles (by about 40% on average), which breaks the
/// consistency of plain SPH (a hydrostatic column would carry `1/kappa` times its weight). We
/// therefore normalise by the intersection an equal-sized neighbour would have: `kappa = 1` for equal
/// particles, `kappa -> (h_small / h_large)^3` when the large sphere contains the small one (the
/// containment limit of Eq 6), and `kappa` is continuous in between. Bitwise symmetric in `h_a, h_b`.
///
/// Pairs whose smoothing lengths differ by at most [`MASS_CORRECTION_TOLERANCE`] (relative,
/// `delta = (h_l - h_s) / h_l`) get `kappa = 1` without evaluating Eq 7, so fixed-sampling fluids
/// (where `h` varies only with the density) skip it for every pair. Above the tolerance the
/// deficit `1 - kappa` is scaled by `(delta - tol) / delta`, which keeps `kappa` continuous (a jump
/// would let a one-ulp difference in `h` change a pair's force by 3e-4) and differs from Eq 7 by at
/// most `3 tol`.
#[inline]
pub fn mass_correction(h_a: f32, h_b: f32, d: f32) -> f32 {
    let (hs, hl) = if h_a <= h_b { (h_a, h_b) } else { (h_b, h_a) };
    let delta = (hl - hs) / hl;
    if delta <= MASS_CORRECTION_TOLERANCE {
        return 1.0;
    }
    let rs = SUPPORT * hs;
    let rl = SUPPORT * hl;
    let reference = intersection_volume(rl, rl, d);
    if reference <= 0.0 {
        return 0.0;
    }
    let kappa = (intersection_volume(rs, rl, d) / reference).min(1.0);
    1.0 - (1.0 - kappa) * ((delta - MASS_CORRECTION_TOLERANCE) / delta)
}

/// The weight of neighbour `b` in the neighbourhood measures of particle `a` (the mass centre of
/// Eq 8 and the delta sum): [`mass_correction`] when `b` is the larger particle, 1 otherwise.
///
/// Eq 6 scales a neighbour's mass by the share of its sphere that lies in `a`'s sphere. For a
/// neighbour smaller than `a` that share is (nearly) all of it: its whole mass belongs to `a`'s
/// neighbourhood. Discounting it (as the symmetric pair factor does) makes a parent beside the
/// children of a split see less mass on the children's side, take itself for a surface particle
/// and split too: on the `hydrostatic` scene four layers split instead of one. Not symmetric in
/// `a, b` on purpose; it weighs a measurement, not a force.
#[inline]
pub fn neighbourhood_mass_correction(h_a: f32, h_b: f32, d: f32) -> f32 {
    if h_b <= h_a { 1.0 } else { mass_correction(h_a, h_b, d) }
}

/// Relative difference of smoothing lengths below which [`mass_correction`] is 1.
pub const MASS_CORRECTION_TOLERANCE: f32 = 1e-4;

/// Eq 9: the smallest mass a particle may be split from, given the bucket cell size `s`:
/// `epsilon_m >= rho (sqrt(9/8) s / (alpha sigma))^3`, so that the four children (pairwise
/// `sqrt(8/3) alpha h` apart) never share a voxel. Unit: kg.
#[inline]
pub fn split_mass_bound(density: f32, cell_size: f32, split_distance: f32, sigma: f32) -> f32 {
    let l = (9.0f32 / 8.0).sqrt() * cell_size / (split_distance * sigma);
    density * l * l * l
}

/// Largest stable time step by the CFL and force conditions (Monaghan 1992):
/// `dt = min(courant * h_min / (c_s + v_max), 0.25 * sqrt(h_min / a_max))`. Unit: s.
#[inline]
pub fn cfl_time_step(courant: f32, h_min: f32, speed_of_sound: f32, v_max: f32, a_max: f32) -> f32 {
    let acoustic = courant * h_min / (speed_of_sound + v_max);
    if a_max > 0.0 {
        acoustic.min(0.25 * (h_min / a_max).sqrt())
    } else {
        acoustic
    }
}

/// Metaball width `sigma_m` of Eq 12: `f(c2) / f(1) = c3  =>  sigma = sqrt((1 - c2^2) / (2 ln c3))`
/// (dimensionless, in units of the support radius `r_s`).
#[inline]
pub fn metaball_sigma(c2: f32, c3: f32) -> f32 {
    ((1.0 - c2 * c2) / (2.0 * c3.ln())).sqrt()
}

/// Metaball height `H` of Eq 13: `|f'(c2)| = c4  =>  H = c4 sigma^2 / (c2 exp(-c2^2 / (2 sigma^2)))`.
#[inline]
pub fn metaball_height(c2: f32, c4: f32, sigma: f32) -> f32 {
    c4 * sigma * sigma / (c2 * (-c2 * c2 / (2.0 * sigma * sigma)).exp())
}

/// Metaball function of Eq 10: `f(x) = H exp(-x^2 / (2 sigma^2))` on the normalised distance
/// `x = d / r_s`.
#[inline]
pub fn metaball(x: f32, height: f32, sigma: f32) -> f32 {
    height * (-x * x / (2.0 * sigma * sigma)).exp()
}

/// Derivative `f'(x)` of [`metaball`] with respect to `x`.
#[inline]
pub fn metaball_derivative(x: f32, height: f32, sigma: f32) -> f32 {
    -x / (sigma * sigma) * metaball(x, height, sigma)
}

/// The iso-value `C = f(c2)` of Eq 11.
#[inline]
pub fn metaball_iso(c2: f32, height: f32, sigma: f32) -> f32 {
    metaball(c2, height, sigma)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::math::Vec3;

    #[test]
    fn the_fused_kernel_matches_its_parts() {
        for &h in &[0.004f32, 0.0123, 0.05] {
            for k in 0..=45 {
                let r = k as f32 * 0.05 * h;
                let (w, d) = kernel_and_derivative(r, h);
                assert!((w - kernel(r, h)).abs() <= 1e-5 * kernel(0.0, h), "W at r = {r}, h = {h}");
                assert!((d - kernel_derivative(r, h)).abs() <= 1e-5 * kernel_derivative(h, h).abs(), "dW/dr at r = {r}, h = {h}");
            }
        }
    }

    /// Integrate a radial function over a ball with the midpoint rule in double precision.
    fn radial_integral(f: impl Fn(f32) -> f32, r_max: f32) -> f64 {
        let n = 20_000;
        let dr = r_max as f64 / n as f64;
        (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                f(r as f32) as f64 * 4.0 * std::f64::consts::PI * r * r * dr
            })
            .sum()
    }

    #[test]
    fn kernel_is_normalised() {
        for h in [0.01f32, 0.1, 1.0] {
            let integral = radial_integral(|r| kernel(r, h), SUPPORT * h);
            assert!((integral - 1.0).abs() < 1e-4, "h = {h}: integral {integral}");
        }
    }

    #[test]
    fn kernel_vanishes_at_support_and_is_positive_inside() {
        let h = 0.05;
        assert_eq!(kernel(2.0 * h, h), 0.0);
        assert_eq!(kernel(3.0 * h, h), 0.0);
        assert_eq!(kernel_derivative(2.0 * h, h), 0.0);
        for i in 0..100 {
            let r = i as f32 / 100.0 * 2.0 * h;
            assert!(kernel(r, h) > 0.0);
            assert!(kernel_derivative(r, h) <= 0.0);
        }
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let h = 0.1f64;
        for i in 1..40 {
            let r = i as f64 / 40.0 * 2.0 * h;
            let eps = 1e-4 * h;
            let fd = (kernel((r + eps) as f32, h as f32) as f64 - kernel((r - eps) as f32, h as f32) as f64)
                / (2.0 * eps);
            let analytic = kernel_derivative(r as f32, h as f32) as f64;
            let scale = 105.0 / (16.0 * std::f64::consts::PI * h.powi(4));
            assert!((fd - analytic).abs() < 2e-3 * scale, "r = {r}: fd {fd} analytic {analytic}");
        }
    }

    #[test]
    fn tait_polynomial_matches_power() {
        for gamma in [1.0f32, 2.0, 7.0, 15.0, 7.5] {
            for e in [-0.3f64, -1e-2, 0.0, 2e-2, 0.5] {
                let exact = (1.0 + e).powf(gamma as f64) - 1.0;
                let got = power_minus_one(e as f32, gamma) as f64;
                // Integer gamma: no cancellation. Otherwise pow(1 + e) - 1 loses digits near e = 0.
                let tol = if gamma == gamma.round() { 1e-6 } else { 1e-4 };
                assert!((got - exact).abs() <= tol * exact.abs() + 1e-9, "gamma {gamma} e {e}: {got} vs {exact}");
            }
        }
    }

    #[test]
    fn tait_round_trip_and_rest_state() {
        let b = tait_b(1000.0, 20.0, 7.0);
        assert!((b - 1000.0 * 400.0 / 7.0).abs() < 1e-2);
        assert_eq!(tait_pressure(1000.0, 1000.0, b, 7.0), 0.0);
        for p in [0.0f32, 100.0, 2000.0] {
            let rho = tait_density(p, 1000.0, b, 7.0);
            assert!((tait_pressure(rho, 1000.0, b, 7.0) - p).abs() < 1e-2 * (1.0 + p), "p = {p}");
        }
    }

    #[test]
    fn smoothing_length_follows_eq3() {
        let h = smoothing_length(1.0e-3, 1000.0, 1.3);
        assert!((h - 1.3 * 1.0e-2).abs() < 1e-7);
        // Four children of a quarter of the mass have h / 4^(1/3).
        let hc = smoothing_length(0.25e-3, 1000.0, 1.3);
        assert!((hc - h / 4f32.cbrt()).abs() < 1e-7);
    }

    /// Monte-Carlo estimate of the intersection volume of two balls (deterministic LCG).
    fn monte_carlo_intersection(r1: f64, r2: f64, d: f64, samples: usize) -> f64 {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        // Sample the box around the smaller ball (the intersection lies inside it).
        let (rb, cx) = if r1 <= r2 { (r1, 0.0) } else { (r2, d) };
        let mut hits = 0usize;
        for _ in 0..samples {
            let x = cx + (2.0 * next() - 1.0) * rb;
            let y = (2.0 * next() - 1.0) * rb;
            let z = (2.0 * next() - 1.0) * rb;
            let in1 = x * x + y * y + z * z <= r1 * r1;
            let in2 = (x - d) * (x - d) + y * y + z * z <= r2 * r2;
            hits += (in1 && in2) as usize;
        }
        hits as f64 / samples as f64 * (2.0 * rb).powi(3)
    }

    #[test]
    fn eq7_matches_monte_carlo_for_partial_overlap() {
        for (r1, r2, d) in [(1.0f32, 1.0, 0.5), (1.0, 1.0, 1.5), (1.0, 0.6, 1.2), (0.5, 1.3, 1.0), (2.0, 1.0, 2.5)] {
            let exact = intersection_volume(r1, r2, d) as f64;
            let mc = monte_carlo_intersection(r1 as f64, r2 as f64, d as f64, 400_000);
            let small = ball_volume(r1.min(r2)) as f64;
            assert!((exact - mc).abs() < 0.01 * small, "r1 {r1} r2 {r2} d {d}: Eq 7 {exact}, Monte-Carlo {mc}");
        }
    }

    #[test]
    fn eq7_clamps_containment_and_separation() {
        assert_eq!(intersection_volume(1.0, 0.3, 0.5), ball_volume(0.3));
        assert_eq!(intersection_volume(0.3, 1.0, 0.0), ball_volume(0.3));
        assert_eq!(intersection_volume(1.0, 0.5, 1.5), 0.0);
        assert_eq!(intersection_volume(1.0, 0.5, 7.0), 0.0);
        // Continuous at the boundaries of the partial-overlap range.
        let inner = intersection_volume(1.0, 0.3, 0.7 + 1e-4);
        assert!((inner - ball_volume(0.3)).abs() < 1e-3 * ball_volume(0.3));
        let outer = intersection_volume(1.0, 0.3, 1.3 - 1e-4);
        assert!(outer.abs() < 1e-6);
        // Symmetric.
        assert_eq!(intersection_volume(0.7, 1.1, 1.0), intersection_volume(1.1, 0.7, 1.0));
    }

    #[test]
    fn mass_correction_limits() {
        // Equal particles are not corrected.
        assert_eq!(mass_correction(0.01, 0.01, 0.013), 1.0);
        // A large particle containing a small one counts with its volume fraction (Eq 6 limit).
        let k = mass_correction(0.01, 0.04, 0.001);
        assert!((k - (0.25f32).powi(3)).abs() < 0.02 * (0.25f32).powi(3), "kappa {k}");
        // Continuous across the tolerance.
        let h = 0.01f32;
        let below = mass_correction(h, h * (1.0 + 0.99 * MASS_CORRECTION_TOLERANCE), 0.01);
        let above = mass_correction(h, h * (1.0 + 1.01 * MASS_CORRECTION_TOLERANCE), 0.01);
        assert_eq!(below, 1.0);
        assert!((1.0 - above) < 1e-5, "jump at the tolerance: {above}");
        // Symmetric and bounded.
        assert_eq!(mass_correction(0.02, 0.03, 0.05), mass_correction(0.03, 0.02, 0.05));
        // The neighbourhood weight discounts only the larger neighbour.
        assert_eq!(neighbourhood_mass_correction(0.03, 0.02, 0.05), 1.0);
        assert_eq!(neighbourhood_mass_correction(0.02, 0.02, 0.05), 1.0);
        assert_eq!(neighbourhood_mass_correction(0.02, 0.03, 0.05), mass_correction(0.02, 0.03, 0.05));
        assert!(neighbourhood_mass_correction(0.02, 0.03, 0.05) < 1.0);
        for i in 1..50 {
            let d = i as f32 * 0.002;
            let k = mass_correction(0.01, 0.03, d);
            assert!((0.0..=1.0).contains(&k), "d {d}: kappa {k}");
        }
    }

    #[test]
    fn eq9_children_land_in_distinct_voxels() {
        let (s, alpha, sigma, rho) = (0.01f32, 0.4, 1.3, 1000.0);
        let eps = split_mass_bound(rho, s, alpha, sigma);
        let h = smoothing_length(eps, rho, sigma);
        let child_distance = (8.0f32 / 3.0).sqrt() * alpha * h;
        assert!((child_distance - 3f32.sqrt() * s).abs() < 1e-5 * s, "{child_distance}");
    }

    #[test]
    fn metaball_eq12_eq13() {
        let (c2, c3, c4) = (0.85f32, 10.0, 2.0);
        let sigma = metaball_sigma(c2, c3);
        let height = metaball_height(c2, c4, sigma);
        let ratio = metaball(c2, height, sigma) / metaball(1.0, height, sigma);
        assert!((ratio - c3).abs() < 1e-4 * c3, "f(c2)/f(1) = {ratio}");
        let slope = -metaball_derivative(c2, height, sigma);
        assert!((slope - c4).abs() < 1e-4 * c4, "-f'(c2) = {slope}");
        // Finite-difference check of the derivative.
        let e = 1e-3;
        let fd = (metaball(c2 + e, height, sigma) - metaball(c2 - e, height, sigma)) / (2.0 * e);
        assert!((fd + c4).abs() < 1e-2 * c4);
        assert_eq!(metaball_iso(c2, height, sigma), metaball(c2, height, sigma));
    }

    #[test]
    fn cfl_bound() {
        let dt = cfl_time_step(0.4, 0.01, 20.0, 0.0, 0.0);
        assert!((dt - 2e-4).abs() < 1e-9);
        assert!(cfl_time_step(0.4, 0.01, 20.0, 5.0, 0.0) < dt);
        assert!(cfl_time_step(0.4, 0.01, 20.0, 0.0, 1e6) < dt);
    }

    #[test]
    fn the_boundary_volume_is_the_kernel_beyond_the_plane() {
        let h = 0.01;
        let (v0, _) = boundary_volume(0.0, h);
        assert!((v0 - 0.5).abs() < 1e-5, "on the plane: {v0}");
        assert_eq!(boundary_volume(SUPPORT * h, h).0, 0.0);
        assert!((boundary_volume(-SUPPORT * h, h).0 - 1.0).abs() < 1e-6);
        // Against a midpoint sum of W over a fine lattice beyond the plane z = d (the particle
        // at the origin), and dV/dd against a central difference.
        let n = 80;
        let dx = 2.0 * SUPPORT * h / n as f32;
        for d in [-1.5 * h, -0.4 * h, 0.3 * h, 0.9 * h, 1.6 * h] {
            let mut sum = 0.0f64;
            for k in 0..n {
                for j in 0..n {
                    for i in 0..n {
                        let y = (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * dx - Vec3::splat(SUPPORT * h);
                        if y.z > d {
                            sum += kernel(y.length(), h) as f64 * (dx * dx * dx) as f64;
                        }
                    }
                }
            }
            let (v, dv) = boundary_volume(d, h);
            assert!((v as f64 - sum).abs() < 2e-3, "d = {d}: closed form {v}, lattice sum {sum}");
            let e = 1e-3 * h;
            let fd = (boundary_volume(d + e, h).0 - boundary_volume(d - e, h).0) / (2.0 * e);
            assert!((dv - fd).abs() < 1e-3 * fd.abs().max(1.0 / h), "d = {d}: dV/dd {dv}, difference {fd}");
            assert!(dv < 0.0, "V falls with the distance");
        }
    }

}
