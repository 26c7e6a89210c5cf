// Pass 2, merge (paper section 5.3 step 2; CPU twin: src/reference/merge.rs; driver:
// src/sim/merge.rs). The particles of each voxel run of the sorted order become one: mass sum,
// mass-weighted position, velocity and density; h from Eq 3; the survivor is the lowest index.
// `mark_heads` flags the first slot of each run; the flags are scanned in place (scan.wgsl) into
// output slots, so the output is compact and in the binning's order (bucket, voxel); `merge_runs` lets each head merge
// its run, visiting the members in ascending index order so the sums are deterministic.

struct MergeParams {
    sigma: f32,
    // Runs longer than this are merged in slot order instead of index order (never in practice:
    // a voxel holds a handful of particles).
    max_ordered_run: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: MergeParams;
@group(0) @binding(1) var<storage, read> live: array<u32>;
@group(0) @binding(2) var<storage, read> sorted: array<u32>;
@group(0) @binding(3) var<storage, read> particle_key: array<vec2<u32>>;
// Head flags, then (after the scan) the output slot of each run's head.
@group(0) @binding(4) var<storage, read_write> head_slot: array<u32>;
@group(0) @binding(5) var<storage, read> particles_in: array<ParticleRecord>;
@group(0) @binding(6) var<storage, read_write> particles_out: array<ParticleRecord>;

@compute @workgroup_size(WORKGROUP)
fn mark_heads(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let s = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if s >= live[0] {
        return;
    }
    var head = 1u;
    if s > 0u && all(particle_key[sorted[s - 1u]] == particle_key[sorted[s]]) {
        head = 0u;
    }
    head_slot[s] = head;
}

fn is_head(s: u32) -> bool {
    return s == 0u || any(particle_key[sorted[s - 1u]] != particle_key[sorted[s]]);
}

@compute @workgroup_size(WORKGROUP)
fn merge_runs(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let n = live[0];
    let s = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if s >= n || !is_head(s) {
        return;
    }
    let voxel = particle_key[sorted[s]];
    var end = s + 1u;
    while end < n && all(particle_key[sorted[end]] == voxel) {
        end++;
    }
    let dst = head_slot[s];
    if end == s + 1u {
        particles_out[dst] = particles_in[sorted[s]];
        return;
    }
    // Visit members in ascending index order: repeatedly take the smallest index above the last.
    var m = 0.0;
    var mx = vec3<f32>(0.0);
    var mv = vec3<f32>(0.0);
    var mrho = 0.0;
    var mwarm = vec2<f32>(0.0);
    var last = 0u;
    var survivor = 0u;
    let len = end - s;
    for (var k = 0u; k < len; k++) {
        var next = 0xffffffffu;
        if len <= params.max_ordered_run {
            for (var t = s; t < end; t++) {
                let i = sorted[t];
                if (k == 0u || i > last) && i < next {
                    next = i;
                }
            }
        } else {
            next = sorted[s + k];
        }
        if k == 0u {
            survivor = next;
        }
        last = next;
        let p = load_particle(particles_in[next]);
        m += p.mass;
        mx += p.mass * p.position;
        mv += p.mass * p.velocity;
        mrho += p.mass * p.density;
        mwarm += p.mass * p.warm_start;
    }
    var out = load_particle(particles_in[survivor]);
    out.mass = m;
    out.position = mx / m;
    out.velocity = mv / m;
    out.density = mrho / m;
    // The pressure solver's warm start, mass-weighted (merge::merge).
    out.warm_start = mwarm / m;
    out.h = params.sigma * pow(m / out.density, 1.0 / 3.0);
    out.flags = (out.flags & ~FLAG_SPLIT) | FLAG_MERGED;
    particles_out[dst] = store_particle(out);
}
