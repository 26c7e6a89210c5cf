// Pass 1, bin (paper section 5.3 step 1; CPU twin: src/reference/bin.rs; driver: src/sim/bin.rs).
// Counting sort of the live particles by bucket (BucketGrid: a table of STATE_BIN_TABLE buckets,
// sized by the live count, not the domain): count with atomics (each particle keeps its rank within its bucket), exclusive
// scan of the counts and scatter (the shared counting sort, sort.wgsl), then `sort_buckets` orders each
// bucket by (voxel key, index), so that a voxel's particles are one run in index order.

@group(0) @binding(0) var<uniform> grid: BucketGrid;
@group(0) @binding(1) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(2) var<storage, read> live: array<u32>;
@group(0) @binding(3) var<storage, read_write> bucket_counts: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> particle_bucket: array<u32>;
@group(0) @binding(5) var<storage, read_write> particle_rank: array<u32>;
@group(0) @binding(6) var<storage, read_write> particle_key: array<vec2<u32>>;

@compute @workgroup_size(WORKGROUP)
fn count_voxels(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= live[0] {
        return;
    }
    let v = voxel_of(grid, load_particle(particles[i]));
    let b = voxel_bucket(v, live[STATE_BIN_TABLE]);
    particle_bucket[i] = b;
    particle_key[i] = voxel_key(v);
    particle_rank[i] = atomicAdd(&bucket_counts[b], 1u);
}
