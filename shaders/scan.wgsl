// Exclusive prefix sum of u32, one level of a multi-level scan (Rust driver: src/sim/scan.rs).
//
// Level k scans its array in place in blocks of WORKGROUP * SCAN_ITEMS (1,024) and writes each block's
// total to `sums`; the next level scans `sums`, and `add_block_sums` adds the scanned totals back.
// Within a block each invocation scans SCAN_ITEMS consecutive elements on its own and the
// workgroup scans the invocations' totals: a quarter of the workgroups and barriers per element of
// a block of WORKGROUP (on lavapipe the scans took 7-10% of a step with blocks of 256). The length of
// level 0 is `params.static_len`, or, when `params.dynamic_len != 0`, the GPU-resident value
// `length[params.length_index]` (e.g. the live particle count): nothing is read back.

const BLOCK: u32 = WORKGROUP * SCAN_ITEMS;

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
var<workgroup> totals: array<u32, WORKGROUP>;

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

@compute @workgroup_size(WORKGROUP)
fn scan_blocks(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let n = level_len();
    let block = linear_workgroup(wg, nwg);
    let base = block * BLOCK;
    // Coalesced loads: element k * WORKGROUP + lid of the block.
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        let i = base + k * WORKGROUP + lid;
        var v = 0u;
        if i < n {
            v = data[i];
        }
        tile[k * WORKGROUP + lid] = v;
    }
    workgroupBarrier();
    // Each invocation's SCAN_ITEMS consecutive elements, scanned in place (exclusive).
    var sum = 0u;
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        let t = lid * SCAN_ITEMS + k;
        let v = tile[t];
        tile[t] = sum;
        sum = sum + v;
    }
    totals[lid] = sum;
    workgroupBarrier();
    // Hillis-Steele inclusive scan of the invocations' totals in workgroup memory.
    for (var offset = 1u; offset < WORKGROUP; offset = offset << 1u) {
        var add = 0u;
        if lid >= offset {
            add = totals[lid - offset];
        }
        workgroupBarrier();
        totals[lid] = totals[lid] + add;
        workgroupBarrier();
    }
    let before = totals[lid] - sum;
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        tile[lid * SCAN_ITEMS + k] = tile[lid * SCAN_ITEMS + k] + before;
    }
    workgroupBarrier();
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        let i = base + k * WORKGROUP + lid;
        if i < n {
            data[i] = tile[k * WORKGROUP + lid];
        }
    }
    if lid == WORKGROUP - 1u && base < max(n, 1u) {
        sums[block] = totals[lid];
    }
}

@compute @workgroup_size(WORKGROUP)
fn add_block_sums(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let n = level_len();
    let block = linear_workgroup(wg, nwg);
    // A spare workgroup of the last dispatch row has no block (and no total to read).
    if block * BLOCK >= n {
        return;
    }
    let add = sums[block];
    for (var k = 0u; k < SCAN_ITEMS; k++) {
        let i = block * BLOCK + k * WORKGROUP + lid;
        if i < n {
            data[i] = data[i] + add;
        }
    }
}

// Writes the indirect dispatch arguments of every level: workgroup_grid of blocks = ceil(len_k /
// BLOCK) workgroups (2-D beyond MAX_WORKGROUPS_X, which find no elements in their spare ones).
// Run as a single invocation before the scan.
@group(0) @binding(4) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn write_args() {
    var n = params.static_len;
    if params.dynamic_len != 0u {
        n = length[params.length_index];
    }
    for (var k = 0u; k < params.level; k++) {
        let grid = workgroup_grid((n + BLOCK - 1u) / BLOCK);
        args[3u * k] = grid.x;
        args[3u * k + 1u] = grid.y;
        args[3u * k + 2u] = grid.z;
        n = (n + BLOCK - 1u) / BLOCK;
    }
}
