// Collider geometry (CPU twin: src/collider.rs): the analytic solids' signed distances and
// outward normals, the solid's velocity at a point, and the volume boundary's kernel share
// `boundary_volume` (kernel::boundary_volume), the contact `collider_resolve` and the split's
// `collider_contain`. The passes that meet colliders (dfsph.wgsl, dfsph_control.wgsl, split.wgsl)
// bind a `ColliderSet` named `colliders` and loop over its `count` items with these functions (a
// mesh's grid is read from `colliders.sdf`, so only those passes include this file:
// `sim::shader::with_colliders`).

// GpuCollider: a shape in its frame (rotation, then translation) with a rigid velocity.
// kind: 0 cuboid (size = half extents), 1 sphere (size.x = radius), 2 capsule and 3 cylinder
// (size.x = radius, size.y = half height, axis y), 4 half-space (solid below y = 0), 5 mesh
// (size.x = bounding radius; its grid at word sdf_offset of colliders.sdf).
struct GpuCollider {
    rotation: vec4<f32>,
    translation: vec3<f32>,
    kind: u32,
    size: vec3<f32>,
    friction: f32,
    linear_velocity: vec3<f32>,
    restitution: f32,
    angular_velocity: vec3<f32>,
    sdf_offset: u32,
}

// The colliders of a step (src/sim/colliders.rs `GpuColliders`): a 48-byte header, the items, then
// the meshes' distance grids (ColliderMesh::gpu_words: per mesh an 8-word header, origin, cell,
// node counts as u32 bits, a pad; then the values, x fastest).
struct ColliderSet {
    count: u32,
    // 1: the force sums run on over steps until the host clears them; 0: cleared by each step.
    accumulate: u32,
    // 1: the items are poses at a known simulated time, moved on along their velocities by the
    // simulated time since (collider_posed); 0: the items as they are.
    extrapolate: u32,
    pad1: u32,
    // The step state's time words (STATE_TIME, STATE_TIME_C) at the start of the first step after
    // the host posed or anchored the colliders (copied on the GPU: GpuColliders::encode_anchor):
    // the time of the poses in neither mask (PoseExtrapolation::FromFirstStep).
    anchor_time: f32,
    anchor_time_c: f32,
    // The simulated time the poses in `clocked` are at, as a pair with the time words' meaning
    // (time = pose_time - pose_time_c), written by the host.
    pose_time: f32,
    pose_time_c: f32,
    // Bit c (of x for c < 32, of y above): collider c's pose is at pose_time (FromTime).
    clocked: vec2<u32>,
    // Bit c: collider c is held at its pose (Held).
    held: vec2<u32>,
    items: array<GpuCollider, MAX_COLLIDERS>,
    sdf: array<f32>,
}

const COLLIDER_CUBOID: u32 = 0u;
const COLLIDER_SPHERE: u32 = 1u;
const COLLIDER_CAPSULE: u32 = 2u;
const COLLIDER_CYLINDER: u32 = 3u;
const COLLIDER_HALF_SPACE: u32 = 4u;
const COLLIDER_MESH: u32 = 5u;

// SdfGrid::sample: (signed distance, outward normal) of p in the frame of the mesh whose grid
// begins at word `offset` of colliders.sdf; trilinear inside the grid, the normal the gradient of
// that field; beyond it the distance at the nearest point of the grid's box plus the gap.
fn mesh_distance(offset: u32, p: vec3<f32>) -> vec4<f32> {
    let origin = vec3<f32>(colliders.sdf[offset], colliders.sdf[offset + 1u], colliders.sdf[offset + 2u]);
    let cell = colliders.sdf[offset + 3u];
    let dims = vec3<u32>(bitcast<u32>(colliders.sdf[offset + 4u]), bitcast<u32>(colliders.sdf[offset + 5u]), bitcast<u32>(colliders.sdf[offset + 6u]));
    let far = origin + vec3<f32>(dims - vec3<u32>(1u)) * cell;
    let q = clamp(p, origin, far);
    let local = (q - origin) / cell;
    let base = min(vec3<u32>(floor(local)), dims - vec3<u32>(2u));
    let t = local - vec3<f32>(base);
    let first = offset + MESH_HEADER_WORDS + base.x + dims.x * (base.y + dims.y * base.z);
    let sy = dims.x;
    let sz = dims.x * dims.y;
    let c000 = colliders.sdf[first];
    let c100 = colliders.sdf[first + 1u];
    let c010 = colliders.sdf[first + sy];
    let c110 = colliders.sdf[first + sy + 1u];
    let c001 = colliders.sdf[first + sz];
    let c101 = colliders.sdf[first + sz + 1u];
    let c011 = colliders.sdf[first + sz + sy];
    let c111 = colliders.sdf[first + sz + sy + 1u];
    let x00 = c000 + (c100 - c000) * t.x;
    let x10 = c010 + (c110 - c010) * t.x;
    let x01 = c001 + (c101 - c001) * t.x;
    let x11 = c011 + (c111 - c011) * t.x;
    let y0 = x00 + (x10 - x00) * t.y;
    let y1 = x01 + (x11 - x01) * t.y;
    let d = y0 + (y1 - y0) * t.z;
    let ex0 = (c100 - c000) + ((c110 - c010) - (c100 - c000)) * t.y;
    let ex1 = (c101 - c001) + ((c111 - c011) - (c101 - c001)) * t.y;
    let gx = ex0 + (ex1 - ex0) * t.z;
    let gy = (x10 - x00) + ((x11 - x01) - (x10 - x00)) * t.z;
    let gz = y1 - y0;
    let gradient = vec3<f32>(gx, gy, gz) / cell;
    let outside = p - q;
    let gap = length(outside);
    if gap > 0.0 {
        return vec4<f32>(d + gap, outside / gap);
    }
    let len = length(gradient);
    return vec4<f32>(d, select(vec3<f32>(0.0, 1.0, 0.0), gradient * (1.0 / len), len > 0.0));
}

// Rotates v by the unit quaternion q (xyz, w).
fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

// ColliderShape::distance: (signed distance, outward normal) of p in the shape's frame (a mesh's
// grid at word `sdf_offset`).
fn shape_distance(kind: u32, size: vec3<f32>, sdf_offset: u32, p: vec3<f32>) -> vec4<f32> {
    switch kind {
        case 5u: {
            return mesh_distance(sdf_offset, p);
        }
        case 1u: {
            let r = length(p);
            return vec4<f32>(r - size.x, select(vec3<f32>(0.0, 1.0, 0.0), p / r, r > 0.0));
        }
        case 2u: {
            let q = p - vec3<f32>(0.0, clamp(p.y, -size.y, size.y), 0.0);
            let r = length(q);
            return vec4<f32>(r - size.x, select(vec3<f32>(1.0, 0.0, 0.0), q / r, r > 0.0));
        }
        case 0u: {
            let q = abs(p) - size;
            let outside = max(q, vec3<f32>(0.0));
            let len = length(outside);
            if len > 0.0 {
                return vec4<f32>(len, outside * sign(p) / len);
            }
            var axis = 2u;
            if q.x >= q.y && q.x >= q.z {
                axis = 0u;
            } else if q.y >= q.z {
                axis = 1u;
            }
            var n = vec3<f32>(0.0);
            n[axis] = select(1.0, -1.0, p[axis] < 0.0);
            return vec4<f32>(q[axis], n);
        }
        case 3u: {
            let rho = sqrt(p.x * p.x + p.z * p.z);
            let radial = select(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(p.x / rho, 0.0, p.z / rho), rho > 0.0);
            let cap = vec3<f32>(0.0, select(1.0, -1.0, p.y < 0.0), 0.0);
            let qr = rho - size.x;
            let qy = abs(p.y) - size.y;
            if qr > 0.0 && qy > 0.0 {
                let len = sqrt(qr * qr + qy * qy);
                return vec4<f32>(len, (radial * qr + cap * qy) / len);
            } else if qr > qy {
                return vec4<f32>(qr, radial);
            }
            return vec4<f32>(qy, cap);
        }
        default: {
            return vec4<f32>(p.y, vec3<f32>(0.0, 1.0, 0.0));
        }
    }
}

// PosedCollider::distance: (signed distance, outward normal) of the world point x.
fn collider_distance(c: GpuCollider, x: vec3<f32>) -> vec4<f32> {
    let inv_q = vec4<f32>(-c.rotation.xyz, c.rotation.w);
    let dn = shape_distance(c.kind, c.size, c.sdf_offset, quat_rotate(inv_q, x - c.translation));
    return vec4<f32>(dn.x, quat_rotate(c.rotation, dn.yzw));
}

// Collider c's age (s): the simulated time since the time its pose is at, for the step-state
// time words `now` (STATE_TIME, STATE_TIME_C: the time is now.x - now.y, a Kahan sum whose
// difference with a nearby time keeps the step's resolution); 0 when not extrapolating or held.
fn collider_age(c: u32, now: vec2<f32>) -> f32 {
    if colliders.extrapolate == 0u {
        return 0.0;
    }
    let bit = 1u << (c & 31u);
    if (select(colliders.held.x, colliders.held.y, c >= 32u) & bit) != 0u {
        return 0.0;
    }
    if (select(colliders.clocked.x, colliders.clocked.y, c >= 32u) & bit) != 0u {
        return (now.x - colliders.pose_time) - (now.y - colliders.pose_time_c);
    }
    return (now.x - colliders.anchor_time) - (now.y - colliders.anchor_time_c);
}

// PosedCollider::advanced: the collider moved on along its velocities for `age` s (the
// translation by v age, the rotation by |omega| age about omega's world axis, after its own); as
// it is for age <= 0 (or NaN).
fn collider_advanced(collider: GpuCollider, age: f32) -> GpuCollider {
    var item = collider;
    if !(age > 0.0) {
        return item;
    }
    item.translation = item.translation + item.linear_velocity * age;
    let w = length(item.angular_velocity);
    if w > 0.0 {
        let half = 0.5 * w * age;
        let turn = vec4<f32>(item.angular_velocity * (sin(half) / w), cos(half));
        let q = item.rotation;
        // The Hamilton product turn * q.
        let product = vec4<f32>(turn.w * q.xyz + q.w * turn.xyz + cross(turn.xyz, q.xyz), turn.w * q.w - dot(turn.xyz, q.xyz));
        item.rotation = normalize(product);
    }
    return item;
}

// Collider c as the passes of a step meet it: advanced by its age at the step-state time words
// `now` (the step's start).
fn collider_posed(c: u32, now: vec2<f32>) -> GpuCollider {
    return collider_advanced(colliders.items[c], collider_age(c, now));
}

// PosedCollider::surface_speed: |v| + |omega| R, R the shape's bounding radius (0: half-space).
fn collider_surface_speed(c: GpuCollider) -> f32 {
    var radius = 0.0;
    switch c.kind {
        case 0u: { radius = length(c.size); }
        case 1u: { radius = c.size.x; }
        case 2u: { radius = c.size.x + c.size.y; }
        case 3u: { radius = sqrt(c.size.x * c.size.x + c.size.y * c.size.y); }
        case 5u: { radius = c.size.x; }
        default: {}
    }
    return length(c.linear_velocity) + length(c.angular_velocity) * radius;
}

// PosedCollider::velocity_at.
fn collider_velocity_at(c: GpuCollider, x: vec3<f32>) -> vec3<f32> {
    return c.linear_velocity + cross(c.angular_velocity, x - c.translation);
}

// kernel::boundary_volume: (V, dV/dd) of a particle of smoothing length h at signed distance d
// from a plane (4-point Gauss-Legendre, exact for the Wendland C2 integrands).
fn boundary_volume(d: f32, h: f32) -> vec2<f32> {
    let nodes = array<f32, 4>(-0.8611363, -0.33998104, 0.33998104, 0.8611363);
    let weights = array<f32, 4>(0.34785485, 0.65214516, 0.65214516, 0.34785485);
    let a = min(abs(d) / h, SUPPORT);
    let mid = 0.5 * (SUPPORT + a);
    let span = 0.5 * (SUPPORT - a);
    var v = 0.0;
    var dv = 0.0;
    for (var k = 0u; k < 4u; k++) {
        let s = mid + span * nodes[k];
        let t = 1.0 - 0.5 * s;
        let f = 21.0 / 8.0 * t * t * t * t * (2.0 * s + 1.0) * s;
        v += weights[k] * f * (s - a);
        dv -= weights[k] * f;
    }
    v *= span;
    dv *= span / h;
    return select(vec2<f32>(v, dv), vec2<f32>(1.0 - v, dv), d < 0.0);
}

// kernel::shell_integral: the kernel's share within the radius a (4-point Gauss-Legendre, exact).
fn shell_integral(a: f32, h: f32) -> f32 {
    let nodes = array<f32, 4>(-0.8611363, -0.33998104, 0.33998104, 0.8611363);
    let weights = array<f32, 4>(0.34785485, 0.65214516, 0.65214516, 0.34785485);
    let half = 0.5 * min(a / h, SUPPORT);
    var sum = 0.0;
    for (var k = 0u; k < 4u; k++) {
        let s = half * (1.0 + nodes[k]);
        let t = 1.0 - 0.5 * s;
        sum += weights[k] * half * 21.0 / 4.0 * s * s * t * t * t * t * (2.0 * s + 1.0);
    }
    return sum;
}

// kernel::ball_share: (V, dV/dr) of the share inside a ball of `radius` whose centre is r away.
fn ball_share(r_in: f32, radius: f32, h: f32) -> vec2<f32> {
    let nodes = array<f32, 8>(-0.96028985, -0.7966665, -0.5255324, -0.18343464, 0.18343464, 0.5255324, 0.7966665, 0.96028985);
    let weights = array<f32, 8>(0.10122854, 0.22238103, 0.31370665, 0.36268378, 0.36268378, 0.31370665, 0.22238103, 0.10122854);
    let support = SUPPORT * h;
    let r = max(r_in, 1e-6 * h);
    let inner = min(abs(radius - r), support);
    let outer = min(radius + r, support);
    var v = 0.0;
    if r < radius {
        v = shell_integral(inner, h);
    }
    var dv = 0.0;
    if outer > inner {
        let mid = 0.5 * (outer + inner);
        let half = 0.5 * (outer - inner);
        for (var k = 0u; k < 8u; k++) {
            let s = mid + half * nodes[k];
            let shell = 4.0 * PI * s * s * kernel_w(s, h);
            let c = clamp(((radius - r) * (radius + r) - s * s) / (2.0 * r * s), -1.0, 1.0);
            v += weights[k] * half * shell * 0.5 * (1.0 + c);
            dv += weights[k] * half * shell * 0.5 * (-(radius * radius + (r - s) * (r + s)) / (2.0 * r * r * s));
        }
    }
    return vec2<f32>(v, dv);
}

// The share within the slab |pk| < e and its derivative along pk (PosedCollider::volume), the
// boundary BOUNDARY_OFFSET h inside the faces.
fn slab_volume(pk: f32, e_in: f32, h: f32) -> vec2<f32> {
    let e = max(e_in - COLLIDER_BOUNDARY_OFFSET * h, 0.0);
    let vp = boundary_volume(pk - e, h);
    let vm = boundary_volume(-pk - e, h);
    return vec2<f32>(vp.x + vm.x - 1.0, vp.y - vm.y);
}

// PosedCollider::volume: (V, grad V) of the solid's share of the support of a particle at x.
fn collider_volume(c: GpuCollider, x: vec3<f32>, h: f32) -> vec4<f32> {
    let inv_q = vec4<f32>(-c.rotation.xyz, c.rotation.w);
    let p = quat_rotate(inv_q, x - c.translation);
    var v: f32;
    var g: vec3<f32>;
    if c.kind == COLLIDER_CUBOID {
        let ax = slab_volume(p.x, c.size.x, h);
        let ay = slab_volume(p.y, c.size.y, h);
        let az = slab_volume(p.z, c.size.z, h);
        v = ax.x * ay.x * az.x;
        g = vec3<f32>(ax.y * ay.x * az.x, ax.x * ay.y * az.x, ax.x * ay.x * az.y);
    } else if c.kind == COLLIDER_CYLINDER {
        let r = sqrt(p.x * p.x + p.z * p.z);
        let radial = select(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(p.x / r, 0.0, p.z / r), r > 0.0);
        let ar = boundary_volume(r - max(c.size.x - COLLIDER_BOUNDARY_OFFSET * h, 0.0), h);
        let ay = slab_volume(p.y, c.size.y, h);
        v = ar.x * ay.x;
        g = ar.y * ay.x * radial + vec3<f32>(0.0, ar.x * ay.y, 0.0);
    } else if c.kind == COLLIDER_SPHERE {
        let r = length(p);
        let vol = ball_share(r, max(c.size.x - COLLIDER_BOUNDARY_OFFSET * h, 0.0), h);
        v = vol.x;
        g = vol.y * select(vec3<f32>(0.0, 1.0, 0.0), p / r, r > 0.0);
    } else {
        // A capsule's offset stops at its axis; a half-space's and a mesh's have no limit (the
        // plane through the nearest surface point).
        var o = COLLIDER_BOUNDARY_OFFSET * h;
        if c.kind == COLLIDER_CAPSULE {
            o = min(o, c.size.x);
        }
        let dn = shape_distance(c.kind, c.size, c.sdf_offset, p);
        let vol = boundary_volume(dn.x + o, h);
        v = vol.x;
        g = vol.y * dn.yzw;
    }
    return vec4<f32>(v, quat_rotate(c.rotation, g));
}

// PosedCollider::support_moments: (volume, first moment) of the solid within the ball of
// `radius` about x, the solid taken as the half-space beyond the nearest surface point.
fn collider_support_moments(c: GpuCollider, x: vec3<f32>, radius: f32) -> vec4<f32> {
    let dn = collider_distance(c, x);
    if dn.x >= radius {
        return vec4<f32>(0.0);
    }
    let t = max(dn.x, -radius);
    let volume = PI * (radius - t) * (radius - t) * (2.0 * radius + t) / 3.0;
    let moment = -(PI * 0.25 * (radius * radius - t * t) * (radius * radius - t * t)) * dn.yzw;
    return vec4<f32>(volume, moment);
}

// PosedCollider::contain: x moved along the normal to `margin` outside the solid.
fn collider_contain(c: GpuCollider, x: vec3<f32>, margin: f32) -> vec3<f32> {
    let dn = collider_distance(c, x);
    if dn.x < margin {
        return collider_push_out(c, x + (margin - dn.x) * dn.yzw, dn.yzw, margin).x;
    }
    return x;
}

// A point pushed out of a collider and the normal of the last push.
struct PushOut {
    x: vec3<f32>,
    n: vec3<f32>,
}

// PosedCollider::push_out: after the first push (to x, along n), a mesh collider pushes again, up
// to COLLIDER_MESH_PUSHES times in all, while x is still closer than `margin` (its grid distance
// is not exact deep inside).
fn collider_push_out(c: GpuCollider, x_in: vec3<f32>, n_in: vec3<f32>, margin: f32) -> PushOut {
    var out = PushOut(x_in, n_in);
    if c.kind == COLLIDER_MESH {
        for (var k = 1u; k < COLLIDER_MESH_PUSHES; k++) {
            let dn = collider_distance(c, out.x);
            if dn.x >= margin {
                break;
            }
            out = PushOut(out.x + (margin - dn.x) * dn.yzw, dn.yzw);
        }
    }
    return out;
}

// PosedCollider::resolve: a particle closer than `margin` is put at `margin` outside; moving into
// the solid relative to its motion, the normal relative velocity is reversed and scaled by the
// restitution, the tangential damped by the friction.
fn collider_resolve(c: GpuCollider, x: ptr<function, vec3<f32>>, v: ptr<function, vec3<f32>>, margin: f32) {
    let dn = collider_distance(c, *x);
    if dn.x >= margin {
        return;
    }
    let pushed = collider_push_out(c, *x + (margin - dn.x) * dn.yzw, dn.yzw, margin);
    *x = pushed.x;
    let n = pushed.n;
    let solid = collider_velocity_at(c, *x);
    let relative = *v - solid;
    let vn = dot(relative, n);
    if vn < 0.0 {
        let tangential = relative - vn * n;
        *v = solid + tangential * (1.0 - c.friction) - c.restitution * vn * n;
    }
}
