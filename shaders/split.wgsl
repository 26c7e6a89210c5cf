// Pass 4b, split (paper section 4.1; CPU twin: src/reference/split.rs; driver: src/sim/split.rs).
// `mark_splits` flags the surface particles heavier than epsilon_m, and the particles inside a
// drain (drain.wgsl, prepended); both flag arrays are scanned (scan.wgsl; the drained one only
// while drains exist); `write_split` copies each kept particle to slot
// i + 3 min(rank, allowed) - drained_before(i), or writes its four children there, with
// allowed = min(requests, (capacity - n) / 3), and each drained particle past the new live count;
// `finish_split` (one thread) stores the new count and the split / suppressed counters;
// `sum_drained` (one workgroup) adds the drained particles' mass to the step state.

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<uniform> adaptive: AdaptiveParams;
@group(0) @binding(2) var<storage, read_write> state: array<u32>;
@group(0) @binding(3) var<storage, read> particles_in: array<ParticleRecord>;
@group(0) @binding(4) var<storage, read> interactions: array<InteractionRecord>;
@group(0) @binding(5) var<storage, read_write> split_rank: array<u32>;
@group(0) @binding(6) var<storage, read_write> particles_out: array<ParticleRecord>;
@group(0) @binding(7) var<storage, read> split_total: array<u32>;
@group(0) @binding(8) var<storage, read> colliders: ColliderSet;
@group(0) @binding(9) var<uniform> drains: DrainSet;
// Drained flags, then (after their scan) the drained particles before each particle.
@group(0) @binding(10) var<storage, read_write> drain_rank: array<u32>;
@group(0) @binding(11) var<storage, read> drain_total: array<u32>;

fn wants_split(p: Particle) -> bool {
    return (p.flags & FLAG_SURFACE) != 0u && p.mass > adaptive.split_mass;
}

@compute @workgroup_size(WORKGROUP)
fn mark_splits(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    let p = load_particle(particles_in[i]);
    let gone = drains.count != 0u && drained(drains, p.position);
    split_rank[i] = select(0u, 1u, wants_split(p) && !gone);
    if drains.count != 0u {
        drain_rank[i] = select(0u, 1u, gone);
    }
}

// Particles the drains remove this step (their flags are scanned only while drains exist).
fn drained_total() -> u32 {
    if drains.count == 0u {
        return 0u;
    }
    return drain_total[0];
}

fn allowed_splits() -> u32 {
    let n = state[STATE_LIVE];
    var room = 0u;
    if adaptive.capacity > n {
        room = (adaptive.capacity - n) / 3u;
    }
    return min(room, split_total[0]);
}

// The unit tetrahedron of split::TETRAHEDRON.
const TETRA = array<vec3<f32>, 4>(
    vec3<f32>(0.0, 0.0, 1.0),
    vec3<f32>(0.94280904, 0.0, -0.33333334),
    vec3<f32>(-0.47140452, 0.8164966, -0.33333334),
    vec3<f32>(-0.47140452, -0.8164966, -0.33333334),
);

fn normalize_or(v: vec3<f32>, fallback: vec3<f32>) -> vec3<f32> {
    let l = length(v);
    if l > 0.0 && l < 3.0e38 {
        return v / l;
    }
    return fallback;
}

@compute @workgroup_size(WORKGROUP)
fn write_split(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    let p = load_particle(particles_in[i]);
    let allowed = allowed_splits();
    let rank = split_rank[i];
    var before = 0u;
    if drains.count != 0u {
        before = drain_rank[i];
        if drained(drains, p.position) {
            // Past the new live count n + 3 allowed - drained (sum_drained reads them there).
            let n = state[STATE_LIVE];
            particles_out[n + 3u * allowed - drained_total() + before] = store_particle(p);
            return;
        }
    }
    let slot = i + 3u * min(rank, allowed) - before;
    if !(wants_split(p) && rank < allowed) {
        particles_out[slot] = store_particle(p);
        return;
    }
    // Frame: Z = normalize(x - chi), X = normalize(-Z.z, 0, Z.x), Y = cross(X, Z).
    // (split::split_frame: the paper's X, or the world x axis near vertical Z)
    let z = normalize_or(load_interaction(interactions[i]).centre_offset, vec3<f32>(0.0, 1.0, 0.0));
    let horizontal = vec3<f32>(-z.z, 0.0, z.x);
    var x: vec3<f32>;
    if length(horizontal) >= 0.25 {
        x = normalize(horizontal);
    } else {
        x = normalize(vec3<f32>(1.0, 0.0, 0.0) - z.x * z);
    }
    let y = cross(x, z);
    let d = adaptive.split_distance * p.h;
    var child = p;
    child.mass = 0.25 * p.mass;
    child.h = params.sigma * pow(child.mass / p.density, 1.0 / 3.0);
    child.flags = FLAG_SURFACE | FLAG_SPLIT;
    let bd = domain_boundary(params);
    let now = vec2<f32>(bitcast<f32>(state[STATE_TIME]), bitcast<f32>(state[STATE_TIME_C]));
    for (var c = 0u; c < 4u; c++) {
        let t = TETRA[c];
        // Kept out of the colliders (at the contact margin of the child's h), then in the walls.
        var at = p.position + d * (t.x * x + t.y * y + t.z * z);
        for (var k = 0u; k < colliders.count; k++) {
            at = collider_contain(collider_posed(k, now), at, COLLIDER_CONTACT_MARGIN * child.h);
        }
        child.position = boundary_contain(bd, at);
        particles_out[slot + c] = store_particle(child);
    }
}

@compute @workgroup_size(1)
fn finish_split() {
    let allowed = allowed_splits();
    state[STATE_SPLITS] = allowed;
    state[STATE_TOTAL_SPLITS] = state[STATE_TOTAL_SPLITS] + allowed;
    // Emission that found no room counts as suppressed too: both ask the plugin for capacity.
    state[STATE_SUPPRESSED] = split_total[0] - allowed + state[STATE_EMIT_SUPPRESSED];
    state[STATE_LIVE] = state[STATE_LIVE] + 3u * allowed - drained_total();
}

var<workgroup> drained_mass: array<f32, WORKGROUP>;

// Sums the drained particles' masses (written past the new live count), each thread a strided
// part then a tree: a fixed order, so the sum is deterministic. The total since the start is a
// compensated (Kahan) f32 sum in the step state, like the simulated time.
@compute @workgroup_size(WORKGROUP)
fn sum_drained(@builtin(local_invocation_index) lid: u32) {
    let count = drained_total();
    let base = state[STATE_LIVE];
    var m = 0.0;
    for (var k = lid; k < count; k += WORKGROUP) {
        m += load_particle(particles_out[base + k]).mass;
    }
    drained_mass[lid] = m;
    workgroupBarrier();
    for (var stride = WORKGROUP / 2u; stride > 0u; stride >>= 1u) {
        if lid < stride {
            drained_mass[lid] += drained_mass[lid + stride];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        state[STATE_DRAINED] = count;
        state[STATE_TOTAL_DRAINED] += count;
        let sum = bitcast<f32>(state[STATE_REMOVED_MASS]);
        let c = bitcast<f32>(state[STATE_REMOVED_MASS_C]);
        let y = drained_mass[0] - c;
        let t = sum + y;
        state[STATE_REMOVED_MASS_C] = bitcast<u32>((t - sum) - y);
        state[STATE_REMOVED_MASS] = bitcast<u32>(t);
    }
}
