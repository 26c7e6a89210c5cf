// Pass 2, merge (paper section 5.3 step 2; CPU twin: src/reference/merge.rs; driver:
// src/sim/merge.rs). The particles of each voxel run of the sorted order become one: mass sum,
// mass-weighted position, velocity and density; h from Eq 3; the survivor is the lowest index.
// `mark_heads` flags the first slot of each run; the flags are scanned (scan.wgsl) into output
// slots, so the output is compact and in voxel order; `merge_runs` lets each head merge its run,
// visiting the members in ascending index order so the sums are deterministic.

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
@group(0) @binding(3) var<storage, read> particle_voxel: array<u32>;
@group(0) @binding(4) var<storage, read_write> head_slot: array<u32>;

@compute @workgroup_size(256)
fn mark_heads(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let s = linear_workgroup(wg, nwg) * 256u + lid;
    if s >= live[0] {
        return;
    }
    var head = 1u;
    if s > 0u && particle_voxel[sorted[s - 1u]] == particle_voxel[sorted[s]] {
        head = 0u;
    }
    head_slot[s] = head;
}
