// Copies the live particles from one buffer to the other (fixed sampling: no merge pass): whole
// storage records (ParticleRecord, either precision), nothing unpacked.

@group(0) @binding(0) var<storage, read> state: array<u32>;
@group(0) @binding(1) var<storage, read> particles_in: array<ParticleRecord>;
@group(0) @binding(2) var<storage, read_write> particles_out: array<ParticleRecord>;

@compute @workgroup_size(256)
fn copy_particles(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    particles_out[i] = particles_in[i];
}
