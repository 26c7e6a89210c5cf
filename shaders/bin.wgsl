// Pass 1, bin (paper section 5.3 step 1; CPU twin: src/reference/bin.rs; driver: src/sim/bin.rs).
// Counting sort of the live particles by voxel: count with atomics (each particle keeps its rank
// within its voxel), exclusive scan of the counts (scan.wgsl), scatter. The order within a voxel
// is whatever the atomics gave; the merge pass restores index order.

@group(0) @binding(0) var<uniform> grid: BucketGrid;
@group(0) @binding(1) var<storage, read> particles: array<Particle>;
@group(0) @binding(2) var<storage, read> live: array<u32>;
@group(0) @binding(3) var<storage, read_write> voxel_counts: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> particle_voxel: array<u32>;
@group(0) @binding(5) var<storage, read_write> particle_rank: array<u32>;

@compute @workgroup_size(256)
fn count_voxels(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
    if i >= live[0] {
        return;
    }
    let v = voxel_of(grid, particles[i]);
    particle_voxel[i] = v;
    particle_rank[i] = atomicAdd(&voxel_counts[v], 1u);
}
