// Types and functions shared by every pass: the mirror of src/particle.rs and src/kernel.rs.
// Prepended to each pass's source by src/sim/shader.rs, after the generated prelude: the constants
// Rust and WGSL share (particle flags, step-state words, neighbour-search geometry, kernel support,
// mass-correction bits, wall margin) are written there from their Rust definitions, not here.

// Mirror of `Particle` (src/particle.rs): 48 bytes.
struct Particle {
    position: vec3<f32>,
    mass: f32,
    velocity: vec3<f32>,
    density: f32,
    h: f32,
    flags: u32,
    // The pressure solver's state between steps (Particle::warm_start): DFSPH's stiffness and
    // tolerated density jump; zero under WCSPH.
    warm_start: vec2<f32>,
}

// Bits of Particle.flags: FLAG_* in the prelude (ParticleFlags).

// Mirror of `GpuBucketGrid` (src/sim/bin.rs): the bucket grid of the domain (BucketGrid in
// src/grid.rs): nothing is stored per voxel; voxels are binned through a table of `table` buckets.
struct BucketGrid {
    origin: vec3<f32>,
    // 1 / s
    inv_cell: f32,
    dims: vec3<u32>,
    // Particles at or above this mass keep their closest voxel (AdaptiveParams.max_mass).
    merge_cap: f32,
    // The domain walls; particles closer than wall_clearance * h to one keep their closest voxel
    // (AdaptiveParams.merge_wall_clearance; MergeRule in src/grid.rs).
    wall_min: vec3<f32>,
    wall_clearance: f32,
    wall_max: vec3<f32>,
    // Buckets allocated for the binning table (a power of two; the table in use this step,
    // STATE_BIN_TABLE, follows the live count).
    table: u32,
}

// Closest voxel: floor((x - origin) / s + 0.5), clamped into the grid (BucketGrid::closest).
fn closest_voxel(grid: BucketGrid, x: vec3<f32>) -> vec3<u32> {
    let v = floor((x - grid.origin) * grid.inv_cell + vec3<f32>(0.5));
    return vec3<u32>(clamp(v, vec3<f32>(0.0), vec3<f32>(grid.dims - vec3<u32>(1u))));
}

// Closest voxel with even coordinates (BucketGrid::closest_even).
fn closest_even_voxel(grid: BucketGrid, x: vec3<f32>) -> vec3<u32> {
    let v = floor((x - grid.origin) * (0.5 * grid.inv_cell) + vec3<f32>(0.5)) * 2.0;
    let max_even = (grid.dims - vec3<u32>(1u)) / 2u * 2u;
    return vec3<u32>(clamp(v, vec3<f32>(0.0), vec3<f32>(max_even)));
}

// BucketGrid::key, as (low, high) words: x | y << 21 | z << 42.
fn voxel_key(v: vec3<u32>) -> vec2<u32> {
    return vec2<u32>(v.x | (v.y << 21u), (v.y >> 11u) | (v.z << 10u));
}

// Seed of the bucket grid's row hash (BUCKET_ROW_SEED in src/grid.rs).

// BucketGrid::bucket: a row of voxels is a run of buckets (`table`: the buckets in use).
fn voxel_bucket(v: vec3<u32>, table: u32) -> u32 {
    return (v.x + row_hash(BUCKET_ROW_SEED, v.y, v.z)) & (table - 1u);
}

// Whether voxel key a orders before b (the u64 order of BucketGrid::key).
fn key_less(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.y < b.y || (a.y == b.y && a.x < b.x);
}

// MergeRule::may_merge.
fn may_merge(grid: BucketGrid, p: Particle) -> bool {
    return (p.flags & FLAG_INNER) != 0u && p.mass < grid.merge_cap
        && boundary_box_distance(grid.wall_min, grid.wall_max, p.position) >= grid.wall_clearance * p.h;
}

// The voxel a particle is binned to (reference::bin::voxel_of).
fn voxel_of(grid: BucketGrid, p: Particle) -> vec3<u32> {
    if may_merge(grid, p) {
        return closest_even_voxel(grid, p.position);
    }
    return closest_voxel(grid, p.position);
}

// ---------------------------------------------------------------------------------------------
// Neighbour search geometry (src/neighbours.rs, same expressions): levels by h, each a grid of
// cells hashed into one table of buckets; a row of cells is a contiguous run of buckets.

// Mirror of `NeighbourLevel` (src/neighbours.rs): 32 bytes.
struct NeighbourLevel {
    threshold: f32,
    h_hi: f32,
    cell: f32,
    pad0: u32,
    dims: vec3<u32>,
    pad1: u32,
}

// hash_u32 and row_hash: shaders/hash.wgsl (compiled in front of this file).

// neighbours::table_size: the buckets of a table for n particles, max(2n, 1024) rounded up to a
// power of two. The tables in use follow the live count (the buffers are sized by the capacity).
fn table_for(n: u32) -> u32 {
    return buckets_for(n, 2u);
}

// neighbours::neighbour_table_size: the neighbour table for n particles, max(k n, 1024) rounded
// up to a power of two (k = NEIGHBOUR_TABLE_BUCKETS_PER_PARTICLE).
fn neighbour_table_for(n: u32) -> u32 {
    return buckets_for(n, NEIGHBOUR_TABLE_BUCKETS_PER_PARTICLE);
}

// neighbours::buckets_for: max(k n, 1024) rounded up to a power of two, at most 2^31 (k n is
// capped before it could wrap past 2^32).
fn buckets_for(n: u32, per_particle: u32) -> u32 {
    let m = max(min(n, 0x80000000u / per_particle) * per_particle, 1024u);
    return 1u << (32u - countLeadingZeros(m - 1u));
}

// neighbours::x_scale: cells per unit of `cell` along each axis.
fn neighbour_x_scale() -> vec3<f32> {
    return vec3<f32>(f32(NEIGHBOUR_X_CELLS_PER_CELL), 1.0, 1.0);
}

// neighbours::cell_sizes: cells along x are NEIGHBOUR_X_CELLS_PER_CELL times narrower.
fn neighbour_cell_sizes(cell: f32) -> vec3<f32> {
    return vec3<f32>(cell / f32(NEIGHBOUR_X_CELLS_PER_CELL), cell, cell);
}

// neighbours::bucket (table is a power of two).
fn neighbour_bucket(level: u32, c: vec3<u32>, table: u32) -> u32 {
    return (c.x + row_hash(level, c.y, c.z)) & (table - 1u);
}

// neighbours::cell_of.
fn neighbour_cell(x: vec3<f32>, origin: vec3<f32>, lv: NeighbourLevel) -> vec3<u32> {
    let c = clamp(floor((x - origin) / neighbour_cell_sizes(lv.cell)), vec3<f32>(0.0), vec3<f32>(lv.dims - vec3<u32>(1u)));
    return vec3<u32>(c);
}

// neighbours::level_cells: the cell size (along y and z) of a level whose largest h is h_hi.
fn neighbour_level_cell(h_hi: f32, extent: vec3<f32>) -> f32 {
    var cell = max(SUPPORT * h_hi * NEIGHBOUR_CELL_SLACK / NEIGHBOUR_CELLS_PER_RADIUS, 1e-6);
    let needed = extent * neighbour_x_scale() / f32(NEIGHBOUR_MAX_CELLS_PER_AXIS);
    return max(cell, max(needed.x, max(needed.y, needed.z)));
}

// ---------------------------------------------------------------------------------------------
// Step state: one u32 word array shared by all passes (GpuStepState in src/sim/engine.rs; the
// STATE_* word indices are in the prelude, from its field offsets). Floats are stored as their
// bits; positive floats order like their bits, so atomicMax/atomicMin reduce them.

// Mirror of `GpuSphParams` (src/sim/params.rs) = SphParams plus the domain and derived B.
struct SphParams {
    gravity: vec3<f32>,
    rest_density: f32,
    domain_min: vec3<f32>,
    speed_of_sound: f32,
    domain_max: vec3<f32>,
    gamma: f32,
    sigma: f32,
    viscosity: f32,
    time_step: f32,
    courant: f32,
    wall_restitution: f32,
    wall_friction: f32,
    tait_b: f32,
    // Bits MASS_CORRECTION_NEIGHBOURHOOD | MASS_CORRECTION_DYNAMICS.
    mass_correction: u32,
    solver_tolerance: f32,
    divergence_tolerance: f32,
    // 1 / kernel::lattice_sum(sigma): the summed density's normalisation (DFSPH).
    lattice_norm: f32,
    solver_max_iterations: u32,
    // The Chebyshev weights' spectral radius (0: plain Jacobi; dfsph::chebyshev_weight).
    solver_acceleration: f32,
}

// SphParams.mass_correction bits (prelude): Eq 6-7 in the neighbourhood measures (Eq 8, delta;
// AdaptiveParams::mass_correction) and in Eq 2 / Eq 4 (AdaptiveParams::mass_correction_in_dynamics).

// Mirror of `Interaction` (src/reference/interact.rs): 48 bytes.
struct Interaction {
    acceleration: vec3<f32>,
    density_rate: f32,
    centre_offset: vec3<f32>,
    neighbour_mass: f32,
    neighbours: u32,
    candidates: u32,
    slots: u32,
    pad0: u32,
}

// Mirror of `GpuDfsphField` (src/sim/dfsph.rs): a particle's quantities during a DFSPH step.
struct DfsphField {
    // The solve's velocity (starts as the particle's; written back by dfsph_finish).
    velocity: vec3<f32>,
    // Summed density (kg/m^3).
    density: f32,
    // The factor alpha (dfsph module docs).
    alpha: f32,
    // The stiffness of the running solve and its last increment.
    stiffness: f32,
    increment: f32,
    // The tolerated density excess (kg/m^3).
    tolerated: f32,
    // The colliders' density gradient sum_c rho0 grad V_c (kg/m^4) and its flux
    // sum_c g_c . v_c(x) (kg/m^3/s) with the solids' velocities; zero away from colliders.
    solid_gradient: vec3<f32>,
    solid_flux: f32,
}

const PI: f32 = 3.14159265358979;

// Wendland C2, support 2h (kernel::kernel).
fn kernel_w(r: f32, h: f32) -> f32 {
    let q = r / h;
    if q >= SUPPORT {
        return 0.0;
    }
    let t = 1.0 - 0.5 * q;
    let t2 = t * t;
    return 21.0 / (16.0 * PI * h * h * h) * t2 * t2 * (2.0 * q + 1.0);
}

// dW/dr (kernel::kernel_derivative).
fn kernel_dw(r: f32, h: f32) -> f32 {
    let q = r / h;
    if q >= SUPPORT {
        return 0.0;
    }
    let t = 1.0 - 0.5 * q;
    return -105.0 / (16.0 * PI * h * h * h * h) * q * t * t * t;
}

// (W, dW/dr) in one evaluation (kernel::kernel_and_derivative, same arithmetic).
fn kernel_w_dw(r: f32, h: f32) -> vec2<f32> {
    let inv_h = 1.0 / h;
    let q = r * inv_h;
    if q >= SUPPORT {
        return vec2<f32>(0.0);
    }
    let t = 1.0 - 0.5 * q;
    let t3 = t * t * t;
    let c = 21.0 / (16.0 * PI) * inv_h * inv_h * inv_h;
    return vec2<f32>(c * t3 * t * (2.0 * q + 1.0), -5.0 * c * inv_h * q * t3);
}

// Monaghan's artificial viscosity Pi_ab (interact::monaghan_pi): zero for a receding pair.
// `alpha_cs` = viscosity * speed of sound (a scalar: the gathers call this per neighbour).
fn monaghan_pi(alpha_cs: f32, vr: f32, r2: f32, ha: f32, hb: f32, rho_a: f32, rho_b: f32) -> f32 {
    if vr < 0.0 {
        let h_ab = 0.5 * (ha + hb);
        let mu = h_ab * vr / (r2 + 0.01 * h_ab * h_ab);
        return -alpha_cs * mu / (0.5 * (rho_a + rho_b));
    }
    return 0.0;
}

fn kernel_dw_sym(r: f32, ha: f32, hb: f32) -> f32 {
    return 0.5 * (kernel_dw(r, ha) + kernel_dw(r, hb));
}

// (1 + e)^gamma - 1 by the binomial Horner form for integer gamma (kernel::power_minus_one).
fn power_minus_one(e: f32, gamma: f32) -> f32 {
    if gamma == round(gamma) && gamma >= 1.0 && gamma <= 15.0 {
        let n = u32(gamma);
        var coeff = 1.0;
        var acc = 0.0;
        for (var k = n; k >= 1u; k--) {
            acc = coeff + e * acc;
            coeff = coeff * f32(k) / f32(n - k + 1u);
        }
        return e * acc;
    }
    return pow(1.0 + e, gamma) - 1.0;
}

// Eq 5 (kernel::tait_pressure).
fn tait_pressure(rho: f32, params: SphParams) -> f32 {
    let e = (rho - params.rest_density) / params.rest_density;
    return params.tait_b * power_minus_one(e, params.gamma);
}

fn ball_volume(r: f32) -> f32 {
    return 4.0 / 3.0 * PI * r * r * r;
}

// Eq 7 with the containment and separation clamps (kernel::intersection_volume).
fn intersection_volume(r1: f32, r2: f32, d: f32) -> f32 {
    if d >= r1 + r2 {
        return 0.0;
    }
    if d <= abs(r1 - r2) {
        return ball_volume(min(r1, r2));
    }
    let s = r1 + r2 - d;
    let diff = r1 - r2;
    return PI * s * s * (d * d + 2.0 * d * (r1 + r2) - 3.0 * diff * diff) / (12.0 * d);
}

// Eq 6-7 pair factor (kernel::mass_correction).
fn mass_correction(ha: f32, hb: f32, d: f32) -> f32 {
    let hs = min(ha, hb);
    let hl = max(ha, hb);
    let delta = (hl - hs) / hl;
    if delta <= MASS_CORRECTION_TOLERANCE {
        return 1.0;
    }
    let reference = intersection_volume(SUPPORT * hl, SUPPORT * hl, d);
    if reference <= 0.0 {
        return 0.0;
    }
    let kappa = min(intersection_volume(SUPPORT * hs, SUPPORT * hl, d) / reference, 1.0);
    return 1.0 - (1.0 - kappa) * ((delta - MASS_CORRECTION_TOLERANCE) / delta);
}

// Weight of a neighbour with smoothing length hb in the neighbourhood measures of a particle with
// ha (kernel::neighbourhood_mass_correction): only a larger neighbour is discounted.
fn neighbourhood_mass_correction(ha: f32, hb: f32, d: f32) -> f32 {
    if hb <= ha {
        return 1.0;
    }
    return mass_correction(ha, hb, d);
}

// Mirror of `GpuAdaptiveParams` (src/sim/params.rs): AdaptiveParams with the effective epsilon_m
// and merge cap.
struct AdaptiveParams {
    surface_threshold: f32,
    inner_threshold: f32,
    delta: f32,
    split_mass: f32,
    split_distance: f32,
    merge_cap: f32,
    capacity: u32,
    enabled: u32,
}

// Surface / inner classification (update::classify): Eq 8's mass-centre offset and the delta
// criterion.
fn classify(p: Particle, inter: Interaction, ad: AdaptiveParams) -> u32 {
    let off = length(inter.centre_offset);
    if off > ad.surface_threshold * p.h || inter.neighbour_mass < ad.delta {
        return FLAG_SURFACE;
    }
    if off < ad.inner_threshold * p.h {
        return FLAG_INNER;
    }
    return 0u;
}
