// The neighbour iteration shared by every gather (CPU twin: reference::interact::for_each_neighbour
// over reference::neighbors::NeighbourGrid; geometry: src/neighbours.rs). Prepended to a pass by
// sim::shader::with_neighbours; the pass declares `params` (SphParams), `state` (array<u32>) and `particles` (array<ParticleRecord>),
// and provides the visitor:
//
//     struct NeighbourAcc { ... }                                  // what the gather sums
//     fn visit_neighbour(acc: ptr<function, NeighbourAcc>, nb: Neighbour) { ... }
//
//     var acc: NeighbourAcc;
//     let counts = for_each_neighbour(i, a, &acc);                 // (candidates, slots)
//
// `for_each_neighbour` calls the visitor for every real particle and wall mirror image b with
// 0 < |x_a - x_b| < 2 max(h_a, h_b), in the order (level, mirror, z, y, x, index), the CPU
// twin's. Plain nested loops: lavapipe (and any SIMD GPU) keeps their counters in registers.

@group(0) @binding(3) var<storage, read> cell_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> cell_sorted: array<u32>;
@group(0) @binding(7) var<storage, read> neighbour_levels: array<NeighbourLevel>;
// Position and h of the particle in each slot of `cell_sorted` (grid.wgsl's sort_cells writes
// them), read in slot order: most slots fail the level, cell or distance test and need no more.
@group(0) @binding(11) var<storage, read> cell_probes: array<vec4<f32>>;

// Every gather's pair factors, from the pass's `params`. The pair factor of Eq 2 and Eq 4 (interact::dynamics_correction).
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

struct Neighbour {
    j: u32,
    b: Particle,
    // Position and velocity of b or of its mirror image.
    xb: vec3<f32>,
    vb: vec3<f32>,
    r_vec: vec3<f32>,
    r2: f32,
    // The mirror's reflection (+-1 per axis; all +1 for b itself): vb = sign * v_b.
    sign: vec3<f32>,
    // The mirror's number for boundary_mirror (0: b itself).
    mirror: u32,
}

// The range of h of a level, [lo, hi): for every finite h >= 0, NeighbourLevels::level_of(h) ==
// level exactly when lo <= h < hi (the thresholds increase; the first level starts at 0, the
// last ends at the largest finite f32).
fn level_h_range(level: u32) -> vec2<f32> {
    var range = vec2<f32>(0.0, 3.4e38);
    if level > 0u {
        range.x = neighbour_levels[level].threshold;
    }
    if level + 1u < NEIGHBOUR_LEVELS {
        range.y = neighbour_levels[level + 1u].threshold;
    }
    return range;
}

// SphereRows::slab2.
fn slab2(p: f32, k: i32) -> f32 {
    let d = max(max(f32(k) - p, p - f32(k + 1)), 0.0);
    return d * d;
}

fn bucket_end(b: u32, table: u32, live: u32) -> u32 {
    if b + 1u < table {
        return cell_offsets[b + 1u];
    }
    return live;
}

// Visits the neighbours of particle i (= a); returns (candidates, slots read).
fn for_each_neighbour(i: u32, a: Particle, acc: ptr<function, NeighbourAcc>) -> vec2<u32> {
    let table = state[STATE_CELLS];
    let live = state[STATE_LIVE];
    var candidates = 0u;
    var slots = 0u;
    let bd = domain_boundary(params);
    for (var level = 0u; level < NEIGHBOUR_LEVELS; level++) {
        let lv = neighbour_levels[level];
        if lv.h_hi <= 0.0 {
            continue;
        }
        let h_range = level_h_range(level);
        let radius = SUPPORT * max(a.h, lv.h_hi);
        let inv = 1.0 / lv.cell;
        let rc = radius * NEIGHBOUR_CELL_SLACK * inv;
        let rc2 = rc * rc;
        let dims = vec3<i32>(lv.dims);
        // The mirrors within reach, in increasing order (firstTrailingBit), not all 27 tried.
        var mirrors = boundary_mirror_mask(bd, a.position, radius);
        loop {
            if mirrors == 0u {
                break;
            }
            let mi = firstTrailingBit(mirrors);
            mirrors &= mirrors - 1u;
            var sign: vec3<f32>;
            var off: vec3<f32>;
            // In the mask, so within reach.
            boundary_reflection(bd, mi, &sign, &off);
            // SphereRows::new: the centre in cells (of y and z) and the box of rows (x: narrow cells).
            let p = (sign * a.position + off - params.domain_min) * inv;
            let xs = neighbour_x_scale();
            let lo = max(vec3<i32>(floor((p - vec3<f32>(rc)) * xs)), vec3<i32>(0));
            let hi = min(vec3<i32>(floor((p + vec3<f32>(rc)) * xs)), dims - vec3<i32>(1));
            for (var z = lo.z; z <= hi.z; z++) {
                let dz2 = slab2(p.z, z);
                for (var y = lo.y; y <= hi.y; y++) {
                    // SphereRows::span.
                    let d2 = slab2(p.y, y) + dz2;
                    if d2 >= rc2 {
                        continue;
                    }
                    let w = sqrt(rc2 - d2);
                    let x0 = max(i32(floor((p.x - w) * xs.x)), lo.x);
                    let x1 = min(i32(floor((p.x + w) * xs.x)), dims.x - 1);
                    if x0 > x1 {
                        continue;
                    }
                    var first = neighbour_bucket(level, vec3<u32>(u32(x0), u32(y), u32(z)), table);
                    var last = (first + u32(x1 - x0)) & (table - 1u);
                    // A row of at least as many cells as the table has buckets: every bucket
                    // once, from the first (the CPU twin's order).
                    if u32(x1 - x0) >= table - 1u {
                        first = 0u;
                        last = table - 1u;
                    }
                    var s = cell_offsets[first];
                    var end = bucket_end(last, table, live);
                    var wrap_end = 0u;
                    var wrapped = first > last;
                    if wrapped {
                        wrap_end = end;
                        end = live;
                    }
                    loop {
                        if s >= end {
                            if wrapped {
                                wrapped = false;
                                s = 0u;
                                end = wrap_end;
                                continue;
                            }
                            break;
                        }
                        // Position and h only, in slot order: most slots fail a test below.
                        let probe = cell_probes[s];
                        let slot = s;
                        s++;
                        slots++;
                        // Particles of other cells that share the bucket are not candidates.
                        if probe.w < h_range.x || probe.w >= h_range.y {
                            continue;
                        }
                        let c = vec3<i32>(neighbour_cell(probe.xyz, params.domain_min, lv));
                        if c.y != y || c.z != z || c.x < x0 || c.x > x1 {
                            continue;
                        }
                        candidates++;
                        let j = cell_sorted[slot];
                        if mi == 0u && j == i {
                            continue;
                        }
                        let xb = sign * probe.xyz + off;
                        let r_vec = a.position - xb;
                        let r2 = dot(r_vec, r_vec);
                        let support = SUPPORT * max(a.h, probe.w);
                        if r2 >= support * support || r2 == 0.0 {
                            continue;
                        }
                        // The whole record for a neighbour (its position and h are the probe's).
                        let b = load_particle(particles[j]);
                        visit_neighbour(acc, Neighbour(j, b, xb, sign * b.velocity, r_vec, r2, sign, mi));
                    }
                }
            }
        }
    }
    return vec2<u32>(candidates, slots);
}
