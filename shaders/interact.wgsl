// Pass 3, interact (paper section 5.3 step 3; CPU twin: src/reference/interact.rs; driver:
// src/sim/interact.rs), as two gathers: `density` (Eq 4, Eq 8, the delta sum) from x, v; then,
// after the density update, `forces` (Eq 2 with Eq 5 and Monaghan's Pi_ab). Walls are mirrors:
// the images of nearby particles (reflected position, reversed normal velocity) are neighbours
// too. Neighbours come from the cell grid (grid.wgsl): the 27 cells around each (mirrored) point.

@group(0) @binding(0) var<uniform> params: SphParams;
@group(0) @binding(1) var<storage, read> state: array<u32>;
@group(0) @binding(2) var<storage, read> particles: array<Particle>;
@group(0) @binding(3) var<storage, read> cell_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> cell_sorted: array<u32>;
@group(0) @binding(5) var<storage, read_write> interactions: array<Interaction>;
@group(0) @binding(6) var<storage, read> pressure_terms: array<f32>;

// Wall mirror number `k` in 0..27 (base-3 digits x, y, z: none / low wall / high wall), in the
// CPU twin's order (identity first, then axis by axis). Returns false when a digit names a wall
// farther than `reach` from x.
fn mirror(k: u32, x: vec3<f32>, reach: f32, sign: ptr<function, vec3<f32>>, offset: ptr<function, vec3<f32>>) -> bool {
    var s = vec3<f32>(1.0);
    var o = vec3<f32>(0.0);
    var digits = k;
    for (var axis = 0u; axis < 3u; axis++) {
        let d = digits % 3u;
        digits = digits / 3u;
        if d != 0u {
            var wall = params.domain_min[axis];
            if d == 2u {
                wall = params.domain_max[axis];
            }
            if abs(x[axis] - wall) >= reach {
                return false;
            }
            s[axis] = -1.0;
            o[axis] = 2.0 * wall;
        }
    }
    *sign = s;
    *offset = o;
    return true;
}

fn cell_start(k: u32) -> u32 {
    if k >= state[STATE_CELLS] {
        return state[STATE_LIVE];
    }
    return cell_offsets[k];
}

// The pair factor of Eq 2 and Eq 4 (interact::dynamics_correction).
fn dynamics_correction(ha: f32, hb: f32, r: f32) -> f32 {
    if (params.mass_correction & MASS_CORRECTION_DYNAMICS) != 0u {
        return mass_correction(ha, hb, r);
    }
    return 1.0;
}

// The weight of a neighbour in Eq 8 and the delta sum (interact::neighbourhood_correction).
fn neighbourhood_correction(ha: f32, hb: f32, r: f32) -> f32 {
    if (params.mass_correction & MASS_CORRECTION_NEIGHBOURHOOD) != 0u {
        return neighbourhood_mass_correction(ha, hb, r);
    }
    return 1.0;
}

// Specialised per pipeline: false = the density gather, true = the force gather. Both gathers
// share the neighbour loop below; the other branch is compiled away.
override FORCES: bool = false;

@compute @workgroup_size(256)
fn gather(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_workgroup(wg, nwg) * 256u + lid;
    if i >= state[STATE_LIVE] {
        return;
    }
    let a = particles[i];
    let cell = bitcast<f32>(state[STATE_CELL]);
    let dims = vec3<i32>(i32(state[STATE_DIMS]), i32(state[STATE_DIMS + 1u]), i32(state[STATE_DIMS + 2u]));
    let support_a2 = (SUPPORT * a.h) * (SUPPORT * a.h);
    var pa = 0.0;
    if FORCES {
        pa = pressure_terms[i];
    }
    var acc = vec3<f32>(0.0);
    var drho = 0.0;
    var chi = vec3<f32>(0.0);
    var msum = 0.0;
    var neighbours = 0u;
    var candidates = 0u;
    for (var mi = 0u; mi < 27u; mi++) {
        var sign: vec3<f32>;
        var off: vec3<f32>;
        if !mirror(mi, a.position, cell, &sign, &off) {
            continue;
        }
        let q = sign * a.position + off;
        let c = vec3<i32>(floor((q - params.domain_min) / cell));
        if any(c + vec3<i32>(1) < vec3<i32>(0)) || any(c - vec3<i32>(1) > dims - vec3<i32>(1)) {
            continue;
        }
        let lo = clamp(c - vec3<i32>(1), vec3<i32>(0), dims - vec3<i32>(1));
        let hi = clamp(c + vec3<i32>(1), vec3<i32>(0), dims - vec3<i32>(1));
        for (var z = lo.z; z <= hi.z; z++) {
            for (var y = lo.y; y <= hi.y; y++) {
                let row = u32(dims.x * (y + dims.y * z));
                let start = cell_start(row + u32(lo.x));
                let end = cell_start(row + u32(hi.x) + 1u);
                for (var s = start; s < end; s++) {
                    candidates++;
                    let j = cell_sorted[s];
                    if mi == 0u && j == i {
                        continue;
                    }
                    let b = particles[j];
                    let xb = sign * b.position + off;
                    let r_vec = a.position - xb;
                    let r2 = dot(r_vec, r_vec);
                    let support = SUPPORT * max(a.h, b.h);
                    if r2 >= support * support || r2 == 0.0 {
                        continue;
                    }
                    let r = sqrt(r2);
                    let mb = b.mass * dynamics_correction(a.h, b.h, r);
                    let grad = kernel_dw_sym(r, a.h, b.h) / r; // grad W = grad * r_vec
                    let vr = dot(a.velocity - sign * b.velocity, r_vec);
                    if FORCES {
                        // Eq 2 with Eq 5 and Monaghan's Pi_ab.
                        var pi = 0.0;
                        if vr < 0.0 {
                            let h_ab = 0.5 * (a.h + b.h);
                            let mu = h_ab * vr / (r2 + 0.01 * h_ab * h_ab);
                            pi = -params.viscosity * params.speed_of_sound * mu / (0.5 * (a.density + b.density));
                        }
                        acc -= mb * (pa + pressure_terms[j] + pi) * grad * r_vec;
                    } else {
                        // Eq 4, and Eq 8 with the delta sum over p's own neighbourhood.
                        neighbours++;
                        drho += mb * grad * vr;
                        if r2 < support_a2 {
                            let mc = b.mass * neighbourhood_correction(a.h, b.h, r);
                            chi += mc * (xb - a.position);
                            msum += mc;
                        }
                    }
                }
            }
        }
    }
    if FORCES {
        interactions[i].acceleration = acc;
        return;
    }
    var out: Interaction;
    out.acceleration = vec3<f32>(0.0);
    out.density_rate = drho;
    out.centre_offset = vec3<f32>(0.0);
    if msum > 0.0 {
        out.centre_offset = -chi / msum;
    }
    out.neighbour_mass = msum / a.mass;
    out.neighbours = neighbours;
    out.candidates = candidates;
    interactions[i] = out;
}
