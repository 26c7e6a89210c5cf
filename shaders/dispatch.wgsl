// Indirect dispatch arguments for passes over the live particles (Rust: src/sim/dispatch.rs).
// One thread per particle in workgroups of WORKGROUP (256, from the prelude); beyond MAX_WORKGROUPS_X workgroups the grid becomes 2-D (workgroup_grid).

@group(0) @binding(0) var<storage, read> live: array<u32>;
@group(0) @binding(1) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn write_particle_args() {
    let grid = workgroup_grid((live[0] + WORKGROUP - 1u) / WORKGROUP);
    args[0] = grid.x;
    args[1] = grid.y;
    args[2] = grid.z;
}
