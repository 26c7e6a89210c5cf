//! Colliders (issue 11, first part: the CPU reference under DFSPH, `docs/architecture.md`
//! "Colliders"). A still tank with a box on its floor stays at rest, the water above the box
//! resting on the volume boundary at rest density, with no particle inside the box; a dam break
//! thrown at a box loses nothing into it or out of the domain; a degenerate collider and the
//! weakly compressible solver are refused with the reason; a scene file carries its colliders.

use bevy::math::{Quat, Vec3};
use bevy_adaptive_sph::collider::{ColliderShape, PosedCollider};
use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::SolverError;

use super::common::run_until;

/// The runner's `hydrostatic` tank (2,000 particles, dx 10 mm, 0.2 m deep), fixed sampling, with
/// a box on its floor: x in [0.07, 0.13], its top at y = 0.06, through the floor and the whole
/// depth (a collider that meets a wall should cross it: a particle sliding along the floor into a
/// box whose bottom face lies on the floor would be nearest to that face).
fn tank_with_box() -> SceneDescription {
    let mut scene = SceneDescription::hydrostatic(Some(2000));
    scene.adaptive.enabled = false;
    scene.colliders.push(PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.03, 0.06, 0.04) }, Vec3::new(0.1, 0.0, 0.025)));
    scene
}

/// Particles inside a collider.
fn inside(solver: &ReferenceSolver) -> usize {
    solver.particles().iter().filter(|p| solver.colliders().iter().any(|c| c.distance(p.position).0 < 0.0)).count()
}

#[test]
fn a_still_tank_with_a_submerged_box_stays_at_rest() {
    let scene = tank_with_box();
    assert_eq!(scene.sph.solver, PressureSolver::Dfsph);
    let full = SceneDescription::hydrostatic(Some(2000)).spawn_particles().unwrap().len();
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let spawned = solver.particles().len();
    // The box displaces 0.06 x 0.06 x 0.05 m of the 0.2 x 0.2 x 0.05 m of water: 9%.
    assert!((spawned as f32) < 0.93 * full as f32, "the box displaces water: {spawned} of {full}");
    let mass = solver.stats().mass;
    let (mut v_late, mut energy_late, mut leaked) = (0.0f32, 0.0f64, 0usize);
    let (mut force, mut samples) = (Vec3::ZERO, 0.0f32);
    run_until(&mut solver, 1.2, |s, stats| {
        leaked = leaked.max(inside(s));
        assert!(s.particles().iter().all(|p| p.is_finite() && s.domain().contains(p.position)), "step {}", stats.step);
        if s.time() >= 0.6 {
            v_late = v_late.max(stats.v_max);
            energy_late = energy_late.max(stats.kinetic_energy);
            force += s.collider_forces()[0].force;
            samples += 1.0;
        }
    });
    let stats = solver.stats();
    let rho0 = scene.sph.rest_density;
    let inner: Vec<&Particle> = solver.particles().iter().filter(|p| !p.is_surface()).collect();
    let rho_inner = inner.iter().map(|p| p.density as f64).sum::<f64>() / inner.len() as f64;
    // The layer on the box's top face (within two spacings of it, over its middle) rests on it at
    // rest density. (Checked by mutation: without the boundary's `rho0 V` in the summed density
    // the layer still sits near rest density, packed closer, but the tank moves at 0.13 m/s.)
    let dx = 0.01;
    let on_top: Vec<&Particle> = solver
        .particles()
        .iter()
        .filter(|p| (p.position.x - 0.1).abs() < 0.02 && p.position.y > 0.06 && p.position.y < 0.06 + 2.0 * dx)
        .collect();
    let rho_top = on_top.iter().map(|p| p.density as f64).sum::<f64>() / on_top.len().max(1) as f64;
    let report = format!(
        "{} particles ({full} without the box), after 1.2 s: v_max over 0.6-1.2 s at most {v_late:.4} m/s, kinetic energy at most \
         {energy_late:.2e} J; inner mean density {:.3}% off rho0; the {} particles on the box's top at {:.3}% off rho0; \
         at most {leaked} inside the box at a step",
        stats.particles,
        100.0 * (rho_inner / rho0 as f64 - 1.0),
        on_top.len(),
        100.0 * (rho_top / rho0 as f64 - 1.0)
    );
    // The box carries the water above its top: rho0 g (0.06 x 0.05 m) (H - 0.06 m), H = 0.2 m.
    let weight = rho0 * 9.81 * 0.06 * 0.05 * (0.2 - 0.06);
    let force = force / samples;
    let report = format!("{report}; mean force on the box over 0.6-1.2 s {force} N, the water above it weighs {weight:.3} N");
    println!("still tank with a box (CPU reference, DFSPH): {report}");
    assert!((-force.y / weight - 1.0).abs() < 0.1 && force.x.abs() < 0.05 * weight, "the force on the box; {report}");
    assert_eq!(leaked, 0, "{report}");
    assert!(v_late < 0.05, "the tank moves; {report}");
    assert!((rho_inner / rho0 as f64 - 1.0).abs() < 0.01, "mean density; {report}");
    assert!(on_top.len() >= 6 && (rho_top / rho0 as f64 - 1.0).abs() < 0.01, "the water on the box; {report}");
    assert!(((stats.mass - mass) / mass).abs() < 1e-6, "mass; {report}");
}

#[test]
fn a_dam_break_thrown_at_a_box_leaks_nothing() {
    // The 2,000-particle dam break, adaptive, with a box on the floor at two column widths.
    let mut scene = SceneDescription::dam_break(Some(2000));
    let a = SceneDescription::DAM_BREAK_A;
    let half = Vec3::new(0.25 * a, 0.5 * a, a);
    scene.colliders.push(PosedCollider::fixed(ColliderShape::Cuboid { half_extents: half }, Vec3::new(2.25 * a, 0.0, 0.25 * a)));
    assert!(scene.adaptive.enabled);
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    let mass = solver.stats().mass;
    let (mut touching, mut splits) = (0usize, 0u64);
    run_until(&mut solver, 0.5, |s, stats| {
        splits += stats.splits as u64;
        assert_eq!(inside(s), 0, "step {}: particles inside the box", stats.step);
        assert!(s.particles().iter().all(|p| p.is_finite() && s.domain().contains(p.position)), "step {}", stats.step);
        let near = s.particles().iter().filter(|p| s.colliders()[0].distance(p.position).0 < 2.0 * p.h).count();
        touching = touching.max(near);
    });
    let drift = ((solver.stats().mass - mass) / mass).abs();
    println!("dam break at a box (CPU reference, DFSPH, adaptive): {} steps, up to {touching} particles within 2h of the box, {splits} splits, mass drift {drift:.1e}", solver.step_count());
    assert!(touching > 50, "the water must reach the box: {touching}");
    assert!(drift < 1e-6, "mass drift {drift}");
}

/// Every analytic shape in the surge's path at once: the adaptive dam break (2,000 particles)
/// thrown at a ball, a pillar (a vertical cylinder), a capsule lying across the tank and, at the
/// far end, a slope (a half-space tilted by 0.5 rad), on both backends. At every check (every CPU
/// step, every 5 GPU steps) no particle is inside any of them or outside the domain; the water
/// reaches each; mass is kept. (The box: `the_obstacle_scene_climbs_the_box_on_both_backends`;
/// the mesh: `a_dam_break_thrown_at_a_mesh_ramp_leaks_nothing_on_both_backends`.)
#[test]
fn a_dam_break_thrown_at_every_shape_leaks_nothing_on_both_backends() {
    use bevy_adaptive_sph::sim::context::GpuContext;
    use bevy_adaptive_sph::sim::engine::GpuSimulation;
    let mut scene = SceneDescription::dam_break(Some(2000));
    let z = 0.025;
    scene.colliders = vec![
        // Each solid clear of the walls or through them, never touching one: a solid tangent to a
        // wall (a ball of r = 0.025 here, a capsule or a cylinder resting on the floor) traps
        // particles at the contact, where the walls, resolved last, leave them 1e-6 m inside
        // (seen; the README says to sink solids into the walls they stand on).
        PosedCollider::fixed(ColliderShape::Sphere { radius: 0.02 }, Vec3::new(0.17, 0.03, z)),
        PosedCollider::fixed(ColliderShape::Cylinder { radius: 0.015, half_height: 0.04 }, Vec3::new(0.26, 0.035, z)),
        PosedCollider { rotation: Quat::from_rotation_x(std::f32::consts::FRAC_PI_2), ..PosedCollider::fixed(ColliderShape::Capsule { radius: 0.015, half_height: 0.03 }, Vec3::new(0.35, 0.01, z)) },
        PosedCollider { rotation: Quat::from_rotation_z(0.5), ..PosedCollider::fixed(ColliderShape::HalfSpace, Vec3::new(0.45, 0.0, z)) },
    ];
    let names = ["sphere", "cylinder", "capsule", "half-space"];
    let (domain, colliders) = (scene.domain, scene.colliders.clone());
    let t_end = 0.4;
    let check = |particles: &[Particle], what: &str, t: f64, touching: &mut [usize; 4]| {
        for (k, c) in colliders.iter().enumerate() {
            let inside: Vec<(f32, &Particle)> = particles.iter().map(|p| (c.distance(p.position).0, p)).filter(|(d, _)| *d < 0.0).collect();
            assert!(inside.is_empty(), "{what} at t = {t:.3}: particles inside the {}: {inside:?}", names[k]);
            touching[k] = touching[k].max(particles.iter().filter(|p| c.distance(p.position).0 < 2.0 * p.h).count());
        }
        assert!(particles.iter().all(|p| p.is_finite() && domain.contains(p.position)), "{what} at t = {t:.3}: a particle left the domain");
    };
    let mut cpu = ReferenceSolver::new(&scene).unwrap();
    let mass = cpu.stats().mass;
    let mut cpu_touching = [0usize; 4];
    run_until(&mut cpu, t_end, |s, _| check(s.particles(), "CPU", s.time(), &mut cpu_touching));
    let drift = ((cpu.stats().mass - mass) / mass).abs();
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    let particles = scene.spawn_particles().unwrap();
    let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 16_384).unwrap();
    gpu.set_colliders(&ctx, &scene.colliders).unwrap();
    let mut gpu_touching = [0usize; 4];
    loop {
        gpu.step(&ctx, 5);
        let state = gpu.read_state(&ctx);
        assert_eq!(state.suppressed, 0, "capacity");
        check(&gpu.read_particles(&ctx, 0), "GPU", state.time(), &mut gpu_touching);
        if state.time() >= t_end {
            break;
        }
    }
    let gpu_drift = ((gpu.read_stats(&ctx).mass as f64 - mass) / mass).abs();
    println!("dam break at a sphere, cylinder, capsule and slope (adaptive, 0.4 s): none inside, none outside; most particles within 2h of each {cpu_touching:?} (CPU) / {gpu_touching:?} (GPU); mass drift {drift:.1e} / {gpu_drift:.1e}");
    for k in 0..4 {
        assert!(cpu_touching[k] > 20 && gpu_touching[k] > 20, "the water must reach the {}: {cpu_touching:?} / {gpu_touching:?}", names[k]);
    }
    assert!(drift < 1e-6 && gpu_drift < 1e-5, "mass drift {drift} / {gpu_drift}");
}

/// A mesh collider (issue 11 item 1): the adaptive dam break thrown at a ramp given as a closed
/// triangle mesh (a prism rising along +x from the floor to 0.07 m, through both side walls), on
/// both backends. At every check (every CPU step, every 5 GPU steps) no particle is inside the
/// mesh by its exact winding number (not the grid the steps read) or outside the domain; the
/// water runs up the slope; mass is kept.
#[test]
fn a_dam_break_thrown_at_a_mesh_ramp_leaks_nothing_on_both_backends() {
    use bevy::math::Vec2;
    use bevy_adaptive_sph::collider::ColliderMesh;
    use bevy_adaptive_sph::sdf::TriangleMesh;
    use bevy_adaptive_sph::sim::context::GpuContext;
    use bevy_adaptive_sph::sim::engine::GpuSimulation;
    let mut scene = SceneDescription::dam_break(Some(2000));
    let profile = [Vec2::new(-0.09, -0.02), Vec2::new(0.09, -0.02), Vec2::new(0.09, 0.07)];
    let ramp = ColliderMesh::new(TriangleMesh::prism(&profile, 0.04), 0.005).unwrap();
    let at = Vec3::new(0.27, 0.0, 0.025);
    scene.colliders.push(PosedCollider::fixed(ColliderShape::Mesh(ramp.clone()), at));
    let domain = scene.domain;
    let t_end = 0.4;
    // (inside the mesh, outside the domain, highest particle over the slope's upper half)
    let check = |particles: &[Particle], what: &str, t: f64| {
        let inside = particles.iter().filter(|p| ramp.contains_exactly(p.position - at)).count();
        assert_eq!(inside, 0, "{what} at t = {t:.3}: particles inside the mesh ramp");
        assert!(particles.iter().all(|p| p.is_finite() && domain.contains(p.position)), "{what} at t = {t:.3}: a particle left the domain");
        particles.iter().filter(|p| p.position.x > at.x && p.position.x < at.x + 0.09).map(|p| p.position.y).fold(0.0f32, f32::max)
    };
    let mut cpu = ReferenceSolver::new(&scene).unwrap();
    let mass = cpu.stats().mass;
    let mut cpu_height = 0.0f32;
    run_until(&mut cpu, t_end, |s, _| cpu_height = cpu_height.max(check(s.particles(), "CPU", s.time())));
    let drift = ((cpu.stats().mass - mass) / mass).abs();
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    let particles = scene.spawn_particles().unwrap();
    let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 16_384).unwrap();
    gpu.set_colliders(&ctx, &scene.colliders).unwrap();
    let mut gpu_height = 0.0f32;
    loop {
        gpu.step(&ctx, 5);
        let state = gpu.read_state(&ctx);
        assert_eq!(state.suppressed, 0, "capacity");
        gpu_height = gpu_height.max(check(&gpu.read_particles(&ctx, 0), "GPU", state.time()));
        if state.time() >= t_end {
            break;
        }
    }
    let gpu_drift = ((gpu.read_stats(&ctx).mass as f64 - mass) / mass).abs();
    println!(
        "dam break at a mesh ramp ({:?}; adaptive, 0.4 s): none inside, none outside; highest water over the slope's upper half {cpu_height:.3} m (CPU) / {gpu_height:.3} m (GPU), mass drift {drift:.1e} / {gpu_drift:.1e}",
        ramp
    );
    // Above the ramp's mid-height (0.025 m at its middle): the water ran up the slope.
    assert!(cpu_height > 0.04 && gpu_height > 0.04, "the water must run up the ramp");
    assert!(drift < 1e-6 && gpu_drift < 1e-5, "mass drift {drift} / {gpu_drift}");
}

#[test]
fn colliders_are_refused_when_degenerate_or_without_dfsph_and_kept_by_scene_files() {
    let mut scene = tank_with_box();
    scene.sph.solver = PressureSolver::Wcsph;
    let e = ReferenceSolver::new(&scene).unwrap_err();
    assert_eq!(e, SolverError::CollidersNeedDfsph);
    assert!(e.to_string().contains("Dfsph"), "{e}");
    let mut scene = tank_with_box();
    scene.colliders[0].shape = ColliderShape::Sphere { radius: -1.0 };
    let e = ReferenceSolver::new(&scene).unwrap_err().to_string();
    assert!(e.contains("collider 0") && e.contains("radius"), "{e}");
    // A collider wholly outside the domain, and a half-space covering it, are refused too.
    let mut scene = tank_with_box();
    scene.colliders.push(PosedCollider::fixed(ColliderShape::Sphere { radius: 0.05 }, Vec3::new(0.5, 0.1, 0.025)));
    let e = ReferenceSolver::new(&scene).unwrap_err().to_string();
    assert!(e.contains("collider 1") && e.contains("wholly outside the domain"), "{e}");
    scene.colliders[1] = PosedCollider::fixed(ColliderShape::HalfSpace, Vec3::new(0.0, 2.0, 0.0));
    let e = scene.validate().unwrap_err().to_string();
    assert!(e.contains("collider 1") && e.contains("covers the whole domain"), "{e}");
    scene.colliders[1] = PosedCollider::fixed(ColliderShape::HalfSpace, Vec3::new(0.0, -0.1, 0.0));
    assert!(scene.validate().unwrap_err().to_string().contains("wholly outside"));
    // Switching a solver with colliders to WCSPH: its next step is refused, the state kept.
    let mut solver = ReferenceSolver::new(&tank_with_box()).unwrap();
    let mut sph = solver.sph().clone();
    sph.solver = PressureSolver::Wcsph;
    let adaptive = solver.adaptive().clone();
    solver.set_params(sph, adaptive).unwrap();
    let before = solver.particles().to_vec();
    assert_eq!(solver.step().unwrap_err(), SolverError::CollidersNeedDfsph);
    assert_eq!(solver.particles(), &before[..]);
    // A scene file keeps its colliders; one naming only shape and translation takes the defaults.
    let scene = tank_with_box();
    let back = SceneDescription::from_ron(&scene.to_ron()).unwrap();
    assert_eq!(back.colliders, scene.colliders);
    let text = scene.to_ron();
    let start = text.find("colliders:").expect("colliders in the file");
    let minimal = format!("{}colliders: [(shape: Sphere(radius: 0.02), translation: (0.1, 0.1, 0.025))])", &text[..start]);
    let parsed = SceneDescription::from_ron(&minimal).unwrap_or_else(|e| panic!("{e}\n{minimal}"));
    assert_eq!(parsed.colliders, [PosedCollider::fixed(ColliderShape::Sphere { radius: 0.02 }, Vec3::new(0.1, 0.1, 0.025))]);
}

/// The highest particle at the obstacle's front face (x within two spacings beyond 0.8245, over
/// its width), 0 when none is there.
fn face_height(particles: &[Particle], dx: f32) -> f32 {
    let (lo, hi) = SceneDescription::OBSTACLE_BOX;
    particles
        .iter()
        .filter(|p| p.position.x > hi.x && p.position.x < hi.x + 2.0 * dx && p.position.z > lo.z && p.position.z < hi.z)
        .map(|p| p.position.y)
        .fold(0.0, f32::max)
}

/// The built-in `obstacle` scene (a dam break at a box, after Kleefsman et al. 2005) on both
/// backends: at every check no particle inside the box or outside the domain, and the water climbs
/// the box's front face above its height before t = 0.6 s. 4,000 particles, steps of at most 4 ms.
#[test]
fn the_obstacle_scene_climbs_the_box_on_both_backends() {
    use bevy_adaptive_sph::sim::context::GpuContext;
    use bevy_adaptive_sph::sim::engine::GpuSimulation;
    let mut scene = SceneDescription::obstacle(Some(4000));
    scene.sph.time_step = 0.004;
    let dx = scene.blocks[0].spacing();
    let box_height = SceneDescription::OBSTACLE_BOX.1.y;
    let domain = scene.domain;
    let collider = scene.colliders[0].clone();
    let check = |particles: &[Particle], what: &str, t: f64| {
        let inside = particles.iter().filter(|p| collider.distance(p.position).0 < 0.0).count();
        assert_eq!(inside, 0, "{what} at t = {t:.3}: particles inside the box");
        assert!(particles.iter().all(|p| p.is_finite() && domain.contains(p.position)), "{what} at t = {t:.3}: a particle left the domain");
        face_height(particles, dx)
    };
    // The CPU reference, checked every step.
    let mut cpu = ReferenceSolver::new(&scene).unwrap();
    let (mut cpu_climb, mut cpu_reach) = (None, None);
    run_until(&mut cpu, 0.6, |s, _| {
        let height = check(s.particles(), "CPU", s.time());
        if height > 0.0 && cpu_reach.is_none() {
            cpu_reach = Some(s.time());
        }
        if height > box_height && cpu_climb.is_none() {
            cpu_climb = Some(s.time());
        }
    });
    // The GPU path, checked every 5 steps (a readback each).
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    let particles = scene.spawn_particles().unwrap();
    let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 32_768).unwrap();
    gpu.set_colliders(&ctx, &scene.colliders).unwrap();
    let (mut gpu_climb, mut gpu_reach) = (None, None);
    loop {
        gpu.step(&ctx, 5);
        let state = gpu.read_state(&ctx);
        let t = state.time();
        assert_eq!(state.suppressed, 0, "capacity");
        let height = check(&gpu.read_particles(&ctx, 0), "GPU", t);
        if height > 0.0 && gpu_reach.is_none() {
            gpu_reach = Some(t);
        }
        if height > box_height && gpu_climb.is_none() {
            gpu_climb = Some(t);
        }
        if t >= 0.6 {
            break;
        }
    }
    println!(
        "obstacle (4,000 particles, dt <= 4 ms): the water reaches the box's front face at t = {cpu_reach:?} (CPU) / {gpu_reach:?} (GPU), \
         climbs above its {box_height} m at {cpu_climb:?} / {gpu_climb:?}; none inside, none outside"
    );
    assert!(cpu_climb.is_some_and(|t| t < 0.6) && gpu_climb.is_some_and(|t| t < 0.6), "the water must climb the box before 0.6 s");
}

/// A tank 0.2 m square and `height` high, filled `depth` deep at a 12.5 mm spacing, fixed
/// sampling.
fn square_tank(name: &str, height: f32, depth: f32) -> SceneDescription {
    let mut scene = SceneDescription::hydrostatic(Some(2000));
    scene.name = name.into();
    scene.domain.max = Vec3::new(0.2, height, 0.2);
    scene.blocks[0].max = Vec3::new(0.2, depth, 0.2);
    scene.blocks[0].sampling = BlockSampling::Spacing(0.0125);
    scene.domain.cell_size = 0.0125 / 2.5;
    scene.adaptive.enabled = false;
    scene
}

/// The buoyancy on held, fully submerged bodies: a tank 0.2 m wide and deep filled 0.2 m high
/// (dx 12.5 mm, fixed sampling) with a sphere of radius 0.04 m, then a cube of side 0.08 m, at
/// its centre (their tops 0.05-0.06 m under the surface). After settling, the fluid's vertical
/// force, averaged over 0.6-1.0 s, is rho0 g V within 10%; the mean horizontal force and the
/// sphere's torque are small next to it. (Checked by mutation: without
/// `collider::BOUNDARY_OFFSET` the cube feels 1.22 rho0 g V, the sphere with the nearest-plane
/// share 1.40.)
#[test]
fn held_submerged_bodies_feel_their_buoyancy() {
    let radius = 0.04f32;
    let bodies = [
        (ColliderShape::Sphere { radius }, 4.0 / 3.0 * std::f32::consts::PI * radius.powi(3), "sphere"),
        (ColliderShape::Cuboid { half_extents: Vec3::splat(radius) }, 8.0 * radius.powi(3), "cube"),
    ];
    for (shape, volume, what) in bodies {
        let mut scene = square_tank("buoyancy", 0.3, 0.2);
        scene.colliders.push(PosedCollider::fixed(shape, Vec3::new(0.1, 0.1, 0.1)));
        let mut solver = ReferenceSolver::new(&scene).unwrap();
        let expected = scene.sph.rest_density * 9.81 * volume;
        let (mut sum, mut samples, mut worst_torque, mut v_late) = (Vec3::ZERO, 0u32, 0.0f32, 0.0f32);
        run_until(&mut solver, 1.0, |s, stats| {
            if s.time() >= 0.6 {
                let f = s.collider_forces()[0];
                sum += f.force;
                samples += 1;
                worst_torque = worst_torque.max(f.torque.length());
                v_late = v_late.max(stats.v_max);
            }
        });
        let mean = sum / samples as f32;
        let report = format!(
            "{what}, {} particles: mean force over 0.6-1.0 s {mean} N, rho0 g V = {expected:.4} N (ratio {:.3}); worst torque \
             {worst_torque:.2e} N m; v_max {v_late:.4} m/s",
            solver.particles().len(),
            mean.y / expected
        );
        println!("held submerged body (CPU reference, DFSPH): {report}");
        assert!((mean.y / expected - 1.0).abs() < 0.1, "buoyancy; {report}");
        assert!(mean.x.abs() < 0.05 * expected && mean.z.abs() < 0.05 * expected, "sideways; {report}");
        assert!(v_late < 0.05, "the tank moves; {report}");
        if what == "sphere" {
            assert!(worst_torque < 0.01 * expected * radius, "pressure gives a sphere no torque; {report}");
        }
    }
}

/// A moving (kinematic) paddle: a plate across the tank, through its floor, pushed along x at 1
/// m/s into the dam-break column, its pose and velocity set before every step (as a game moves
/// a kinematic body each frame). On both backends: no particle inside the paddle or outside the domain after
/// any step, the mass kept, the water pushed ahead of it (its momentum along x), the fluid's force
/// on the paddle against its motion.
#[test]
fn a_moving_paddle_pushes_the_water_and_leaks_nothing_on_both_backends() {
    use bevy_adaptive_sph::sim::context::GpuContext;
    use bevy_adaptive_sph::sim::engine::GpuSimulation;
    let mut scene = SceneDescription::dam_break(Some(2000));
    let speed = 1.0;
    let start = Vec3::new(0.03, 0.0, 0.025);
    let mut paddle = PosedCollider::fixed(ColliderShape::Cuboid { half_extents: Vec3::new(0.008, 0.15, 0.04) }, start);
    paddle.linear_velocity = Vec3::new(speed, 0.0, 0.0);
    scene.colliders.push(paddle.clone());
    let posed = |t: f64| PosedCollider { translation: start + Vec3::new(speed * t as f32, 0.0, 0.0), ..paddle.clone() };
    let t_end = 0.2;
    let check = |particles: &[Particle], c: &PosedCollider, what: &str, t: f64| {
        let inside = particles.iter().filter(|p| c.distance(p.position).0 < 0.0).count();
        assert_eq!(inside, 0, "{what} at t = {t:.3}: particles inside the paddle");
        assert!(particles.iter().all(|p| p.is_finite() && scene.domain.contains(p.position)), "{what} at t = {t:.3}");
    };
    // CPU reference.
    let mut cpu = ReferenceSolver::new(&scene).unwrap();
    let mass = cpu.stats().mass;
    let mut cpu_force = 0.0f32;
    while cpu.time() < t_end {
        cpu.set_colliders(vec![posed(cpu.time())]).unwrap();
        cpu.step().unwrap();
        check(cpu.particles(), &cpu.colliders()[0], "CPU", cpu.time());
        cpu_force += cpu.collider_forces()[0].force.x;
    }
    let stats = cpu.stats();
    let cpu_momentum = stats.momentum.x;
    assert!(((stats.mass - mass) / mass).abs() < 1e-6, "CPU mass");
    // The column collapses along +x by itself: the same run without the paddle.
    let mut free = SceneDescription::dam_break(Some(2000));
    free.colliders.clear();
    let mut baseline = ReferenceSolver::new(&free).unwrap();
    run_until(&mut baseline, t_end, |_, _| {});
    let free_momentum = baseline.stats().momentum.x;
    // GPU path.
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    let particles = scene.spawn_particles().unwrap();
    let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 16_384).unwrap();
    let (mut t, mut gpu_force) = (0.0f64, 0.0f32);
    while t < t_end {
        let c = posed(t);
        gpu.set_colliders(&ctx, std::slice::from_ref(&c)).unwrap();
        gpu.step(&ctx, 1);
        t = gpu.read_state(&ctx).time();
        check(&gpu.read_particles(&ctx, 0), &c, "GPU", t);
        gpu_force += gpu.read_collider_forces(&ctx)[0].force.x;
    }
    let gpu_stats = gpu.read_stats(&ctx);
    println!(
        "moving paddle (1 m/s, 0.2 s): fluid momentum along x {cpu_momentum:.4} (CPU) / {:.4} (GPU) kg m/s, {free_momentum:.4} without the paddle; summed force on the paddle along x {cpu_force:.1} / {gpu_force:.1} N (over the steps)",
        gpu_stats.momentum[0]
    );
    assert!(cpu_momentum > 1.1 * free_momentum && gpu_stats.momentum[0] as f64 > 1.1 * free_momentum, "the paddle pushes the water along +x");
    assert!(cpu_force < 0.0 && gpu_force < 0.0, "the water resists the paddle");
    assert!(((gpu_stats.mass - mass as f32) / mass as f32).abs() < 1e-5, "GPU mass");
}

/// Two-way coupling, the physics of it (what the avian feature does with `FluidForces`, and what
/// the runner and `FluidFloatingBody` do without a physics engine): a free cube (side 0.08 m) in
/// the buoyancy tank, a `FloatingBody` integrated each step in all six degrees of freedom from the
/// fluid's force and torque on it and its weight (`FloatingBody::integrate`, the domain's walls
/// its only contacts), its pose and velocity set before the next step. A cube of 500 kg/m^3 floats
/// with half its height under the surface (+- 10% of it, averaged over 0.8-1.5 s) and stays
/// upright; one of 2,000 kg/m^3 sinks to the floor.
#[test]
fn a_light_cube_floats_half_submerged_and_a_heavy_one_sinks() {
    let side = 0.08f32;
    let run = |density: f32| {
        let mut scene = square_tank("floating", 0.35, 0.16);
        // Dropped from just above the surface (its bottom 1 cm above the water).
        let shape = ColliderShape::Cuboid { half_extents: Vec3::splat(0.5 * side) };
        let mut body = FloatingBody::new(shape, Vec3::new(0.1, 0.16 + 0.01 + 0.5 * side, 0.1), density);
        scene.bodies.push(body.clone());
        let mut solver = ReferenceSolver::new(&scene).unwrap();
        let (mut submerged, mut samples, mut lowest, mut tilt) = (0.0f64, 0u32, f32::INFINITY, 0.0f32);
        while solver.time() < 1.5 {
            let stats = solver.step().unwrap();
            // Over the step just taken; the domain's floor stops the cube.
            assert!(body.integrate(&solver.collider_forces()[0], scene.sph.gravity, stats.dt, &scene.domain));
            let y = body.collider.translation.y;
            lowest = lowest.min(y);
            tilt = tilt.max(body.collider.rotation.angle_between(Quat::IDENTITY));
            let cube = body.collider.clone();
            solver.set_colliders(vec![cube.clone()]).unwrap();
            assert!(solver.particles().iter().all(|p| cube.distance(p.position).0 > -0.5 * p.h), "t = {:.3}: particles deep inside the cube", solver.time());
            if solver.time() >= 0.8 {
                // The surface away from the cube: the highest particles there, plus half a spacing.
                let far: Vec<f32> = solver
                    .particles()
                    .iter()
                    .filter(|p| (p.position.x - 0.1).abs() > 0.07 || (p.position.z - 0.1).abs() > 0.07)
                    .map(|p| p.position.y)
                    .collect();
                let surface = far.iter().copied().fold(0.0f32, f32::max) + 0.5 * 0.0125;
                submerged += ((surface - (y - 0.5 * side)) / side) as f64;
                samples += 1;
            }
        }
        println!("cube of {density} kg/m^3: largest tilt {:.2} degrees, drift in x-z {:.4} m", tilt.to_degrees(), (body.collider.translation - Vec3::new(0.1, body.collider.translation.y, 0.1)).length());
        assert!(tilt < 0.2, "the cube must stay upright: {tilt} rad");
        (submerged / samples as f64, body.collider.translation.y, lowest)
    };
    let (floating, y_light, _) = run(500.0);
    let (sinking, y_heavy, lowest) = run(2000.0);
    println!(
        "free cube (CPU reference, DFSPH): 500 kg/m^3 floats {:.1}% submerged (centre at {y_light:.3} m); 2,000 kg/m^3 ends at {y_heavy:.3} m (lowest {lowest:.3}, floor contact at {:.3}), {:.0}% 'submerged'",
        100.0 * floating,
        0.5 * side,
        100.0 * sinking
    );
    assert!((floating - 0.5).abs() < 0.1, "the light cube floats half submerged: {floating}");
    assert!(y_heavy < 0.5 * side + 0.01, "the heavy cube sinks to the floor: centre at {y_heavy}");
}

/// A fast collider bounds the DFSPH time step like fast water does: its surface (here a ball
/// moving at 12 m/s and spinning, 20 m/s at its rim, above the still tank, touching no
/// particle) moves at most `C h_min` per step, on both backends alike.
#[test]
fn a_fast_collider_limits_the_time_step_on_both_backends() {
    use bevy_adaptive_sph::sim::context::GpuContext;
    use bevy_adaptive_sph::sim::engine::GpuSimulation;
    let mut scene = SceneDescription::hydrostatic(Some(2000));
    scene.adaptive.enabled = false;
    let still = PosedCollider::fixed(ColliderShape::Sphere { radius: 0.02 }, Vec3::new(0.1, 0.3, 0.025));
    let fast = PosedCollider { linear_velocity: Vec3::new(12.0, 0.0, 0.0), angular_velocity: Vec3::new(0.0, 0.0, 400.0), ..still.clone() };
    assert!((fast.surface_speed() - 20.0).abs() < 1e-4, "{}", fast.surface_speed());
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("{e}"));
    let mut dts = Vec::new();
    for collider in [still, fast] {
        scene.colliders = vec![collider.clone()];
        let mut cpu = ReferenceSolver::new(&scene).unwrap();
        let h_min = cpu.particles().iter().map(|p| p.h).fold(f32::INFINITY, f32::min);
        let mut gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, cpu.particles(), 4096).unwrap();
        gpu.set_colliders(&ctx, &scene.colliders).unwrap();
        let dt_cpu = cpu.step().unwrap().dt;
        gpu.step(&ctx, 1);
        let dt_gpu = gpu.read_state(&ctx).dt();
        assert!((dt_cpu - dt_gpu).abs() <= 1e-6 * dt_cpu, "dt {dt_cpu} (CPU) vs {dt_gpu} (GPU)");
        dts.push((dt_cpu, scene.sph.courant * h_min / collider.surface_speed().max(1e-30)));
    }
    println!("time step: still ball {:.3e} s, ball at 20 m/s surface speed {:.3e} s (C h_min / 20 = {:.3e} s)", dts[0].0, dts[1].0, dts[1].1);
    assert!(dts[1].0 <= dts[1].1 * (1.0 + 1e-6), "the fast collider's step {} exceeds C h_min / v {}", dts[1].0, dts[1].1);
    assert!(dts[1].0 < 0.5 * dts[0].0, "the collider's speed did not shorten the step: {dts:?}");
}
