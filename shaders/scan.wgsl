// Exclusive prefix sum of u32, one level of a multi-level scan (Rust driver: src/sim/scan.rs).
//
// Level k scans its array in place in blocks of WORKGROUP (256) and writes each block's total to `sums`;
// the next level scans `sums`, and `add_block_sums` adds the scanned totals back. The length of
// level 0 is `params.static_len`, or, when `params.dynamic_len != 0`, the GPU-resident value
// `length[params.length_index]` (e.g. the live particle count): nothing is read back.

const BLOCK: u32 = WORKGROUP;

struct ScanParams {
    // Level of this dispatch (0 = the input array).
    level: u32,
    // Length of level 0 when not dynamic.
    static_len: u32,
    // Non-zero: take the length of level 0 from `length[length_index]`.
    dynamic_len: u32,
    length_index: u32,
}

@group(0) @binding(0) var<uniform> params: ScanParams;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> sums: array<u32>;
@group(0) @binding(3) var<storage, read> length: array<u32>;

var<workgroup> tile: array<u32, BLOCK>;

fn level_len() -> u32 {
    var n = params.static_len;
    if params.dynamic_len != 0u {
        n = length[params.length_index];
    }
    for (var k = 0u; k < params.level; k++) {
        n = (n + BLOCK - 1u) / BLOCK;
    }
    return n;
}

// Linear workgroup index of a 2-D dispatch (more than 65,535 workgroups).
fn block_index(wg: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wg.x + wg.y * nwg.x;
}

@compute @workgroup_size(WORKGROUP)
fn scan_blocks(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let n = level_len();
    let block = block_index(wg, nwg);
    let i = block * BLOCK + lid;
    var v = 0u;
    if i < n {
        v = data[i];
    }
    tile[lid] = v;
    workgroupBarrier();
    // Hillis-Steele inclusive scan in workgroup memory.
    for (var offset = 1u; offset < BLOCK; offset = offset << 1u) {
        var add = 0u;
        if lid >= offset {
            add = tile[lid - offset];
        }
        workgroupBarrier();
        tile[lid] = tile[lid] + add;
        workgroupBarrier();
    }
    if i < n {
        data[i] = tile[lid] - v; // exclusive
    }
    if lid == BLOCK - 1u && block * BLOCK < max(n, 1u) {
        sums[block] = tile[lid];
    }
}

@compute @workgroup_size(WORKGROUP)
fn add_block_sums(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let n = level_len();
    let block = block_index(wg, nwg);
    let i = block * BLOCK + lid;
    if i < n {
        data[i] = data[i] + sums[block];
    }
}

// Writes the indirect dispatch arguments (x, y, 1) of every level: blocks = ceil(len_k / BLOCK),
// split into x <= 65,535 and y. Run as a single invocation before the scan.
@group(0) @binding(4) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn write_args() {
    var n = params.static_len;
    if params.dynamic_len != 0u {
        n = length[params.length_index];
    }
    for (var k = 0u; k < params.level; k++) {
        let blocks = max((n + BLOCK - 1u) / BLOCK, 1u);
        let x = min(blocks, 65535u);
        args[3u * k] = x;
        args[3u * k + 1u] = (blocks + x - 1u) / x;
        args[3u * k + 2u] = 1u;
        n = (n + BLOCK - 1u) / BLOCK;
    }
}
