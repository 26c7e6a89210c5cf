// Collider geometry (CPU twin: src/collider.rs): the analytic solids' signed distances and
// outward normals, the solid's velocity at a point, and the volume boundary's kernel share
// `boundary_volume` (kernel::boundary_volume). Not yet used by a pass (issue 11, first part).

// GpuCollider: a shape in its frame (rotation, then translation) with a rigid velocity.
// kind: 0 cuboid (size = half extents), 1 sphere (size.x = radius), 2 capsule and 3 cylinder
// (size.x = radius, size.y = half height, axis y), 4 half-space (solid below y = 0).
struct GpuCollider {
    rotation: vec4<f32>,
    translation: vec3<f32>,
    kind: u32,
    size: vec3<f32>,
    friction: f32,
    linear_velocity: vec3<f32>,
    restitution: f32,
    angular_velocity: vec3<f32>,
    pad0: u32,
}

const COLLIDER_CUBOID: u32 = 0u;
const COLLIDER_SPHERE: u32 = 1u;
const COLLIDER_CAPSULE: u32 = 2u;
const COLLIDER_CYLINDER: u32 = 3u;
const COLLIDER_HALF_SPACE: u32 = 4u;

// Rotates v by the unit quaternion q (xyz, w).
fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

// ColliderShape::distance: (signed distance, outward normal) of p in the shape's frame.
fn shape_distance(kind: u32, size: vec3<f32>, p: vec3<f32>) -> vec4<f32> {
    switch kind {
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
    let dn = shape_distance(c.kind, c.size, quat_rotate(inv_q, x - c.translation));
    return vec4<f32>(dn.x, quat_rotate(c.rotation, dn.yzw));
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
