// The neighbour iteration shared by every gather (CPU twin: reference::interact::for_each_neighbour
// over reference::neighbors::NeighbourGrid; geometry: src/neighbours.rs). Prepended to a pass by
// sim::shader::with_neighbours; the pass declares `params` (SphParams), `state` (array<u32>) and
// `particles` (array<Particle>); the bindings below are the grid's.
//
//     var it = neighbours_begin(i, a);
//     var nb: Neighbour;
//     while neighbours_next(&it, &nb) { ... nb.j, nb.b, nb.xb, nb.vb, nb.r_vec, nb.r2 ... }
//
// Visits every real particle and wall mirror image b with 0 < |x_a - x_b| < 2 max(h_a, h_b), in
// the order (level, mirror, z, y, x, index), the CPU twin's. `it.candidates` counts the particles
// of the visited cells, `it.slots` the table slots read.

@group(0) @binding(3) var<storage, read> cell_offsets: array<u32>;
@group(0) @binding(4) var<storage, read> cell_sorted: array<u32>;
@group(0) @binding(7) var<storage, read> neighbour_levels: array<NeighbourLevel>;

struct Neighbour {
    j: u32,
    b: Particle,
    // Position and velocity of b or of its mirror image.
    xb: vec3<f32>,
    vb: vec3<f32>,
    r_vec: vec3<f32>,
    r2: f32,
}

struct NeighbourIter {
    i: u32,
    xa: vec3<f32>,
    ha: f32,
    // Level being visited and the next mirror to try in it (27 = none left).
    level: u32,
    next_mirror: u32,
    mirror: u32,
    radius: f32,
    sign: vec3<f32>,
    offset: vec3<f32>,
    // Rows of the current (level, mirror): centre and radius^2 in cells, the row box, the next row.
    p: vec3<f32>,
    r2: f32,
    lo: vec3<i32>,
    hi: vec3<i32>,
    y: i32,
    z: i32,
    rows: bool,
    // The current row's cells and its slots (a second range when the row wraps the table).
    row_y: i32,
    row_z: i32,
    x0: i32,
    x1: i32,
    slot: u32,
    end: u32,
    wrap_end: u32,
    wrapped: bool,
    candidates: u32,
    slots: u32,
}

// Wall mirror number `k` in 0..27 (base-3 digits x, y, z: none / low wall / high wall), in the
// CPU twin's order (identity first, then axis by axis). Returns false when a digit names a wall
// `reach` or farther from x.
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

fn neighbours_begin(i: u32, a: Particle) -> NeighbourIter {
    var it: NeighbourIter;
    it.i = i;
    it.xa = a.position;
    it.ha = a.h;
    it.level = 0u;
    it.next_mirror = 0u;
    it.rows = false;
    it.slot = 0u;
    it.end = 0u;
    it.wrapped = false;
    it.candidates = 0u;
    it.slots = 0u;
    return it;
}

// NeighbourLevels::level_of, from the levels of this build.
fn neighbour_level_of(h: f32) -> u32 {
    var l = 0u;
    while l + 1u < NEIGHBOUR_LEVELS && h >= neighbour_levels[l + 1u].threshold {
        l++;
    }
    return l;
}

// The next (level, mirror) with a sphere to sweep (SphereRows::new); false when none is left.
fn neighbours_next_sphere(it: ptr<function, NeighbourIter>) -> bool {
    loop {
        if (*it).level >= NEIGHBOUR_LEVELS {
            return false;
        }
        let lv = neighbour_levels[(*it).level];
        if lv.h_hi > 0.0 && (*it).next_mirror < 27u {
            let k = (*it).next_mirror;
            (*it).next_mirror = k + 1u;
            (*it).radius = SUPPORT * max((*it).ha, lv.h_hi);
            var sign: vec3<f32>;
            var off: vec3<f32>;
            if !mirror(k, (*it).xa, (*it).radius, &sign, &off) {
                continue;
            }
            (*it).mirror = k;
            (*it).sign = sign;
            (*it).offset = off;
            let inv = 1.0 / lv.cell;
            let p = (sign * (*it).xa + off - params.domain_min) * inv;
            let r = (*it).radius * NEIGHBOUR_CELL_SLACK * inv;
            let dims = vec3<i32>(lv.dims);
            (*it).p = p;
            (*it).r2 = r * r;
            (*it).lo = max(vec3<i32>(floor(p - vec3<f32>(r))), vec3<i32>(0));
            (*it).hi = min(vec3<i32>(floor(p + vec3<f32>(r))), dims - vec3<i32>(1));
            (*it).y = (*it).lo.y;
            (*it).z = (*it).lo.z;
            (*it).rows = true;
            return true;
        }
        (*it).level += 1u;
        (*it).next_mirror = 0u;
    }
    return false;
}

// SphereRows::slab2.
fn slab2(p: f32, k: i32) -> f32 {
    let d = max(max(f32(k) - p, p - f32(k + 1)), 0.0);
    return d * d;
}

fn bucket_end(b: u32, table: u32) -> u32 {
    if b + 1u < table {
        return cell_offsets[b + 1u];
    }
    return state[STATE_LIVE];
}

// The next row with cells inside the sphere (SphereRows::span): sets its slot range.
fn neighbours_next_row(it: ptr<function, NeighbourIter>) -> bool {
    let table = state[STATE_CELLS];
    loop {
        if (*it).rows {
            while (*it).z <= (*it).hi.z {
                let z = (*it).z;
                let dz2 = slab2((*it).p.z, z);
                while (*it).y <= (*it).hi.y {
                    let y = (*it).y;
                    (*it).y = y + 1;
                    let d2 = slab2((*it).p.y, y) + dz2;
                    if d2 >= (*it).r2 {
                        continue;
                    }
                    let w = sqrt((*it).r2 - d2);
                    let dims_x = i32(neighbour_levels[(*it).level].dims.x);
                    let x0 = max(i32(floor((*it).p.x - w)), (*it).lo.x);
                    let x1 = min(i32(floor((*it).p.x + w)), dims_x - 1);
                    if x0 > x1 {
                        continue;
                    }
                    (*it).row_y = y;
                    (*it).row_z = z;
                    (*it).x0 = x0;
                    (*it).x1 = x1;
                    let first = neighbour_bucket((*it).level, vec3<u32>(u32(x0), u32(y), u32(z)), table);
                    let last = (first + u32(x1 - x0)) & (table - 1u);
                    (*it).slot = cell_offsets[first];
                    if first <= last {
                        (*it).end = bucket_end(last, table);
                        (*it).wrapped = false;
                    } else {
                        (*it).end = state[STATE_LIVE];
                        (*it).wrap_end = bucket_end(last, table);
                        (*it).wrapped = true;
                    }
                    return true;
                }
                (*it).z = z + 1;
                (*it).y = (*it).lo.y;
            }
            (*it).rows = false;
        }
        if !neighbours_next_sphere(it) {
            return false;
        }
    }
    return false;
}

// The next neighbour of the iteration; false when there is none left.
fn neighbours_next(it: ptr<function, NeighbourIter>, nb: ptr<function, Neighbour>) -> bool {
    loop {
        if (*it).slot < (*it).end {
            let s = (*it).slot;
            (*it).slot = s + 1u;
            (*it).slots += 1u;
            let j = cell_sorted[s];
            let b = particles[j];
            // Particles of other cells that share the bucket (hash collisions) are not candidates.
            let level = (*it).level;
            if neighbour_level_of(b.h) != level {
                continue;
            }
            let c = vec3<i32>(neighbour_cell(b.position, params.domain_min, neighbour_levels[level]));
            if c.y != (*it).row_y || c.z != (*it).row_z || c.x < (*it).x0 || c.x > (*it).x1 {
                continue;
            }
            (*it).candidates += 1u;
            if (*it).mirror == 0u && j == (*it).i {
                continue;
            }
            let xb = (*it).sign * b.position + (*it).offset;
            let r_vec = (*it).xa - xb;
            let r2 = dot(r_vec, r_vec);
            let support = SUPPORT * max((*it).ha, b.h);
            if r2 >= support * support || r2 == 0.0 {
                continue;
            }
            (*nb).j = j;
            (*nb).b = b;
            (*nb).xb = xb;
            (*nb).vb = (*it).sign * b.velocity;
            (*nb).r_vec = r_vec;
            (*nb).r2 = r2;
            return true;
        }
        if (*it).wrapped {
            (*it).wrapped = false;
            (*it).slot = 0u;
            (*it).end = (*it).wrap_end;
            continue;
        }
        if !neighbours_next_row(it) {
            return false;
        }
    }
    return false;
}
