// Pass 4a, update (paper section 5.3 step 4; CPU twin: src/reference/update.rs; driver:
// src/sim/update.rs). `advance_density` runs between the two gathers: rho += dt d rho/dt
// (clamped to [rho0/2, 2 rho0]), h from Eq 3, and the pressure term P / rho^2 of Eq 2.
// `integrate` runs after the force gather: symplectic Euler, the walls, surface/inner
// classification (Eq 8 distance and the delta criterion), and the a_max reduction for the next
// step's time step.

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<uniform> adaptive: AdaptiveParams;
@group(0) @binding(2) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> particles: array<ParticleRecord>;
@group(0) @binding(4) var<storage, read> interactions: array<InteractionRecord>;
@group(0) @binding(5) var<storage, read_write> pressure_terms: array<f32>;

@compute @workgroup_size(WORKGROUP)
fn advance_density(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let dt = bitcast<f32>(atomicLoad(&state[STATE_DT]));
    var p = load_particle(particles[i]);
    p.density = clamp(p.density + dt * load_interaction(interactions[i]).density_rate, 0.5 * params.rest_density, 2.0 * params.rest_density);
    p.h = params.sigma * pow(p.mass / p.density, 1.0 / 3.0);
    particles[i] = store_particle(p);
    pressure_terms[i] = tait_pressure(p.density, params) / (p.density * p.density);
}

@compute @workgroup_size(WORKGROUP)
fn integrate(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let dt = bitcast<f32>(atomicLoad(&state[STATE_DT]));
    var p = load_particle(particles[i]);
    let inter = load_interaction(interactions[i]);
    let kind = classify(p, inter, adaptive);
    let a = inter.acceleration + params.gravity;
    atomicMax(&state[STATE_A_MAX], bitcast<u32>(length(a)));
    var v = p.velocity + dt * a;
    var x = p.position + dt * v;
    boundary_resolve(domain_boundary(params), &x, &v);
    p.position = x;
    p.velocity = v;
    p.flags = (p.flags & ~(FLAG_SURFACE | FLAG_INNER)) | kind;
    particles[i] = store_particle(p);
}
