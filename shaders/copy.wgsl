// Pass 2 in fixed sampling (no merge; CPU twin: ReferenceSolver::merge_phase; driver:
// src/sim/engine.rs, encode_merge_phase): the live particles move from one buffer to the other as
// whole storage records (ParticleRecord, either precision), nothing unpacked. `copy_sorted` puts
// them in the binning's order (AdaptiveParams::reorder_fixed: slot s takes the particle the bin
// sort placed there), `copy_particles` keeps every particle at its index.

@group(0) @binding(0) var<storage, read> state: array<u32>;
@group(0) @binding(1) var<storage, read> particles_in: array<ParticleRecord>;
@group(0) @binding(2) var<storage, read_write> particles_out: array<ParticleRecord>;
// The bin pass's order (bin_sort.wgsl): particle indices by (bucket, voxel key, index).
@group(0) @binding(3) var<storage, read> sorted: array<u32>;

@compute @workgroup_size(WORKGROUP)
fn copy_particles(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    particles_out[i] = particles_in[i];
}

@compute @workgroup_size(WORKGROUP)
fn copy_sorted(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let s = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if s >= state[STATE_LIVE] {
        return;
    }
    particles_out[s] = particles_in[sorted[s]];
}
