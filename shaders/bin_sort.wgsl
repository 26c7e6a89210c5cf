// Pass 1c, bin: orders each bucket of the sorted indices by (voxel key, index) (one thread per
// bucket, insertion sort: a bucket holds a handful of particles), the order of the CPU twin
// (reference::bin::bin). Driver: src/sim/bin.rs.

@group(0) @binding(1) var<storage, read> live: array<u32>;
@group(0) @binding(2) var<storage, read> bucket_offsets: array<u32>;
@group(0) @binding(3) var<storage, read> particle_key: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> sorted: array<u32>;

fn before(a: u32, b: u32) -> bool {
    let ka = particle_key[a];
    let kb = particle_key[b];
    return key_less(ka, kb) || (all(ka == kb) && a < b);
}

@compute @workgroup_size(WORKGROUP)
fn sort_buckets(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let b = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    let table = live[STATE_BIN_TABLE];
    if b >= table {
        return;
    }
    let start = bucket_offsets[b];
    var end = live[0];
    if b + 1u < table {
        end = bucket_offsets[b + 1u];
    }
    for (var i = start + 1u; i < end; i++) {
        let v = sorted[i];
        var j = i;
        while j > start && before(v, sorted[j - 1u]) {
            sorted[j] = sorted[j - 1u];
            j--;
        }
        sorted[j] = v;
    }
}
