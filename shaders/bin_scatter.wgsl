// Pass 1b, bin scatter: sorted[offset[bucket] + rank] = particle index (see bin.wgsl; the
// neighbour grid uses it too, with cells for buckets).

@group(0) @binding(0) var<storage, read> live: array<u32>;
@group(0) @binding(1) var<storage, read> voxel_offsets: array<u32>;
@group(0) @binding(2) var<storage, read> particle_voxel: array<u32>;
@group(0) @binding(3) var<storage, read> particle_rank: array<u32>;
@group(0) @binding(4) var<storage, read_write> sorted: array<u32>;

@compute @workgroup_size(256)
fn scatter(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
    if i >= live[0] {
        return;
    }
    sorted[voxel_offsets[particle_voxel[i]] + particle_rank[i]] = i;
}
