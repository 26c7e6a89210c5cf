// Pass 3, interact (paper section 5.3 step 3; CPU twin: src/reference/interact.rs; driver:
// src/sim/interact.rs), as two gathers: `density` (Eq 4, Eq 8, the delta sum) from x, v; then,
// after the density update, `forces` (Eq 2 with Eq 5 and Monaghan's Pi_ab). Walls are mirrors:
// the images of nearby particles (reflected position, reversed normal velocity) are neighbours
// too. Neighbours come from the iteration of neighbours.wgsl over the grid of grid.wgsl.

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> particles: array<ParticleRecord>;
@group(0) @binding(5) var<storage, read_write> interactions: array<InteractionRecord>;
@group(0) @binding(6) var<storage, read> pressure_terms: array<f32>;

// Specialised per pipeline: false = the density gather, true = the force gather. Both gathers
// share the neighbour iteration (neighbours.wgsl) and this visitor; the other branch is compiled
// away.
override FORCES: bool = false;

// What the gathers sum over the neighbours of `a`.
struct NeighbourAcc {
    a: Particle,
    // P_a / rho_a^2 (force gather).
    pa: f32,
    acc: vec3<f32>,
    drho: f32,
    chi: vec3<f32>,
    msum: f32,
    neighbours: u32,
}

fn visit_neighbour(g: ptr<function, NeighbourAcc>, nb: Neighbour) {
    let a = (*g).a;
    let b = nb.b;
    let r2 = nb.r2;
    let r_vec = nb.r_vec;
    let r = sqrt(r2);
    let mb = b.mass * dynamics_correction(a.h, b.h, r);
    let grad = kernel_dw_sym(r, a.h, b.h) / r; // grad W = grad * r_vec
    let vr = dot(a.velocity - nb.vb, r_vec);
    if FORCES {
        // Eq 2 with Eq 5 and Monaghan's Pi_ab.
        let pi = monaghan_pi(params.viscosity * params.speed_of_sound, vr, r2, a.h, b.h, a.density, b.density);
        (*g).acc -= mb * ((*g).pa + pressure_terms[nb.j] + pi) * grad * r_vec;
    } else {
        // Eq 4, and Eq 8 with the delta sum over p's own neighbourhood.
        (*g).neighbours++;
        (*g).drho += mb * grad * vr;
        let support_a = SUPPORT * a.h;
        if r2 < support_a * support_a {
            let mc = b.mass * neighbourhood_correction(a.h, b.h, r);
            (*g).chi += mc * (nb.xb - a.position);
            (*g).msum += mc;
        }
    }
}

@compute @workgroup_size(WORKGROUP)
fn gather(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * WORKGROUP + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    var g: NeighbourAcc;
    g.a = load_particle(particles[i]);
    g.pa = 0.0;
    if FORCES {
        g.pa = pressure_terms[i];
    }
    g.acc = vec3<f32>(0.0);
    g.drho = 0.0;
    g.chi = vec3<f32>(0.0);
    g.msum = 0.0;
    g.neighbours = 0u;
    let counts = for_each_neighbour(i, g.a, &g);
    if FORCES {
        var forces = load_interaction(interactions[i]);
        forces.acceleration = g.acc;
        interactions[i] = store_interaction(forces);
        return;
    }
    var out: Interaction;
    out.acceleration = vec3<f32>(0.0);
    out.density_rate = g.drho;
    out.centre_offset = vec3<f32>(0.0);
    if g.msum > 0.0 {
        out.centre_offset = -g.chi / g.msum;
    }
    out.neighbour_mass = g.msum / g.a.mass;
    out.neighbours = g.neighbours;
    out.candidates = counts.x;
    out.slots = counts.y;
    interactions[i] = store_interaction(out);
}
