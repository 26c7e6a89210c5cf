// The counting sort every binning of particles into buckets uses (driver: src/sim/sort.rs; CPU
// twins: reference::bin::bin and reference::neighbors::NeighbourGrid::build): the binning table
// and the neighbour table both run
//   bucket_args -> clear_buckets -> (the pass's count: bucket and rank per particle, atomics)
//   -> scan.wgsl (counts to offsets) -> scatter -> (the pass's order within each bucket),
// over the table in use, `state[sort.table_word]` buckets (it follows the live count), never
// over the whole allocation.

struct SortParams {
    // The step-state word holding the table in use (STATE_BIN_TABLE or STATE_CELLS).
    table_word: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> sort: SortParams;
@group(0) @binding(1) var<storage, read> live: array<u32>;
@group(0) @binding(2) var<storage, read_write> bucket_offsets: array<u32>;
@group(0) @binding(3) var<storage, read> particle_bucket: array<u32>;
@group(0) @binding(4) var<storage, read> particle_rank: array<u32>;
@group(0) @binding(5) var<storage, read_write> sorted: array<u32>;
@group(0) @binding(6) var<storage, read_write> bucket_args: array<u32>;

// Indirect arguments for one thread per bucket in use (2-D beyond MAX_WORKGROUPS_X workgroups: workgroup_grid).
@compute @workgroup_size(1)
fn write_bucket_args() {
    let grid = workgroup_grid((live[sort.table_word] + WORKGROUP - 1u) / WORKGROUP);
    bucket_args[0] = grid.x;
    bucket_args[1] = grid.y;
    bucket_args[2] = grid.z;
}

// Zeroes the counts of the buckets in use (dispatched by bucket_args).
@compute @workgroup_size(WORKGROUP)
fn clear_buckets(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let b = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if b < live[sort.table_word] {
        bucket_offsets[b] = 0u;
    }
}

// sorted[offset[bucket] + rank] = particle index.
@compute @workgroup_size(WORKGROUP)
fn scatter(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= live[STATE_LIVE] {
        return;
    }
    sorted[bucket_offsets[particle_bucket[i]] + particle_rank[i]] = i;
}
