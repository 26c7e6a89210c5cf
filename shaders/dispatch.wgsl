// Indirect dispatch arguments for passes over the live particles (Rust: src/sim/dispatch.rs).
// One thread per particle in workgroups of WORKGROUP (256, from the prelude); beyond 65,535 workgroups the grid becomes 2-D.

@group(0) @binding(0) var<storage, read> live: array<u32>;
@group(0) @binding(1) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1)
fn write_particle_args() {
    let groups = max((live[0] + WORKGROUP - 1u) / WORKGROUP, 1u);
    let x = min(groups, 65535u);
    args[0] = x;
    args[1] = (groups + x - 1u) / x;
    args[2] = 1u;
}
