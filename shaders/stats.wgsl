// Statistics of the particle set (Rust: src/sim/stats.rs; CPU twin: FluidStats::measure):
// `partial_stats` reduces each workgroup's particles in workgroup memory, `final_stats` (one
// workgroup) reduces the partials in a fixed order and adds the step counters. Deterministic.
// A particle with a non-finite field is counted in `faults` and left out of every other figure,
// so the ranges and sums stay those of the healthy particles (WGSL's min and max may drop a NaN).

struct Partial {
    surface: u32,
    inner: u32,
    rho_min: f32,
    rho_max: f32,
    rho_sum: f32,
    v_max: f32,
    mass: f32,
    kinetic_energy: f32,
    momentum: vec3<f32>,
    faults: u32,
}

// Mirror of `GpuFluidStats` (src/sim/stats.rs).
struct Stats {
    particles: u32,
    surface: u32,
    inner: u32,
    splits: u32,
    merges: u32,
    suppressed: u32,
    // Cumulative counters (STATE_TOTAL_SPLITS, STATE_TOTAL_MERGED).
    total_splits: u32,
    total_merges: u32,
    rho_min: f32,
    rho_max: f32,
    rho_avg: f32,
    v_max: f32,
    mass: f32,
    kinetic_energy: f32,
    dt: f32,
    // Particles with a non-finite field (FluidStats::non_finite).
    faults: u32,
    momentum: vec3<f32>,
    pad3: f32,
}

@group(0) @binding(0) var<storage, read> state: array<u32>;
@group(0) @binding(1) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(2) var<storage, read_write> partials: array<Partial>;
@group(0) @binding(3) var<storage, read_write> stats: Stats;

var<workgroup> tile: array<Partial, WORKGROUP>;

fn empty_partial() -> Partial {
    var p: Partial;
    p.surface = 0u;
    p.inner = 0u;
    p.rho_min = 3.4e38;
    p.rho_max = 0.0;
    p.rho_sum = 0.0;
    p.v_max = 0.0;
    p.mass = 0.0;
    p.kinetic_energy = 0.0;
    p.momentum = vec3<f32>(0.0);
    p.faults = 0u;
    return p;
}

fn combine(a: Partial, b: Partial) -> Partial {
    var c: Partial;
    c.surface = a.surface + b.surface;
    c.inner = a.inner + b.inner;
    c.rho_min = min(a.rho_min, b.rho_min);
    c.rho_max = max(a.rho_max, b.rho_max);
    c.rho_sum = a.rho_sum + b.rho_sum;
    c.v_max = max(a.v_max, b.v_max);
    c.mass = a.mass + b.mass;
    c.kinetic_energy = a.kinetic_energy + b.kinetic_energy;
    c.momentum = a.momentum + b.momentum;
    c.faults = a.faults + b.faults;
    return c;
}

fn reduce_tile(lid: u32) {
    for (var stride = WORKGROUP / 2u; stride > 0u; stride = stride >> 1u) {
        workgroupBarrier();
        if lid < stride {
            tile[lid] = combine(tile[lid], tile[lid + stride]);
        }
    }
    workgroupBarrier();
}

@compute @workgroup_size(WORKGROUP)
fn partial_stats(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let block = linear_workgroup(wg, nwg);
    let i = block * WORKGROUP + lid;
    var p = empty_partial();
    if i < state[STATE_LIVE] {
        let q = load_particle(particles[i]);
        // Tested on the bits: a compiler may assume that no float is NaN or infinite.
        let exponent = vec4<u32>(0x7f800000u);
        let a = vec4<u32>(bitcast<vec3<u32>>(q.position), bitcast<u32>(q.mass)) & exponent;
        let b = vec4<u32>(bitcast<vec3<u32>>(q.velocity), bitcast<u32>(q.density)) & exponent;
        if any(a == exponent) || any(b == exponent) || (bitcast<u32>(q.h) & 0x7f800000u) == 0x7f800000u {
            p.faults = 1u;
        } else {
            p.surface = select(0u, 1u, (q.flags & FLAG_SURFACE) != 0u);
            p.inner = select(0u, 1u, (q.flags & FLAG_INNER) != 0u);
            p.rho_min = q.density;
            p.rho_max = q.density;
            p.rho_sum = q.density;
            p.v_max = length(q.velocity);
            p.mass = q.mass;
            p.kinetic_energy = 0.5 * q.mass * dot(q.velocity, q.velocity);
            p.momentum = q.mass * q.velocity;
        }
    }
    tile[lid] = p;
    reduce_tile(lid);
    if lid == 0u {
        partials[block] = tile[0];
    }
}

@compute @workgroup_size(WORKGROUP)
fn final_stats(@builtin(local_invocation_index) lid: u32) {
    let n = state[STATE_LIVE];
    let blocks = (n + WORKGROUP - 1u) / WORKGROUP;
    var acc = empty_partial();
    for (var b = lid; b < blocks; b += WORKGROUP) {
        acc = combine(acc, partials[b]);
    }
    tile[lid] = acc;
    reduce_tile(lid);
    if lid == 0u {
        let t = tile[0];
        stats.particles = n;
        stats.surface = t.surface;
        stats.inner = t.inner;
        stats.splits = state[STATE_SPLITS];
        stats.merges = state[STATE_MERGED];
        stats.suppressed = state[STATE_SUPPRESSED];
        stats.total_splits = state[STATE_TOTAL_SPLITS];
        stats.total_merges = state[STATE_TOTAL_MERGED];
        let healthy = n - t.faults;
        stats.rho_min = select(t.rho_min, 0.0, healthy == 0u);
        stats.rho_max = t.rho_max;
        stats.rho_avg = t.rho_sum / f32(max(healthy, 1u));
        stats.v_max = t.v_max;
        stats.mass = t.mass;
        stats.kinetic_energy = t.kinetic_energy;
        stats.dt = bitcast<f32>(state[STATE_DT]);
        stats.momentum = t.momentum;
        stats.faults = t.faults;
    }
}
