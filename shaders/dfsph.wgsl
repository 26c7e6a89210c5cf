// DFSPH gathers (Bender & Koschier 2017; CPU twin: src/reference/dfsph.rs; driver:
// src/sim/dfsph.rs; the control kernels around them: dfsph_control.wgsl). One visitor over the
// neighbour iteration of neighbours.wgsl, specialised by MODE:
//
//   MODE 0, gather: summed density rho_a / lambda, the factor alpha_a (unequal masses, own mirror
//           images), Monaghan's viscosity on the starting velocities, Eq 8 and delta measures,
//           the tolerated density jump; the solve's velocity starts as the particle's.
//   MODE 1, rates: D rho_a / Dt = sum_b m_b (v_a - v_b) . grad W_ab with the solve's velocities,
//           the Jacobi increment of the stiffness (projected, relaxed) and the error, summed in
//           fixed point (exact, order-independent) into `solver`.
//   MODE 2, apply: v_a -= scale sum_b m_b (dk_a / rho_a + dk_b / rho_b) grad W_ab.
//
// Colliders (collider.wgsl) add a volume boundary: rho0 V in the density, g_a = rho0 grad V in the
// factor, g_a . (v_a - v_solid) in the rates and dk_a / rho_a g_a in the apply.
//
// DENSITY_SOLVE picks the solve (false: divergence, scale 1; true: constant density, scale dt).
// The pair's m_b grad W_ab is recomputed in every mode with the same arithmetic (no pair lists:
// pair lists hold indices only, 4 bytes a neighbour).

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(5) var<storage, read_write> interactions: array<InteractionRecord>;
@group(0) @binding(6) var<storage, read_write> fields: array<DfsphField>;
@group(0) @binding(8) var<storage, read_write> solver: array<atomic<u32>>;
// The gather's neighbours, `solver[SOLVER_LIST_SLOTS]` slots per particle (0: no lists), each
// `j << 5 | mirror`, in the iteration's order: the solves' passes walk them instead of the grid.
// A particle with more neighbours than slots walks the grid (same neighbours, same order).
@group(0) @binding(9) var<storage, read_write> pair_lists: array<u32>;
// The colliders (collider.wgsl): a volume boundary in the density, the factor, the rates and the
// stiffness' velocity change (docs/architecture.md, "Colliders").
@group(0) @binding(10) var<storage, read> colliders: ColliderSet;

override MODE: u32 = 0u;
override DENSITY_SOLVE: bool = false;

// The per-workgroup error sum (fixed point) of the rates pass.
var<workgroup> workgroup_error: atomic<u32>;

struct NeighbourAcc {
    i: u32,
    list_slots: u32,
    a: Particle,
    // rates: the solve's velocity of a; apply: dk_a / rho_a.
    va: vec3<f32>,
    ka: f32,
    rho: f32,
    sum_grad: vec3<f32>,
    sum_grad2: f32,
    // Over a's own mirror images: sum of m grad W, of |m grad W|^2 / m_a, of the reflected m grad W.
    own: vec3<f32>,
    own_grad2: f32,
    own_flipped: vec3<f32>,
    viscous: vec3<f32>,
    chi: vec3<f32>,
    msum: f32,
    neighbours: u32,
    rate: f32,
    dv: vec3<f32>,
}

fn visit_neighbour(g: ptr<function, NeighbourAcc>, nb: Neighbour) {
    let a = (*g).a;
    let b = nb.b;
    let r = sqrt(nb.r2);
    let mb = b.mass * dynamics_correction(a.h, b.h, r);
    let wa = kernel_w_dw(r, a.h);
    let wb = kernel_w_dw(r, b.h);
    let grad = (0.5 * (wa.y + wb.y) / r) * nb.r_vec;
    let mgrad = mb * grad;
    if MODE == 0u {
        (*g).rho += mb * 0.5 * (wa.x + wb.x) * params.lattice_norm;
        (*g).sum_grad += mgrad;
        (*g).sum_grad2 += dot(mgrad, grad);
        if (*g).neighbours < (*g).list_slots {
            pair_lists[(*g).i * (*g).list_slots + (*g).neighbours] = (nb.j << 5u) | nb.mirror;
        }
        (*g).neighbours++;
        if nb.j == (*g).i {
            // One of a's own mirror images: it moves with a, reflected (dfsph::gather).
            (*g).own += mgrad;
            (*g).own_grad2 += dot(mgrad, mgrad) / a.mass;
            (*g).own_flipped += nb.sign * mgrad;
        }
        let vr = dot(a.velocity - nb.vb, nb.r_vec);
        (*g).viscous -= monaghan_pi(params.viscosity * params.speed_of_sound, vr, nb.r2, a.h, b.h, a.density, b.density) * mgrad;
        let support_a = SUPPORT * a.h;
        if nb.r2 < support_a * support_a {
            let mc = b.mass * neighbourhood_correction(a.h, b.h, r);
            (*g).chi += mc * (nb.xb - a.position);
            (*g).msum += mc;
        }
    } else if MODE == 1u {
        (*g).rate += dot((*g).va - nb.sign * fields[nb.j].velocity, mgrad);
    } else {
        (*g).dv += ((*g).ka + fields[nb.j].increment / fields[nb.j].density) * mgrad;
    }
}

// The neighbours the gather listed for particle i (= a), as for_each_neighbour gives them.
fn for_each_listed_neighbour(i: u32, a: Particle, acc: ptr<function, NeighbourAcc>, count: u32) {
    let bd = domain_boundary(params);
    let base = i * (*acc).list_slots;
    for (var n = 0u; n < count; n++) {
        let entry = pair_lists[base + n];
        let j = entry >> 5u;
        let mi = entry & 31u;
        var sign: vec3<f32>;
        var off: vec3<f32>;
        // Listed by the gather, so within reach.
        boundary_reflection(bd, mi, &sign, &off);
        let b = load_particle(particles[j]);
        let xb = sign * b.position + off;
        let r_vec = a.position - xb;
        visit_neighbour(acc, Neighbour(j, b, xb, sign * b.velocity, r_vec, dot(r_vec, r_vec), sign, mi));
    }
}

// The gather's results (MODE 0).
fn finish_gather(i: u32, g: NeighbourAcc, counts: vec2<u32>) {
    let a = g.a;
    // The colliders' volume boundary: rho0 V of the support is solid (after the lattice
    // normalisation), its gradient rho0 grad V (dfsph::gather).
    var rho = g.rho;
    var chi = g.chi;
    var msum = g.msum;
    var solid_gradient = vec3<f32>(0.0);
    var solid_flux = 0.0;
    let now = vec2<f32>(bitcast<f32>(state[STATE_TIME]), bitcast<f32>(state[STATE_TIME_C]));
    for (var c = 0u; c < colliders.count; c++) {
        let collider = collider_posed(c, now);
        if collider_distance(collider, a.position).x < SUPPORT * a.h {
            let vol = collider_volume(collider, a.position, a.h);
            rho += params.rest_density * vol.x;
            let grad = params.rest_density * vol.yzw;
            solid_gradient += grad;
            solid_flux += dot(grad, collider_velocity_at(collider, a.position));
            // The solid as water at rest in the surface measures (Eq 8, delta).
            let moments = collider_support_moments(collider, a.position, SUPPORT * a.h);
            chi += params.rest_density * moments.yzw;
            msum += params.rest_density * moments.x;
        }
    }
    // The solids mirror the particle's stiffness once: push = its own displacement per unit
    // stiffness.
    let push = g.sum_grad + g.own + solid_gradient;
    let sum_grad2 = g.sum_grad2 - g.own_grad2;
    let denominator = dot(push, g.sum_grad + solid_gradient) + a.mass * sum_grad2 - dot(push, g.own_flipped);
    var alpha = 0.0;
    if denominator > 0.0 && denominator < 3.4e38 {
        alpha = rho / denominator;
    }
    // The tolerated density excess (dfsph::JUMP_THRESHOLD): the last step's less its release, or
    // this step's jump above the threshold; never more than the compression.
    let rho0 = params.rest_density;
    let jump = rho - a.density - DFSPH_JUMP_THRESHOLD * rho0;
    let tolerated = max(min(max(a.warm_start.y * (1.0 - DFSPH_JUMP_RELEASE), jump), rho - rho0), 0.0);
    fields[i] = DfsphField(a.velocity, rho, alpha, 0.0, 0.0, tolerated, solid_gradient, solid_flux);
    var out: Interaction;
    out.acceleration = g.viscous;
    out.density_rate = 0.0;
    out.centre_offset = vec3<f32>(0.0);
    if msum > 0.0 {
        out.centre_offset = -chi / msum;
    }
    out.neighbour_mass = msum / a.mass;
    out.neighbours = g.neighbours;
    out.candidates = counts.x;
    out.slots = counts.y;
    interactions[i] = store_interaction(out);
}

// The Jacobi update of one particle (MODE 1): returns its error in fixed point.
fn finish_rates(i: u32, rate: f32) -> u32 {
    let f = fields[i];
    let rho0 = params.rest_density;
    var target_increment: f32;
    var error: f32;
    if DENSITY_SOLVE {
        let dt = bitcast<f32>(state[STATE_DT]);
        let start = f.density - f.tolerated;
        let predicted = start + dt * rate;
        // Half the static compression a step (dfsph::STATIC_RELEASE), the error on all of it.
        let aim = predicted - (1.0 - DFSPH_STATIC_RELEASE) * max(start - rho0, 0.0);
        target_increment = f.alpha * (aim - rho0) * (1.0 / (dt * dt));
        error = max(predicted - rho0, 0.0) / rho0;
    } else if load_interaction(interactions[i]).neighbours < DFSPH_SPARSE_NEIGHBOURS {
        // No correction for a sparse particle: the projection takes its stiffness to zero.
        target_increment = -3.4e38;
        error = 0.0;
    } else {
        target_increment = f.alpha * rate;
        error = max(rate, 0.0) * divergence_dt() / rho0;
    }
    // dfsph::jacobi_update: the Chebyshev weight of this iteration, the last increment.
    let omega = bitcast<f32>(atomicLoad(&solver[SOLVER_OMEGA]));
    // The relaxation, cut by dfsph_check's safeguard where the iteration diverges.
    let relaxation = bitcast<f32>(atomicLoad(&solver[SOLVER_RELAXATION]));
    var next: f32;
    if omega == 1.0 {
        next = max(f.stiffness + relaxation * target_increment, 0.0);
    } else {
        next = max(f.stiffness + omega * (relaxation * target_increment) + (omega - 1.0) * f.increment, 0.0);
    }
    fields[i].increment = next - f.stiffness;
    fields[i].stiffness = next;
    return u32(round(min(error, 1.0) * DFSPH_ERROR_SCALE));
}

// The divergence solve's time scale: the previous step's dt (ReferenceSolver::dfsph_phase).
fn divergence_dt() -> f32 {
    let previous = bitcast<f32>(state[STATE_DT]);
    if previous > 0.0 {
        return clamp(previous, 1e-7, params.time_step);
    }
    return params.time_step;
}

@compute @workgroup_size(WORKGROUP)
fn dfsph_gather(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    let in_range = i < state[STATE_LIVE];
    var quantised = 0u;
    if in_range {
        var g: NeighbourAcc;
        g.i = i;
        g.a = load_particle(particles[i]);
        g.va = vec3<f32>(0.0);
        g.ka = 0.0;
        g.rho = g.a.mass * kernel_w(0.0, g.a.h) * params.lattice_norm;
        g.sum_grad = vec3<f32>(0.0);
        g.sum_grad2 = 0.0;
        g.own = vec3<f32>(0.0);
        g.own_grad2 = 0.0;
        g.own_flipped = vec3<f32>(0.0);
        g.viscous = vec3<f32>(0.0);
        g.chi = vec3<f32>(0.0);
        g.msum = 0.0;
        g.neighbours = 0u;
        g.rate = 0.0;
        g.dv = vec3<f32>(0.0);
        g.list_slots = atomicLoad(&solver[SOLVER_LIST_SLOTS]);
        if MODE == 1u {
            g.va = fields[i].velocity;
        } else if MODE == 2u {
            g.ka = fields[i].increment / fields[i].density;
        }
        var counts = vec2<u32>(0u);
        if MODE != 0u && load_interaction(interactions[i]).neighbours <= g.list_slots {
            for_each_listed_neighbour(i, g.a, &g, load_interaction(interactions[i]).neighbours);
        } else {
            counts = for_each_neighbour(i, g.a, &g);
        }
        if MODE == 0u {
            finish_gather(i, g, counts);
        } else if MODE == 1u {
            // The solids' share: rho0 grad V . (v_a - v_solid).
            let f = fields[i];
            quantised = finish_rates(i, g.rate + dot(g.va, f.solid_gradient) - f.solid_flux);
        } else {
            var scale = 1.0;
            if DENSITY_SOLVE {
                scale = bitcast<f32>(state[STATE_DT]);
            }
            // The solids' share of the stiffness' velocity change: dk_a / rho_a g_a.
            let f = fields[i];
            fields[i].velocity = f.velocity - scale * (g.dv + g.ka * f.solid_gradient);
        }
    }
    if MODE == 1u {
        // The workgroup's errors, then one 64-bit add (carry into the high word).
        atomicAdd(&workgroup_error, quantised);
        workgroupBarrier();
        if lid == 0u {
            let sum = atomicLoad(&workgroup_error);
            let old = atomicAdd(&solver[SOLVER_ERROR_LO], sum);
            if old + sum < old {
                atomicAdd(&solver[SOLVER_ERROR_HI], 1u);
            }
        }
    }
}
