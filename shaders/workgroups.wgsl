// The workgroup grid of every pass whose size the GPU decides (one thread per particle, per
// bucket in use, per scan element): appended to the generated prelude by src/sim/shader.rs, so
// every pass has the one definition (Rust: src/sim/dispatch.rs, MAX_WORKGROUPS_X).

// Indirect dispatch arguments for `groups` workgroups: one row of up to MAX_WORKGROUPS_X, else
// y = ceil(groups / MAX_WORKGROUPS_X) rows of x = ceil(groups / y) (fewer than y spare
// workgroups, which find no work: every pass checks its linear index against its count).
fn workgroup_grid(groups: u32) -> vec3<u32> {
    let g = max(groups, 1u);
    let y = (g + MAX_WORKGROUPS_X - 1u) / MAX_WORKGROUPS_X;
    return vec3<u32>((g + y - 1u) / y, y, 1u);
}

// Linear workgroup index of a dispatch laid out by workgroup_grid.
fn linear_workgroup(wg: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wg.x + wg.y * nwg.x;
}
