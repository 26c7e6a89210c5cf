// Pass 5, surface list (paper section 6; CPU twin: ReferenceSolver::surface_indices; driver:
// src/sim/surface.rs). The surface particles, compacted in index order into the render buffer as
// vec4(position, h): `mark_surface` flags them, the flags are scanned (scan.wgsl), `write_surface`
// scatters, `finish_surface` (one thread) stores the count in the step state.

@group(0) @binding(0) var<storage, read_write> state: array<u32>;
@group(0) @binding(1) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(2) var<storage, read_write> surface_rank: array<u32>;
@group(0) @binding(3) var<storage, read_write> surface: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> surface_total: array<u32>;

fn is_surface(i: u32) -> bool {
    return (load_particle(particles[i]).flags & FLAG_SURFACE) != 0u;
}

@compute @workgroup_size(WORKGROUP)
fn mark_surface(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    surface_rank[i] = select(0u, 1u, is_surface(i));
}

@compute @workgroup_size(WORKGROUP)
fn write_surface(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] || !is_surface(i) {
        return;
    }
    let p = load_particle(particles[i]);
    surface[surface_rank[i]] = vec4<f32>(p.position, p.h);
}

@compute @workgroup_size(1)
fn finish_surface() {
    state[STATE_SURFACE] = surface_total[0];
}
