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
// Most workgroups along x in one dispatch row (write_args).
const MAX_X: u32 = 16384u;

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

// Linear workgroup index of a 2-D dispatch (more than 65,535 workgroups).
fn block_index(wg: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wg.x + wg.y * nwg.x;
}

@compute @workgroup_size(WORKGROUP)
fn scan_blocks(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let n = level_len();
    let block = block_index(wg, nwg);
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
    let block = block_index(wg, nwg);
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

// Writes the indirect dispatch arguments (x, y, 1) of every level: blocks = ceil(len_k / BLOCK),
// as y = ceil(blocks / MAX_X) rows of x = ceil(blocks / y) workgroups (fewer than y spare ones,
// which find no elements). MAX_X is well under the 65,535 a dimension allows so that a test on
// lavapipe (128 MiB per storage binding) reaches the 2-D path. Run as a single invocation before
// the scan.
@group(0) @binding(4) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn write_args() {
    var n = params.static_len;
    if params.dynamic_len != 0u {
        n = length[params.length_index];
    }
    for (var k = 0u; k < params.level; k++) {
        let blocks = max((n + BLOCK - 1u) / BLOCK, 1u);
        let y = (blocks + MAX_X - 1u) / MAX_X;
        args[3u * k] = (blocks + y - 1u) / y;
        args[3u * k + 1u] = y;
        args[3u * k + 2u] = 1u;
        n = (n + BLOCK - 1u) / BLOCK;
    }
}
