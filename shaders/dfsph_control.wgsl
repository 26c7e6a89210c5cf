// DFSPH control and per-particle kernels (CPU twin: src/reference/dfsph.rs `step` and `solve`;
// driver: src/sim/dfsph.rs; the gathers: dfsph.wgsl). The order of one step:
//
//   dfsph_begin (divergence)   clear the solve's words, arm its indirect arguments
//   N x [rates, dfsph_check, apply]   (N = solver_max_iterations; once converged the check zeroes
//                                      the arguments, so the remaining passes dispatch nothing)
//   dfsph_reduce_flow          v_max, a_max of the divergence-free velocities
//   dfsph_choose_dt            dt = min(time_step, C h_min / v_max, 0.25 sqrt(h_min / a_max));
//                              the divergence solve's report into the step state
//   dfsph_begin (density), dfsph_predict (v* = v + dt (g + viscosity), warm start), apply
//   N x [rates, dfsph_check, apply]
//   dfsph_finish               positions, walls and colliders, classification, density, h, warm start
//   dfsph_report               the density solve's report into the step state
//
// The decision to stop is the GPU's: nothing is read back inside a step.

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<uniform> adaptive: AdaptiveParams;
@group(0) @binding(2) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> particles: array<ParticleRecord>;
@group(0) @binding(4) var<storage, read> interactions: array<InteractionRecord>;
@group(0) @binding(5) var<storage, read_write> fields: array<DfsphField>;
@group(0) @binding(6) var<storage, read_write> solver: array<u32>;
@group(0) @binding(7) var<storage, read> particle_args: array<u32>;
@group(0) @binding(8) var<storage, read_write> solver_args: array<u32>;
@group(0) @binding(9) var<storage, read> colliders: ColliderSet;
// The fluid's force and torque on each collider over the step: 6 components of 2 words each
// (a 64-bit fixed-point sum, FORCE_SCALE per N or N m, low word first), cleared by dfsph_begin.
@group(0) @binding(10) var<storage, read_write> collider_forces: array<atomic<u32>>;

// Adds one component (a signed fixed-point value) to word pair `k`: the low word's carry into the
// high word, the sign extended (two's complement), so the 64-bit sum is exact in any order.
fn add_force_word(k: u32, value: f32) {
    let q = i32(clamp(round(value * FORCE_SCALE), -2147483520.0, 2147483520.0));
    if q == 0 {
        return;
    }
    let lo = bitcast<u32>(q);
    let old = atomicAdd(&collider_forces[2u * k], lo);
    var hi = select(0u, 0xffffffffu, q < 0);
    if old + lo < old {
        hi += 1u;
    }
    if hi != 0u {
        atomicAdd(&collider_forces[2u * k + 1u], hi);
    }
}

// The step-state time words at the step's start, for collider_posed (the passes of a step read
// them before finish_step advances them).
fn step_time() -> vec2<f32> {
    return vec2<f32>(bitcast<f32>(atomicLoad(&state[STATE_TIME])), bitcast<f32>(atomicLoad(&state[STATE_TIME_C])));
}

// ColliderForce::add: force f applied at `at` on collider c, whose translation this step is
// `centre` (collider_posed's).
fn add_collider_force(c: u32, centre: vec3<f32>, f: vec3<f32>, at: vec3<f32>) {
    let torque = cross(at - centre, f);
    let base = 6u * c;
    add_force_word(base, f.x);
    add_force_word(base + 1u, f.y);
    add_force_word(base + 2u, f.z);
    add_force_word(base + 3u, torque.x);
    add_force_word(base + 4u, torque.y);
    add_force_word(base + 5u, torque.z);
}

// The reaction on each collider to its share of the solve's velocity change of particle i,
// m (k / rho) g_c / scale (dfsph::step_with_colliders): the divergence solve with scale dt, the
// constant-density solve with scale 1.
fn add_solve_forces(i: u32, k: f32, scale: f32) {
    let p = load_particle(particles[i]);
    let share = p.mass / fields[i].density * k / scale;
    if share == 0.0 {
        return;
    }
    let now = step_time();
    for (var c = 0u; c < colliders.count; c++) {
        let collider = collider_posed(c, now);
        if collider_distance(collider, p.position).x < SUPPORT * p.h {
            let g = params.rest_density * collider_volume(collider, p.position, p.h).yzw;
            add_collider_force(c, collider.translation, share * g, p.position);
        }
    }
}

override DENSITY_SOLVE: bool = false;

// The first word of the running solve's report (iterations, error bits, converged).
fn report_base() -> u32 {
    if DENSITY_SOLVE {
        return SOLVER_DENSITY;
    }
    return SOLVER_DIVERGENCE;
}

// Starts a solve: its counters cleared, its passes dispatched over the live particles. Before the
// divergence solve, also clears the flow reductions of dfsph_reduce_flow.
@compute @workgroup_size(1)
fn dfsph_begin() {
    let base = report_base();
    solver[SOLVER_ERROR_LO] = 0u;
    solver[SOLVER_ERROR_HI] = 0u;
    solver[base] = 0u;
    solver[base + 1u] = 0u;
    solver[base + 2u] = 0u;
    solver[SOLVER_OMEGA] = bitcast<u32>(1.0);
    solver[SOLVER_RELAXATION] = bitcast<u32>(DFSPH_RELAXATION);
    solver[SOLVER_ERRORS] = 0u;
    solver[SOLVER_ERRORS + 1u] = 0u;
    solver[SOLVER_WATCHED] = 0u;
    solver_args[0] = particle_args[0];
    solver_args[1] = particle_args[1];
    solver_args[2] = particle_args[2];
    if !DENSITY_SOLVE {
        atomicStore(&state[STATE_V_MAX], 0u);
        atomicStore(&state[STATE_A_MAX], 0u);
        if colliders.accumulate == 0u {
            for (var k = 0u; k < COLLIDER_FORCE_WORDS * colliders.count; k++) {
                atomicStore(&collider_forces[k], 0u);
            }
        }
    }
}

// After a rates pass (dfsph::solve): the mean error; converged once it is within the tolerance
// after the fewest iterations, which zeroes the arguments of the remaining passes; otherwise the
// coming apply pass counts as an iteration.
@compute @workgroup_size(1)
fn dfsph_check() {
    let base = report_base();
    if solver[base + 2u] != 0u {
        return;
    }
    let live = atomicLoad(&state[STATE_LIVE]);
    let sum = f32(solver[SOLVER_ERROR_HI]) * 4294967296.0 + f32(solver[SOLVER_ERROR_LO]);
    solver[SOLVER_ERROR_LO] = 0u;
    solver[SOLVER_ERROR_HI] = 0u;
    var error = 0.0;
    if live > 0u {
        error = sum / DFSPH_ERROR_SCALE / f32(live);
    }
    solver[base + 1u] = bitcast<u32>(error);
    var tolerance = params.divergence_tolerance;
    var fewest = DFSPH_MIN_DIVERGENCE_ITERATIONS;
    if DENSITY_SOLVE {
        tolerance = params.solver_tolerance;
        fewest = DFSPH_MIN_DENSITY_ITERATIONS;
    }
    if error <= tolerance && solver[base] >= fewest {
        solver[base + 2u] = 1u;
        solver_args[0] = 0u;
        solver_args[1] = 0u;
        solver_args[2] = 0u;
        return;
    }
    solver[base] += 1u;
    // The divergence safeguard (dfsph::Safeguard): an error above the one two iterations before
    // (the same phase of the growing mode's zigzag) cuts the relaxation of the rest of the solve.
    let before = bitcast<f32>(solver[SOLVER_ERRORS + 1u]);
    if solver[SOLVER_WATCHED] >= 2u && error > before {
        solver[SOLVER_RELAXATION] = bitcast<u32>(bitcast<f32>(solver[SOLVER_RELAXATION]) * DFSPH_SAFEGUARD_FACTOR);
        solver[SOLVER_WATCHED] = 0u;
    }
    solver[SOLVER_ERRORS + 1u] = solver[SOLVER_ERRORS];
    solver[SOLVER_ERRORS] = bitcast<u32>(error);
    solver[SOLVER_WATCHED] += 1u;
    // The next rates pass's Chebyshev weight (dfsph::chebyshev_weight; 1 when the acceleration is 0).
    let r2 = params.solver_acceleration * params.solver_acceleration;
    var omega = 2.0 / (2.0 - r2);
    if solver[base] > 1u {
        omega = 4.0 / (4.0 - r2 * bitcast<f32>(solver[SOLVER_OMEGA]));
    }
    solver[SOLVER_OMEGA] = bitcast<u32>(omega);
}

// The flow's v_max and a_max = max |g + viscosity| (at least |g|) for the time step.
@compute @workgroup_size(WORKGROUP)
fn dfsph_reduce_flow(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    atomicMax(&state[STATE_V_MAX], bitcast<u32>(length(fields[i].velocity)));
    atomicMax(&state[STATE_A_MAX], bitcast<u32>(length(load_interaction(interactions[i]).acceleration + params.gravity)));
}

// The time step from the flow and the colliders' speed, not the speed of sound (dfsph::step),
// and the divergence solve's report into the step state.
@compute @workgroup_size(1)
fn dfsph_choose_dt() {
    let h_min = bitcast<f32>(atomicLoad(&state[STATE_H_MIN]));
    // The colliders' surfaces, like the particles, move at most C h_min per step.
    var v_max = bitcast<f32>(atomicLoad(&state[STATE_V_MAX]));
    for (var c = 0u; c < colliders.count; c++) {
        v_max = max(v_max, collider_surface_speed(colliders.items[c]));
    }
    let a_max = max(bitcast<f32>(atomicLoad(&state[STATE_A_MAX])), length(params.gravity));
    var dt = params.time_step;
    if h_min < 3.0e38 {
        if v_max > 0.0 {
            dt = min(dt, params.courant * h_min / v_max);
        }
        if a_max > 0.0 {
            dt = min(dt, 0.25 * sqrt(h_min / a_max));
        }
    }
    atomicStore(&state[STATE_DT], bitcast<u32>(dt));
    atomicStore(&state[STATE_DIVERGENCE_ITERATIONS], solver[SOLVER_DIVERGENCE]);
    // Unconverged at the cap (below it the recording ran out: dfsph_report counts that).
    if solver[SOLVER_DIVERGENCE + 2u] == 0u && solver[SOLVER_DIVERGENCE] >= params.solver_max_iterations {
        atomicAdd(&state[STATE_UNCONVERGED_SOLVES], 1u);
    }
}

// v* = v + dt (g + viscosity); the constant-density solve's warm start as its first increment.
@compute @workgroup_size(WORKGROUP)
fn dfsph_predict(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let dt = bitcast<f32>(atomicLoad(&state[STATE_DT]));
    if colliders.count > 0u {
        // The divergence solve's final stiffness, before the density solve takes the field.
        add_solve_forces(i, fields[i].stiffness, dt);
    }
    let k = DFSPH_WARM_START * max(load_particle(particles[i]).warm_start.x, 0.0);
    fields[i].velocity = fields[i].velocity + dt * (load_interaction(interactions[i]).acceleration + params.gravity);
    fields[i].stiffness = k;
    fields[i].increment = k;
}

// Positions, walls, classification, the summed density, h = sigma (m / rho0)^(1/3) and the warm
// start for the next step.
@compute @workgroup_size(WORKGROUP)
fn dfsph_finish(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    let dt = bitcast<f32>(atomicLoad(&state[STATE_DT]));
    var p = load_particle(particles[i]);
    let f = fields[i];
    let kind = classify(p, load_interaction(interactions[i]), adaptive);
    var v = f.velocity;
    var x = p.position + dt * v;
    let bd = domain_boundary(params);
    boundary_resolve(bd, &x, &v);
    if colliders.count > 0u {
        add_solve_forces(i, f.stiffness, 1.0);
        let now = step_time();
        for (var c = 0u; c < colliders.count; c++) {
            let before = v;
            let collider = collider_posed(c, now);
            collider_resolve(collider, &x, &v, COLLIDER_CONTACT_MARGIN * p.h);
            if any(v != before) {
                // The solid took the momentum the particle lost.
                add_collider_force(c, collider.translation, -p.mass * (v - before) / dt, x);
            }
        }
        // A collider against a wall may push a particle out of the box: the walls win.
        boundary_resolve(bd, &x, &v);
    }
    let rho0 = params.rest_density;
    p.position = x;
    p.velocity = v;
    p.flags = (p.flags & ~(FLAG_SURFACE | FLAG_INNER)) | kind;
    p.density = clamp(f.density, 0.5 * rho0, 2.0 * rho0);
    p.h = params.sigma * pow(p.mass / rho0, 1.0 / 3.0);
    p.warm_start = vec2<f32>(f.stiffness, f.tolerated);
    particles[i] = store_particle(p);
}

// The constant-density solve's report into the step state.
@compute @workgroup_size(1)
fn dfsph_report() {
    atomicStore(&state[STATE_SOLVER_ITERATIONS], solver[SOLVER_DENSITY]);
    atomicStore(&state[STATE_DENSITY_ERROR], solver[SOLVER_DENSITY + 1u]);
    // An unconverged solve below the cap ran out of recorded iterations (GpuDfsph's recording);
    // at the cap it did not converge.
    var truncated = solver[SOLVER_DIVERGENCE + 2u] == 0u && solver[SOLVER_DIVERGENCE] < params.solver_max_iterations;
    if solver[SOLVER_DENSITY + 2u] == 0u {
        if solver[SOLVER_DENSITY] < params.solver_max_iterations {
            truncated = true;
        } else {
            atomicAdd(&state[STATE_UNCONVERGED_SOLVES], 1u);
        }
    }
    if truncated {
        atomicAdd(&state[STATE_TRUNCATED_SOLVES], 1u);
    }
}

// Leaving DFSPH for the weakly compressible solver (ReferenceSolver::set_params): the summed
// densities of the surface are lifted to rho0 (the continuity equation would read a deficit as
// tension), the warm starts cleared.
@compute @workgroup_size(WORKGROUP)
fn dfsph_leave(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= atomicLoad(&state[STATE_LIVE]) {
        return;
    }
    var p = load_particle(particles[i]);
    p.density = max(p.density, params.rest_density);
    p.h = params.sigma * pow(p.mass / p.density, 1.0 / 3.0);
    p.warm_start = vec2<f32>(0.0);
    particles[i] = store_particle(p);
}
