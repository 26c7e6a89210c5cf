// The boundary seam (CPU twin: src/boundary.rs): how the passes meet solids. The gathers take
// mirror images through `boundary_mirror`, the update resolves contacts with `boundary_resolve`,
// the split keeps children inside with `boundary_contain`, the merge rule measures clearance with
// `boundary_box_distance`. The solid here is the domain box: each wall a mirror (free-slip
// ghost particles), contacts put back a small margin inside with the outward velocity reversed
// (restitution) and the tangential damped (friction). The colliders sit beside it in the same seam
// (collider.wgsl): data for the passes, not an edit to them.

struct Boundary {
    // The walls.
    lo: vec3<f32>,
    restitution: f32,
    hi: vec3<f32>,
    friction: f32,
    // The box particles are kept in (FluidDomain::interior: the walls less WALL_MARGIN).
    interior_lo: vec3<f32>,
    interior_hi: vec3<f32>,
}

// BoxBoundary::new.
fn domain_boundary(params: SphParams) -> Boundary {
    let e = params.domain_max - params.domain_min;
    let margin = vec3<f32>(WALL_MARGIN * max(max(e.x, e.y), e.z));
    return Boundary(params.domain_min, params.wall_restitution, params.domain_max, params.wall_friction,
                    params.domain_min + margin, params.domain_max - margin);
}

// Mirror images a particle may have: base-3 digits x, y, z (none / low wall / high wall).
const BOUNDARY_MIRRORS: u32 = 27u;

// BoxBoundary::mirrors: mirror number `k` as `x -> sign * x + offset`, in the CPU twin's order
// (identity first, then axis by axis). False when a digit names a wall `reach` or farther from x.
fn boundary_mirror(bd: Boundary, k: u32, x: vec3<f32>, reach: f32, sign: ptr<function, vec3<f32>>, offset: ptr<function, vec3<f32>>) -> bool {
    var digits = k;
    for (var axis = 0u; axis < 3u; axis++) {
        let d = digits % 3u;
        digits = digits / 3u;
        if d != 0u && abs(x[axis] - select(bd.lo[axis], bd.hi[axis], d == 2u)) >= reach {
            return false;
        }
    }
    boundary_reflection(bd, k, sign, offset);
    return true;
}

// Mirror k's reflection alone, `x -> sign * x + offset` (boundary_mirror without the reach
// test): for a mirror known to be within reach, one of boundary_mirror_mask's or a listed pair's.
fn boundary_reflection(bd: Boundary, k: u32, sign: ptr<function, vec3<f32>>, offset: ptr<function, vec3<f32>>) {
    var s = vec3<f32>(1.0);
    var o = vec3<f32>(0.0);
    var digits = k;
    for (var axis = 0u; axis < 3u; axis++) {
        let d = digits % 3u;
        digits = digits / 3u;
        if d != 0u {
            s[axis] = -1.0;
            o[axis] = 2.0 * select(bd.lo[axis], bd.hi[axis], d == 2u);
        }
    }
    *sign = s;
    *offset = o;
}

// The mirrors k for which boundary_mirror(bd, k, x, reach) is true, as bit k (so the gathers
// step from one to the next with firstTrailingBit instead of trying all 27). Per axis the digits
// allowed (bit 0: none, always; bit 1: the low wall within reach; bit 2: the high one), then the
// product set: spreading one axis' bits by 3 (y) or 9 (z) places and multiplying, with no carry
// since each factor's bits fall in disjoint places.
fn boundary_mirror_mask(bd: Boundary, x: vec3<f32>, reach: f32) -> u32 {
    let near_lo = abs(x - bd.lo) < vec3<f32>(reach);
    let near_hi = abs(x - bd.hi) < vec3<f32>(reach);
    let digits = vec3<u32>(1u) | select(vec3<u32>(0u), vec3<u32>(2u), near_lo) | select(vec3<u32>(0u), vec3<u32>(4u), near_hi);
    let y = (digits.y & 1u) | ((digits.y & 2u) << 2u) | ((digits.y & 4u) << 4u);
    let z = (digits.z & 1u) | ((digits.z & 2u) << 8u) | ((digits.z & 4u) << 16u);
    return digits.x * y * z;
}

// BoxBoundary::resolve: a particle that left the interior is put back on it; moving outward, its
// normal velocity is reversed and scaled by the restitution, its tangential damped by the friction.
fn boundary_resolve(bd: Boundary, x: ptr<function, vec3<f32>>, v: ptr<function, vec3<f32>>) {
    var xs = *x;
    var vs = *v;
    for (var axis = 0u; axis < 3u; axis++) {
        var outward = false;
        if xs[axis] < bd.interior_lo[axis] {
            xs[axis] = bd.interior_lo[axis];
            outward = vs[axis] < 0.0;
        } else if xs[axis] > bd.interior_hi[axis] {
            xs[axis] = bd.interior_hi[axis];
            outward = vs[axis] > 0.0;
        }
        if outward {
            vs[axis] = -bd.restitution * vs[axis];
            vs[(axis + 1u) % 3u] *= 1.0 - bd.friction;
            vs[(axis + 2u) % 3u] *= 1.0 - bd.friction;
        }
    }
    *x = xs;
    *v = vs;
}

// BoxBoundary::contain: a new particle (a split child) placed inside.
fn boundary_contain(bd: Boundary, x: vec3<f32>) -> vec3<f32> {
    return clamp(x, bd.interior_lo, bd.interior_hi);
}

// boundary::box_distance: distance from x to the nearest wall of the box [lo, hi].
fn boundary_box_distance(lo: vec3<f32>, hi: vec3<f32>, x: vec3<f32>) -> f32 {
    let a = x - lo;
    let b = hi - x;
    return min(min(min(a.x, a.y), a.z), min(min(b.x, b.y), b.z));
}
