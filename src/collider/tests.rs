//! Tests of the collider geometry against known values, lattice integrals and its WGSL twin.

use super::*;

/// A closed triangular prism (a ramp): the triangle (-0.1, -0.05), (0.1, -0.05), (-0.1, 0.08)
/// in x-y, from z = -0.07 to 0.07; its grid at a 1 cm cell.
pub(crate) fn prism() -> ColliderMesh {
    let tri = [(-0.1, -0.05), (0.1, -0.05), (-0.1, 0.08)];
    let vertices = [-0.07f32, 0.07].iter().flat_map(|&z| tri.iter().map(move |&(x, y)| Vec3::new(x, y, z))).collect();
    // Caps (0 1 2) and (3 5 4), then each side quad as two triangles.
    let mut triangles = vec![[0, 2, 1], [3, 4, 5]];
    for (a, b) in [(0u32, 1u32), (1, 2), (2, 0)] {
        triangles.push([a, b, b + 3]);
        triangles.push([a, b + 3, a + 3]);
    }
    ColliderMesh::new(crate::sdf::TriangleMesh { vertices, triangles }, 0.01).unwrap_or_else(|e| panic!("{e}"))
}

fn shapes() -> [ColliderShape; 5] {
    [
        ColliderShape::Cuboid { half_extents: Vec3::new(0.1, 0.05, 0.2) },
        ColliderShape::Sphere { radius: 0.1 },
        ColliderShape::Capsule { radius: 0.05, half_height: 0.1 },
        ColliderShape::Cylinder { radius: 0.08, half_height: 0.05 },
        ColliderShape::HalfSpace,
    ]
}

/// A deterministic spread of points around the origin.
fn points() -> impl Iterator<Item = Vec3> {
    (0..400u32).map(|i| {
        let f = |k: u32| ((i.wrapping_mul(2_654_435_761).wrapping_add(k * 40_503) % 10_007) as f32 / 10_007.0) * 0.6 - 0.3;
        Vec3::new(f(1), f(2), f(3))
    })
}

#[test]
fn distances_match_known_points_and_their_gradient_is_the_normal() {
    let cases: [(ColliderShape, Vec3, f32); 9] = [
        (shapes()[0].clone(), Vec3::new(0.3, 0.0, 0.0), 0.2),
        (shapes()[0].clone(), Vec3::new(0.0, 0.01, 0.0), -0.04),
        (shapes()[0].clone(), Vec3::new(0.13, 0.09, 0.0), 0.05),
        (shapes()[1].clone(), Vec3::new(0.0, 0.0, -0.25), 0.15),
        (shapes()[2].clone(), Vec3::new(0.0, 0.2, 0.0), 0.05),
        (shapes()[2].clone(), Vec3::new(0.03, 0.05, 0.0), -0.02),
        (shapes()[3].clone(), Vec3::new(0.0, 0.0, 0.1), 0.02),
        (shapes()[3].clone(), Vec3::new(0.0, -0.08, 0.0), 0.03),
        (shapes()[4].clone(), Vec3::new(5.0, -0.3, 2.0), -0.3),
    ];
    for (shape, p, d) in cases {
        assert!((shape.distance(p).0 - d).abs() < 1e-6, "{shape:?} at {p}: {} instead of {d}", shape.distance(p).0);
    }
    // The normal is a unit vector and, away from edges and medial surfaces, the gradient.
    let e = 1e-4;
    for shape in shapes() {
        for p in points() {
            let (d, n) = shape.distance(p);
            assert!((n.length() - 1.0).abs() < 1e-5, "{shape:?} at {p}: |n| = {}", n.length());
            let grad = Vec3::new(
                shape.distance(p + Vec3::X * e).0 - shape.distance(p - Vec3::X * e).0,
                shape.distance(p + Vec3::Y * e).0 - shape.distance(p - Vec3::Y * e).0,
                shape.distance(p + Vec3::Z * e).0 - shape.distance(p - Vec3::Z * e).0,
            ) / (2.0 * e);
            // Where the gradient is a unit vector the function is smooth there; compare.
            if (grad.length() - 1.0).abs() < 1e-2 {
                assert!((grad - n).length() < 2e-2, "{shape:?} at {p} (d {d}): gradient {grad}, normal {n}");
            }
        }
    }
}

#[test]
fn a_posed_collider_measures_in_its_own_frame() {
    let rotation = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
    let c = PosedCollider { rotation, ..PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.3, 0.1, 0.1) }, Vec3::new(1.0, 0.0, 0.0)) };
    // Rotated a quarter turn about z, the long axis points along world y.
    let (d, n) = c.distance(Vec3::new(1.0, 0.5, 0.0));
    assert!((d - 0.2).abs() < 1e-5 && (n - Vec3::Y).length() < 1e-5, "{d} {n}");
    let (d, n) = c.distance(Vec3::new(1.3, 0.0, 0.0));
    assert!((d - 0.2).abs() < 1e-5 && (n - Vec3::X).length() < 1e-5, "{d} {n}");
}

#[test]
fn a_contact_puts_the_particle_outside_and_reflects_the_relative_velocity() {
    let mut c = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.1 }, Vec3::ZERO);
    c.linear_velocity = Vec3::new(1.0, 0.0, 0.0);
    c.restitution = 0.5;
    c.friction = 0.25;
    // Inside the moving ball, moving slower than it along +x (into it, relative to it).
    let (mut x, mut v) = (Vec3::new(0.09, 0.0, 0.0), Vec3::new(0.2, 0.4, 0.0));
    assert!(c.resolve(&mut x, &mut v, 0.001));
    assert!((c.distance(x).0 - 0.001).abs() < 1e-6, "at {x}");
    // Relative velocity (-0.8, 0.4, 0): normal -0.8 -> +0.4, tangential 0.4 -> 0.3.
    assert!((v - Vec3::new(1.0 + 0.4, 0.3, 0.0)).length() < 1e-5, "{v}");
    // Outside and moving away: untouched.
    let (mut x2, mut v2) = (Vec3::new(0.3, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0));
    assert!(!c.resolve(&mut x2, &mut v2, 0.001));
    assert_eq!((x2, v2), (Vec3::new(0.3, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0)));
    // Every point of a cloud ends outside every shape, whichever way it moved.
    for shape in shapes().into_iter().chain([ColliderShape::Mesh(prism())]) {
        let c = PosedCollider { rotation: Quat::from_rotation_x(0.4), ..PosedCollider::fixed(shape.clone(), Vec3::new(0.01, 0.02, 0.0)) };
        for p in points() {
            let (mut x, mut v) = (p, Vec3::new(0.0, -1.0, 0.0));
            c.resolve(&mut x, &mut v, 0.002);
            assert!(c.distance(x).0 >= 0.002 - 1e-5, "{shape:?}: {p} -> {x} at {}", c.distance(x).0);
            assert!(v.is_finite());
        }
    }
}

#[test]
fn degenerate_colliders_are_refused_with_the_field_named() {
    let bad = [
        (ColliderShape::Sphere { radius: 0.0 }, "radius"),
        (ColliderShape::Sphere { radius: f32::NAN }, "radius"),
        (ColliderShape::Cuboid { half_extents: Vec3::new(0.1, -0.1, 0.1) }, "half_extents.y"),
        (ColliderShape::Capsule { radius: 0.1, half_height: -1.0 }, "half_height"),
        (ColliderShape::Cylinder { radius: 0.1, half_height: 0.0 }, "half_height"),
    ];
    for (shape, field) in bad {
        let e = shape.validate().unwrap_err();
        assert!(e.to_string().contains(field), "{shape:?}: {e}");
    }
    assert!(ColliderShape::Capsule { radius: 0.1, half_height: 0.0 }.validate().is_ok());
    let mut c = PosedCollider::fixed(ColliderShape::HalfSpace, Vec3::ZERO);
    assert!(c.validate().is_ok());
    c.translation.x = f32::INFINITY;
    assert!(c.validate().unwrap_err().to_string().contains("translation"));
    c.translation.x = 0.0;
    c.rotation = Quat::from_xyzw(0.0, 0.0, 0.0, 2.0);
    assert!(matches!(c.validate(), Err(ColliderError::NotARotation { .. })));
    c.rotation = Quat::IDENTITY;
    c.friction = 1.5;
    assert!(c.validate().unwrap_err().to_string().contains("friction"));
}

/// The solid's share of the support against a fine lattice sum of the kernel over the solid:
/// exact on faces and at edges, close everywhere within the support; its gradient is the
/// share's finite difference.
#[test]
fn the_solid_share_matches_a_lattice_integral() {
    let h = 0.01;
    // h / 20: the faces, pulled in by BOUNDARY_OFFSET h, lie on cell boundaries.
    let dy = h / 20.0;
    let reach = (kernel::SUPPORT * h / dy).ceil() as i32;
    let integral = |c: &PosedCollider, x: Vec3| {
        let mut sum = 0.0f64;
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in -reach..=reach {
                    let y = x + dy * Vec3::new(i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5);
                    // The volume boundary begins BOUNDARY_OFFSET h inside the surface.
                    if c.distance(y).0 < -BOUNDARY_OFFSET * h {
                        sum += kernel::kernel((y - x).length(), h) as f64;
                    }
                }
            }
        }
        (sum * (dy as f64).powi(3)) as f32
    };
    let cube = PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.05, 0.03, 0.04) }, Vec3::ZERO);
    let cylinder = PosedCollider::fixed(ColliderShape::Cylinder { radius: 0.04, half_height: 0.03 }, Vec3::ZERO);
    let ball = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.04 }, Vec3::ZERO);
    // Thinner than the offset: the boundary collapses to nothing, never below zero.
    let plate = PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.001, 0.05, 0.05) }, Vec3::ZERO);
    let e = 0.005;
    // (collider, point, what, tolerance)
    let cases = [
        (&cube, Vec3::new(0.05 + e, 0.0, 0.0), "cuboid face, outside", 2e-3),
        (&cube, Vec3::new(0.05 - e, 0.0, 0.0), "cuboid face, inside", 2e-3),
        (&cube, Vec3::new(0.05, 0.03, 0.0), "cuboid edge", 2e-3),
        (&cube, Vec3::new(0.05 + e, 0.03 + e, 0.0), "cuboid beyond an edge", 1e-2),
        (&cube, Vec3::new(0.05 + e, 0.03 - e, 0.0), "cuboid beside an edge", 1e-2),
        (&cube, Vec3::new(0.05, 0.03, 0.04), "cuboid corner", 2e-3),
        (&cube, Vec3::new(0.05 + e, 0.03 + e, 0.04 + e), "cuboid beyond a corner", 1e-2),
        (&cylinder, Vec3::new(0.04 + e, 0.0, 0.0), "cylinder side (curvature uncorrected)", 2e-2),
        (&cylinder, Vec3::new(0.04, 0.03, 0.0), "cylinder rim", 2e-2),
        (&cylinder, Vec3::new(0.0, 0.03 + e, 0.0), "cylinder cap", 2e-3),
        (&ball, Vec3::new(0.04 + e, 0.0, 0.0), "sphere", 4e-3),
        (&ball, Vec3::new(0.04 - e, 0.0, 0.0), "sphere, inside", 4e-3),
        (&ball, Vec3::new(0.0, 0.0, 0.005), "sphere, deep inside", 4e-3),
        (&plate, Vec3::new(0.004, 0.0, 0.0), "plate thinner than the offset", 1e-6),
    ];
    for (c, x, what, tolerance) in cases {
        let (v, g) = c.volume(x, h);
        let lattice = integral(c, x);
        println!("{what}: share {v:.4}, lattice {lattice:.4}");
        assert!((v - lattice).abs() < tolerance, "{what}: share {v} vs lattice {lattice}");
        let step = 1e-4;
        for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
            let fd = (c.volume(x + step * axis, h).0 - c.volume(x - step * axis, h).0) / (2.0 * step);
            assert!((fd - g.dot(axis)).abs() < 1e-2 * g.length().max(1.0), "{what}: gradient {g} vs difference {fd} along {axis}");
        }
    }
    // The surface measures' solid volume and moment within the support ball, on a face.
    for x in [Vec3::new(0.05 + e, 0.0, 0.0), Vec3::new(0.05 - e, 0.0, 0.0), Vec3::new(0.05 + 1.8 * h, 0.0, 0.0)] {
        let radius = kernel::SUPPORT * h;
        let (mut volume, mut moment) = (0.0f64, Vec3::ZERO);
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in -reach..=reach {
                    let y = x + dy * Vec3::new(i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5);
                    if (y - x).length() < radius && cube.distance(y).0 < 0.0 {
                        volume += (dy as f64).powi(3);
                        moment += dy.powi(3) * (y - x);
                    }
                }
            }
        }
        let (v, m) = cube.support_moments(x, radius);
        println!("support moments at {x}: {v:.3e} m^3 / {m} vs lattice {volume:.3e} / {moment}");
        assert!((v as f64 - volume).abs() < 0.02 * radius.powi(3) as f64, "volume {v} vs {volume}");
        assert!((m - moment).length() < 0.02 * radius.powi(4), "moment {m} vs {moment}");
    }
    // Beyond the support nothing; deep inside everything.
    assert_eq!(cube.volume(Vec3::new(0.05 + 2.0 * h, 0.0, 0.0), h), (0.0, Vec3::ZERO));
    assert_eq!(cube.volume(Vec3::ZERO, h).0, 1.0);
}

#[test]
fn the_wgsl_twin_measures_as_the_cpu_does() {
    // Every shape, posed and moving, at a cloud of points with several h: the GPU's distance,
    // normal, solid velocity, boundary volume and solid share against this module and kernel.rs.
    use crate::sim::context::GpuContext;
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    // The analytic shapes and two meshes (the prism twice: one grid placed once).
    let mut all: Vec<ColliderShape> = shapes().to_vec();
    all.push(ColliderShape::Mesh(prism()));
    all.push(ColliderShape::Mesh(ColliderMesh::new(crate::sdf::TriangleMesh::cuboid(Vec3::new(0.05, 0.1, 0.07)), 0.015).unwrap()));
    all.push(all[5].clone());
    let colliders: Vec<PosedCollider> = all
        .into_iter()
        .enumerate()
        .map(|(k, shape)| PosedCollider {
            rotation: Quat::from_euler(bevy::math::EulerRot::XYZ, 0.3 * k as f32, 0.7, -0.2 * k as f32),
            linear_velocity: Vec3::new(0.5, -0.2, 0.1 * k as f32),
            angular_velocity: Vec3::new(0.0, 2.0, 1.0),
            ..PosedCollider::fixed(shape, Vec3::new(0.02 * k as f32, -0.01, 0.03))
        })
        .collect();
    let points: Vec<[f32; 4]> = points().enumerate().map(|(i, p)| [p.x, p.y, p.z, 0.004 + 0.002 * (i % 5) as f32]).collect();
    let mut set = crate::sim::colliders::GpuColliders::new(&ctx);
    assert!(set.set(&ctx, &colliders).unwrap_or_else(|e| panic!("{e}")), "the grids outgrow the empty buffer");
    let probe = r#"
@group(0) @binding(0) var<storage, read> colliders: ColliderSet;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out: array<vec4<f32>>;
@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lid: u32) {
let np = arrayLength(&points);
let total = np * colliders.count;
for (var i = lid; i < total; i += 256u) {
    let p = points[i % np];
    let c = colliders.items[i / np];
    out[6u * i] = collider_distance(c, p.xyz);
    out[6u * i + 1u] = vec4<f32>(collider_velocity_at(c, p.xyz), 0.0);
    out[6u * i + 2u] = vec4<f32>(boundary_volume(collider_distance(c, p.xyz).x, p.w), 0.0, 0.0);
    out[6u * i + 3u] = collider_volume(c, p.xyz, p.w);
    out[6u * i + 4u] = collider_support_moments(c, p.xyz, 2.0 * p.w);
    out[6u * i + 5u] = vec4<f32>(collider_contain(c, p.xyz, p.w), 0.0);
}
}
"#;
    let source = crate::sim::shader::with_colliders(probe, ctx.precision());
    let pipeline = ctx.compute_pipeline("sph:test:collider", &source, "main").unwrap_or_else(|e| panic!("{e}"));
    let c_buf = &set.buffer;
    let p_buf = ctx.storage_init("sph:test:points", &points);
    let n = colliders.len() * points.len();
    let out = ctx.storage("sph:test:out", (6 * n * 16) as u64, wgpu::BufferUsages::empty());
    let group = ctx.bind_group("sph:test:collider", &pipeline.get_bind_group_layout(0), &[(0, c_buf), (1, &p_buf), (2, &out)]);
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:test:collider") });
    GpuContext::pass(&mut encoder, "sph:test:collider", &pipeline, &group, None);
    ctx.queue.submit([encoder.finish()]);
    let got: Vec<[f32; 4]> = ctx.read_back(&out, 6 * n);
    for (ci, c) in colliders.iter().enumerate() {
        for (pi, p) in points.iter().enumerate() {
            let i = ci * points.len() + pi;
            let x = Vec3::new(p[0], p[1], p[2]);
            let (d, nrm) = c.distance(x);
            let (v, dv) = crate::kernel::boundary_volume(d, p[3]);
            let (g, gv, gb, gs, gm, gc) = (got[6 * i], got[6 * i + 1], got[6 * i + 2], got[6 * i + 3], got[6 * i + 4], got[6 * i + 5]);
            let ctx_msg = format!("{:?} at {x}", c.shape);
            assert!((g[0] - d).abs() < 1e-5, "{ctx_msg}: distance {} vs {d}", g[0]);
            // The normal jumps across medial surfaces (two faces equally near), where round-off
            // may pick either face: compare where the CPU normal is the same a step away.
            let steady = [Vec3::X, Vec3::Y, Vec3::Z].iter().all(|e| (c.distance(x + 1e-4 * *e).1 - nrm).length() < 1e-3 && (c.distance(x - 1e-4 * *e).1 - nrm).length() < 1e-3);
            if steady {
                assert!((Vec3::new(g[1], g[2], g[3]) - nrm).length() < 1e-4, "{ctx_msg}: normal {g:?} vs {nrm}");
            }
            assert!((Vec3::new(gv[0], gv[1], gv[2]) - c.velocity_at(x)).length() < 1e-5, "{ctx_msg}: velocity");
            assert!((gb[0] - v).abs() < 1e-5 && (gb[1] - dv).abs() < 1e-4 * dv.abs().max(1.0), "{ctx_msg}: volume {gb:?} vs {v} {dv}");
            let (sv, sg) = c.volume(x, p[3]);
            let gs_grad = Vec3::new(gs[1], gs[2], gs[3]);
            assert!((gs[0] - sv).abs() < 1e-5 && (gs_grad - sg).length() < 1e-4 * sg.length().max(1.0), "{ctx_msg}: solid share {gs:?} vs {sv} {sg}");
            let (mv, mm) = c.support_moments(x, 2.0 * p[3]);
            let scale = (2.0 * p[3]).powi(3);
            // The contact push (a mesh's repeated pushes included) lands where the CPU's does.
            let contained = c.contain(x, p[3]);
            assert!((Vec3::new(gc[0], gc[1], gc[2]) - contained).length() < 1e-5, "{ctx_msg}: contain {gc:?} vs {contained}");
            assert!((gm[0] - mv).abs() < 1e-5 * scale && (Vec3::new(gm[1], gm[2], gm[3]) - mm).length() < 1e-5 * scale * p[3], "{ctx_msg}: moments {gm:?} vs {mv} {mm}");
        }
    }
    // collider_advanced against PosedCollider::advanced: before, at and after the anchor, and one
    // collider that does not turn.
    let mut moving = colliders.clone();
    moving[1].angular_velocity = Vec3::ZERO;
    set.set(&ctx, &moving).unwrap_or_else(|e| panic!("{e}"));
    let ages = [-0.1f32, 0.0, 0.013, 0.5, 2.0];
    let probe = r#"
@group(0) @binding(0) var<storage, read> colliders: ColliderSet;
@group(0) @binding(1) var<storage, read> ages: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<vec4<f32>>;
@compute @workgroup_size(1)
fn main() {
let na = arrayLength(&ages);
for (var c = 0u; c < colliders.count; c++) {
    for (var a = 0u; a < na; a++) {
        let item = collider_advanced(colliders.items[c], ages[a]);
        out[2u * (c * na + a)] = item.rotation;
        out[2u * (c * na + a) + 1u] = vec4<f32>(item.translation, 0.0);
    }
}
}
"#;
    let pipeline = ctx.compute_pipeline("sph:test:collider-posed", &crate::sim::shader::with_colliders(probe, ctx.precision()), "main").unwrap_or_else(|e| panic!("{e}"));
    let a_buf = ctx.storage_init("sph:test:ages", &ages);
    let n = moving.len() * ages.len();
    let out = ctx.storage("sph:test:posed", (2 * n * 16) as u64, wgpu::BufferUsages::empty());
    let group = ctx.bind_group("sph:test:collider-posed", &pipeline.get_bind_group_layout(0), &[(0, &set.buffer), (1, &a_buf), (2, &out)]);
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("sph:test:collider-posed") });
    GpuContext::pass(&mut encoder, "sph:test:collider-posed", &pipeline, &group, None);
    ctx.queue.submit([encoder.finish()]);
    let got: Vec<[f32; 4]> = ctx.read_back(&out, 2 * n);
    for (ci, c) in moving.iter().enumerate() {
        for (ai, &age) in ages.iter().enumerate() {
            let want = c.advanced(age);
            let (q, t) = (got[2 * (ci * ages.len() + ai)], got[2 * (ci * ages.len() + ai) + 1]);
            let what = format!("{:?} at age {age}", c.shape);
            assert!((Vec3::new(t[0], t[1], t[2]) - want.translation).length() < 1e-6 * (1.0 + want.translation.length()), "{what}: translation {t:?} vs {}", want.translation);
            assert!((bevy::math::Vec4::from(q) - bevy::math::Vec4::from(want.rotation)).length() < 1e-5, "{what}: rotation {q:?} vs {}", want.rotation);
            if age <= 0.0 {
                assert_eq!(want, *c, "{what}: unchanged");
            } else {
                assert!((want.translation - c.translation - c.linear_velocity * age).length() < 1e-6, "{what}");
                // The turn is |omega| age about omega's axis: the rotation between the two poses.
                let turn = want.rotation * c.rotation.normalize().inverse();
                let w = c.angular_velocity.length();
                if w > 0.0 {
                    let expect = Quat::from_axis_angle(c.angular_velocity / w, w * age);
                    let off = (bevy::math::Vec4::from(turn) - bevy::math::Vec4::from(expect)).length().min((bevy::math::Vec4::from(turn) + bevy::math::Vec4::from(expect)).length());
                    assert!(off < 1e-4, "{what}: turned by {turn}, expected {expect}");
                } else {
                    assert_eq!(want.rotation, c.rotation.normalize(), "{what}: no turn");
                }
            }
        }
    }
}
