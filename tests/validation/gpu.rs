//! GPU passes against their CPU twins on a real wgpu device (lavapipe here; tier 3 of docs/architecture.md), and
//! whole GPU steps against the reference solver.

use bevy_adaptive_sph::prelude::*;
use bevy_adaptive_sph::reference::merge::mass_and_momentum;
use bevy_adaptive_sph::sim::context::GpuContext;
use bevy_adaptive_sph::sim::engine::GpuSimulation;
use super::common::wcsph;

fn context() -> GpuContext {
    GpuContext::new().unwrap_or_else(|e| panic!("{e}"))
}

/// A dam break a few adaptive steps in, so that particles of several sizes, surface and inner
/// flags, and merged and split particles are all present.
fn evolved_solver(particles: u32, steps: u32) -> ReferenceSolver {
    let scene = wcsph(SceneDescription::dam_break(Some(particles)));
    let mut solver = ReferenceSolver::new(&scene).unwrap();
    for _ in 0..steps {
        solver.step().unwrap();
    }
    solver
}

fn gpu_for(ctx: &GpuContext, solver: &ReferenceSolver, capacity: u32) -> GpuSimulation {
    GpuSimulation::new(ctx, solver.domain(), solver.sph(), solver.adaptive(), solver.particles(), capacity).unwrap()
}

fn relative(a: f32, b: f32, scale: f32) -> f32 {
    (a - b).abs() / scale.max(1e-30)
}

#[test]
fn gpu_phases_match_the_reference() {
    let ctx = context();
    let mut cpu = evolved_solver(3000, 30);
    let gpu = gpu_for(&ctx, &cpu, 20_000);

    // Phase 1-2: bin + merge.
    let merge = cpu.merge_phase();
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    gpu.encode_merge_phase(&mut encoder);
    ctx.queue.submit([encoder.finish()]);
    let state = gpu.read_state(&ctx);
    assert_eq!(state.live as usize, cpu.particles().len(), "count after merge");
    assert_eq!(state.merged, merge.removed, "merged particles");
    let merged: Vec<Particle> = ctx.read_back(&gpu.particles[1], state.live as usize);
    for (g, c) in merged.iter().zip(cpu.particles()) {
        assert!((g.position - c.position).length() < 1e-6 && relative(g.mass, c.mass, c.mass) < 1e-5, "{g:?} vs {c:?}");
    }

    // Phase 3: time step, both gathers.
    cpu.interact_phase();
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    gpu.encode_interact_phase(&mut encoder);
    ctx.queue.submit([encoder.finish()]);
    let state = gpu.read_state(&ctx);
    let dt_cpu = cpu.stats().dt;
    assert!(relative(state.dt(), dt_cpu, dt_cpu) < 1e-5, "dt {} vs {dt_cpu}", state.dt());
    let inter = gpu.read_interactions(&ctx);
    let acc_scale = cpu.interactions().iter().map(|i| i.acceleration.length()).fold(0.0, f32::max);
    let rate_scale = cpu.interactions().iter().map(|i| i.density_rate.abs()).fold(0.0, f32::max);
    let (mut worst_acc, mut worst_rate) = (0.0f32, 0.0f32);
    for (k, (g, c)) in inter.iter().zip(cpu.interactions()).enumerate() {
        assert_eq!(g.neighbours, c.neighbours, "particle {k}: neighbour count");
        worst_acc = worst_acc.max((g.acceleration - c.acceleration).length() / acc_scale);
        worst_rate = worst_rate.max(relative(g.density_rate, c.density_rate, rate_scale));
        assert!((g.centre_offset - c.centre_offset).length() < 1e-4 * cpu.particles()[k].h, "particle {k}: {g:?} vs {c:?}");
        assert!(relative(g.neighbour_mass, c.neighbour_mass, c.neighbour_mass) < 1e-4, "particle {k}");
    }
    println!("interaction on the GPU vs the reference: worst acceleration error {worst_acc:e}, density rate {worst_rate:e} (of the largest)");
    assert!(worst_acc < 1e-4 && worst_rate < 1e-4);

    // Phase 4: update and split.
    cpu.update_phase();
    let split = cpu.split_phase();
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    gpu.encode_update_phase(&mut encoder);
    gpu.encode_split_phase(&mut encoder);
    ctx.queue.submit([encoder.finish()]);
    let state = gpu.read_state(&ctx);
    assert_eq!(state.splits, split.splits, "splits");
    assert_eq!(state.live as usize, cpu.particles().len(), "count after split");
    let out = gpu.read_particles(&ctx, 0);
    for (k, (g, c)) in out.iter().zip(cpu.particles()).enumerate() {
        assert_eq!(g.flags, c.flags, "particle {k}: flags");
        assert!((g.position - c.position).length() < 1e-5 * c.h.max(1e-3), "particle {k}: {g:?} vs {c:?}");
        assert!((g.velocity - c.velocity).length() < 1e-4, "particle {k}: {g:?} vs {c:?}");
        assert!(relative(g.density, c.density, c.density) < 1e-5 && relative(g.h, c.h, c.h) < 1e-5, "particle {k}: {g:?} vs {c:?}");
    }
}

#[test]
fn gpu_steps_track_the_reference() {
    let ctx = context();
    let mut cpu = evolved_solver(2500, 0);
    let mut gpu = gpu_for(&ctx, &cpu, 20_000);
    let (m0, _) = mass_and_momentum(cpu.particles());
    let mut worst_position = 0.0f32;
    for step in 1..=20 {
        if step == 11 {
            // A live parameter change reaches every GPU pass (merge cap, sigma, viscosity).
            let sph = SphParams { viscosity: 0.08, sigma: 1.25, ..cpu.sph().clone() };
            let adaptive = AdaptiveParams { max_mass: Some(1.2 * cpu.split_mass()), ..cpu.adaptive().clone() };
            cpu.set_params(sph.clone(), adaptive.clone()).unwrap();
            gpu.set_params(&ctx, cpu.domain(), &sph, &adaptive);
        }
        let stats = cpu.step().unwrap();
        gpu.step(&ctx, 1);
        let state = gpu.read_state(&ctx);
        assert_eq!(state.live, stats.particles, "step {step}: particle count");
        assert_eq!(state.splits, stats.splits, "step {step}: splits");
        assert_eq!(state.merged, stats.merges, "step {step}: merges");
        let g = gpu.read_particles(&ctx, 0);
        for (a, b) in g.iter().zip(cpu.particles()) {
            worst_position = worst_position.max((a.position - b.position).length() / b.h);
        }
    }
    let g = gpu.read_particles(&ctx, 0);
    // The surface list is the reference's, in index order.
    let list = gpu.read_surface_list(&ctx);
    let expect: Vec<[f32; 4]> = cpu
        .surface_indices()
        .iter()
        .map(|&i| {
            let p = g[i as usize];
            [p.position.x, p.position.y, p.position.z, p.h]
        })
        .collect();
    assert_eq!(list.len(), cpu.surface_indices().len(), "surface list length");
    assert_eq!(list, expect, "surface list entries");
    // The GPU statistics reduction agrees with FluidStats::measure.
    let gs = gpu.read_stats(&ctx).to_fluid_stats();
    let cs = FluidStats::measure(&g);
    assert_eq!((gs.particles, gs.surface, gs.inner), (cs.particles, cs.surface, cs.inner));
    assert_eq!((gs.rho_min, gs.rho_max, gs.v_max), (cs.rho_min, cs.rho_max, cs.v_max));
    assert!((gs.mass - cs.mass).abs() < 1e-5 * cs.mass && (gs.rho_avg - cs.rho_avg).abs() < 1e-3);
    assert!((gs.momentum - cs.momentum).length() < 1e-4 * cs.momentum.length().max(1e-6) + 1e-7);
    assert!((gs.kinetic_energy - cs.kinetic_energy).abs() < 1e-4 * cs.kinetic_energy);
    let (m_gpu, _) = mass_and_momentum(&g);
    let (m_cpu, _) = mass_and_momentum(cpu.particles());
    println!("20 adaptive steps: GPU and reference agree on counts; worst position difference {worst_position:e} h; mass {m_gpu} vs {m_cpu} (start {m0})");
    assert!((m_gpu - m_cpu).abs() <= 1e-6 * m_cpu);
    assert!(worst_position < 1e-3, "positions drifted apart: {worst_position} h");
}

/// Fixed sampling puts the particles in the binning's order every step
/// (`AdaptiveParams::reorder_fixed`, on by default), as the merge pass does in adaptive mode. From
/// a shuffled start: each step's output is the step's input in (bucket, voxel, index) order (the
/// reference's binning of the input), the GPU permutes exactly as the reference does (compared
/// particle by particle), and the particles are those of the same run without the reorder, in
/// another order (tracked through the permutations): nothing lost, duplicated or changed beyond
/// round-off.
#[test]
fn fixed_sampling_reorders_the_particles_like_the_reference() {
    use bevy_adaptive_sph::reference::bin::{bin, BucketGrid, MergeRule};
    let ctx = context();
    let mut scene = wcsph(SceneDescription::dam_break(Some(2000)));
    scene.adaptive.enabled = false;
    assert!(scene.adaptive.reorder_fixed, "on by default");
    let mut particles = scene.spawn_particles().unwrap();
    let n = particles.len();
    // A deterministic shuffle (Fisher-Yates, an LCG): the spawn order is already a lattice order.
    let mut s = 7u64;
    for i in (1..n).rev() {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        particles.swap(i, (s >> 33) as usize % (i + 1));
    }
    let mut cpu = ReferenceSolver::from_particles(scene.domain, scene.sph.clone(), scene.adaptive.clone(), particles.clone()).unwrap();
    let gpu = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 4096).unwrap();
    let kept_params = AdaptiveParams { reorder_fixed: false, ..scene.adaptive.clone() };
    let kept = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &kept_params, &particles, 4096).unwrap();
    let rule = MergeRule::new(&scene.adaptive, &scene.sph, &scene.domain);
    assert_eq!(rule.cap, 0.0, "nothing merges in fixed mode");
    // origin[i]: the starting index of the particle now in slot i.
    let mut origin: Vec<usize> = (0..n).collect();
    let (mut worst_twin, mut worst_kept, mut moved_slots) = (0.0f32, 0.0f32, 0usize);
    for step in 1..=10 {
        let before = cpu.particles().to_vec();
        let order = bin(&before, &BucketGrid::new(&scene.domain, n as u32), &rule).order;
        if step == 1 {
            moved_slots = order.iter().enumerate().filter(|&(i, &j)| i != j as usize).count();
        }
        cpu.step().unwrap();
        gpu.step(&ctx, 1);
        kept.step(&ctx, 1);
        origin = order.iter().map(|&j| origin[j as usize]).collect();
        let after = cpu.particles();
        assert_eq!(after.len(), n, "step {step}: fixed sampling keeps the count");
        for (i, (a, &j)) in after.iter().zip(&order).enumerate() {
            let d = (a.position - before[j as usize].position).length() / a.h;
            assert!(d < 0.1, "step {step}: slot {i} holds a particle {d} h from input particle {j}: not the binning's order");
        }
        let g = gpu.read_particles(&ctx, 0);
        let k = kept.read_particles(&ctx, 0);
        assert_eq!((g.len(), k.len()), (n, n), "step {step}: counts");
        for (i, (a, b)) in g.iter().zip(after).enumerate() {
            let d = (a.position - b.position).length() / b.h;
            worst_twin = worst_twin.max(d);
            assert!(d < 1e-3, "step {step}: slot {i} holds a particle {d} h from the reference's: another order");
        }
        for (a, &o) in g.iter().zip(&origin) {
            worst_kept = worst_kept.max((a.position - k[o].position).length() / a.h);
        }
    }
    let (gs, ks) = (gpu.read_stats(&ctx).to_fluid_stats(), kept.read_stats(&ctx).to_fluid_stats());
    println!(
        "10 fixed steps from a shuffled start ({n} particles): the first step moved {moved_slots} slots; GPU vs reference worst {worst_twin:e} h; reordered vs kept order worst {worst_kept:e} h; \
         rho_avg {} vs {}, kinetic energy {} vs {}",
        gs.rho_avg, ks.rho_avg, gs.kinetic_energy, ks.kinetic_energy
    );
    assert!(moved_slots > n / 2, "the shuffled start must be reordered: {moved_slots} of {n} slots moved");
    assert!(worst_twin < 1e-3, "the GPU's order or positions differ from the reference's: {worst_twin} h");
    assert!(worst_kept < 1e-3, "the reordered run is not the kept-order run: {worst_kept} h");
    assert_eq!(gs.particles, ks.particles);
    assert!((gs.mass - ks.mass).abs() <= 1e-6 * ks.mass, "mass {} vs {}", gs.mass, ks.mass);
    assert!((gs.rho_avg - ks.rho_avg).abs() < 1e-3 && (gs.kinetic_energy - ks.kinetic_energy).abs() < 1e-3 * ks.kinetic_energy);
}

#[test]
fn capacity_suppresses_splits_and_growing_keeps_every_particle() {
    // In both precisions: growth copies whole records, whatever their size.
    for precision in [Precision::Fp32, Precision::Fp16] {
        capacity_and_growth(context().with_precision(precision));
    }
}

fn capacity_and_growth(ctx: GpuContext) {
    let cpu = evolved_solver(2000, 0);
    let gpu = gpu_for(&ctx, &cpu, 2300);
    gpu.step(&ctx, 3);
    let state = gpu.read_state(&ctx);
    assert!(state.live <= 2300, "capacity exceeded: {}", state.live);
    assert!(state.suppressed > 0, "the capacity never bound");
    let before = gpu.read_particles(&ctx, 0);
    let (m0, p0) = mass_and_momentum(&before);
    let grown = gpu.grow(&ctx, cpu.domain(), cpu.sph(), cpu.adaptive(), 8000).unwrap();
    assert_eq!(grown.capacity, 8000);
    assert_eq!(grown.read_state(&ctx), state, "the step state moves over unchanged");
    assert_eq!(grown.read_particles(&ctx, 0), before, "every particle moves over unchanged");
    grown.step(&ctx, 2);
    let after = grown.read_state(&ctx);
    assert!(after.live > state.live, "the grown buffers take the suppressed splits");
    assert_eq!(after.step, state.step + 2);
    let (m1, _) = mass_and_momentum(&grown.read_particles(&ctx, 0));
    println!("{}: capacity 2300: {} splits suppressed; grown to 8000: {} -> {} particles", ctx.precision(), state.suppressed, state.live, after.live);
    assert!((m1 - m0).abs() < 1e-6 * m0);
    let _ = p0;
}

#[test]
fn emitters_pour_layers_on_the_gpu_within_the_capacity() {
    // In both precisions: the emitter writes its layers through the records' store.
    for precision in [Precision::Fp32, Precision::Fp16] {
        emitters_pour(context().with_precision(precision));
    }
}

fn emitters_pour(ctx: GpuContext) {
    use bevy::math::Vec3;
    use bevy_adaptive_sph::sim::emit::GpuEmitterPass;
    let mut scene = wcsph(SceneDescription::dam_break(Some(1500)));
    scene.adaptive.enabled = false; // the count then changes by emission only
    let particles = scene.spawn_particles().unwrap();
    let n0 = particles.len() as u32;
    let dx = scene.blocks[0].spacing();
    let a = SceneDescription::DAM_BREAK_A;
    let emitter = FluidEmitter { position: Vec3::new(4.0 * a, 2.0 * a, 0.25 * a), velocity: Vec3::new(0.0, -2.0, 0.0), radius: 1.6 * dx, spacing: dx, limit: 0 };
    emitter.validate(&scene.domain).unwrap();
    let layer = emitter.layer_offsets().len() as u32;
    // Room for three layers and a half: the fourth must be suppressed, nothing overwritten.
    let capacity = n0 + 3 * layer + layer / 2;
    let mut sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, capacity).unwrap();
    sim.set_emitters(&ctx, &[emitter], &scene.sph).unwrap();
    let period = dx / 2.0;
    let m_e = GpuEmitterPass::new(&ctx, &emitter, &scene.sph, true, &sim.state, &sim.particles[0]).unwrap().mass;
    // The CPU's account of the rule: a layer at the start of each step whose start time has
    // reached the next emission time.
    let (mut next, mut time, mut layers, mut suppressed_seen) = (0.0f64, 0.0f64, 0u32, false);
    for _ in 0..120 {
        if time >= next {
            next += period as f64;
            if n0 + (layers + 1) * layer <= capacity {
                layers += 1;
            }
        }
        sim.step(&ctx, 1);
        let state = sim.read_state(&ctx);
        time += state.dt() as f64;
        assert_eq!(state.live, n0 + layers * layer, "live count at t = {time}");
        suppressed_seen |= state.emit_suppressed > 0 && state.suppressed >= state.emit_suppressed;
    }
    let stats = sim.read_stats(&ctx).to_fluid_stats();
    let m0: f64 = particles.iter().map(|p| p.mass as f64).sum();
    let expected = m0 + (layers * layer) as f64 * m_e as f64;
    println!("{}: emitter: {layer} particles per layer, {layers} layers in {time:.4} s (capacity for 3), mass {} vs {expected}", ctx.precision(), stats.mass);
    assert_eq!(layers, 3, "the capacity bounds the emission");
    assert!(suppressed_seen, "a layer without room is counted as suppressed");
    assert!((stats.mass - expected).abs() < 1e-5 * expected, "mass {} vs {expected}", stats.mass);
    let all = sim.read_particles(&ctx, 0);
    assert!(all.iter().all(|p| p.position.is_finite() && scene.domain.contains(p.position)), "an emitted particle left the domain");
    let falling = all.iter().filter(|p| p.position.x > 3.0 * a && p.velocity.y < -1.0).count() as u32;
    assert!(falling >= layer, "the emitted water does not fall: {falling}");
}

/// A dam-break block in tanks of 1x, 8x and 64x the volume: the GPU allocates the same buffers
/// (nothing is proportional to the domain) and the step counts agree exactly.
#[test]
fn the_domain_size_costs_no_memory() {
    use bevy_adaptive_sph::render::grid::{RenderGrid, RenderGridPlan};
    use bevy_adaptive_sph::render::reference::CpuRenderGrid;
    let ctx = context();
    let metaball = MetaballParams::default();
    let (mut bytes, mut render_bytes, mut counts, mut cells) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for scale in [1.0f32, 2.0, 4.0, 16.0] {
        let mut scene = wcsph(SceneDescription::dam_break(Some(3000)));
        scene.domain.max = scene.domain.min + scene.domain.extent() * scale;
        let particles = scene.spawn_particles().unwrap();
        let before = ctx.bytes_allocated();
        let sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 16_384).unwrap();
        bytes.push(ctx.bytes_allocated() - before);
        sim.step(&ctx, 5);
        let state = sim.read_state(&ctx);
        counts.push((state.live, state.step));
        // The render grid: the same cells (sized by the metaballs, not the box) and the same bytes.
        let plan = RenderGridPlan::new(&scene.domain, particles.iter().map(|p| p.h).fold(0.0, f32::max), metaball.c1);
        let before = ctx.bytes_allocated();
        let grid = RenderGrid::new(&ctx, &sim, &plan, &metaball).unwrap();
        render_bytes.push(ctx.bytes_allocated() - before);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        grid.encode(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let (items, dropped, _) = grid.read_counts(&ctx);
        let (starts, entries) = grid.read_cells(&ctx);
        assert!(items > 0 && dropped == 0 && entries.len() >= items as usize, "render grid at scale {scale}: {items} items, {dropped} dropped");
        // The hashed build against its CPU twin, bucket by bucket, and the items' box.
        let cpu = CpuRenderGrid::build(grid.uniform, grid.read_items(&ctx));
        assert_eq!(starts, cpu.starts, "bucket starts differ from the CPU twin at scale {scale}");
        for k in 0..cpu.grid.buckets as usize {
            let mut g = entries[starts[k] as usize..starts[k + 1] as usize].to_vec();
            let mut c = cpu.entries[cpu.starts[k] as usize..cpu.starts[k + 1] as usize].to_vec();
            g.sort_unstable();
            c.sort_unstable();
            assert_eq!(g, c, "bucket {k} at scale {scale}");
        }
        assert_eq!(grid.read_bounds(&ctx), cpu.bounds, "the items' box at scale {scale}");
        cells.push((plan.cell, plan.dims));
    }
    println!(
        "GPU buffers for the tank, 8x, 64x and 4096x its volume: simulation {bytes:?} bytes, render grid {render_bytes:?} bytes \
         (cells {cells:?}); (live, steps) {counts:?}"
    );
    assert!(bytes.iter().all(|&b| b == bytes[0]), "buffers grew with the domain: {bytes:?}");
    // Its table is the smaller of the box's cells and the capacity's buckets: it stops growing
    // once the box has more cells than the capacity has buckets (64x and 4096x here).
    let n = render_bytes.len();
    assert!(render_bytes.windows(2).all(|w| w[0] <= w[1]) && render_bytes[n - 1] == render_bytes[n - 2], "the render grid grew with the domain: {render_bytes:?}");
    assert!(cells.iter().all(|c| c.0 == cells[0].0), "the render cells changed size with the domain: {cells:?}");
    assert!(counts.iter().all(|c| c.1 == 5 && c.0 > 0), "{counts:?}");
}

/// A game level's box, 20 m x 5 m x 20 m, holding a 1 m^3 block at 2 cm spacing (125,000
/// particles, 2.5 x 10^10 bucket voxels of 8 mm): accepted, and it steps on the GPU with every
/// particle accounted for.
#[test]
fn a_level_sized_box_is_accepted_and_steps() {
    let ctx = context();
    let mut scene = wcsph(SceneDescription::dam_break(None));
    scene.domain.max = bevy::math::Vec3::new(20.0, 5.0, 20.0);
    scene.domain.cell_size = 0.008;
    scene.blocks[0].min = bevy::math::Vec3::ZERO;
    scene.blocks[0].max = bevy::math::Vec3::ONE;
    scene.blocks[0].sampling = BlockSampling::Spacing(0.02);
    scene.validate().unwrap();
    let particles = scene.spawn_particles().unwrap();
    assert_eq!(particles.len(), 125_000);
    let (m0, _) = mass_and_momentum(&particles);
    let sim = GpuSimulation::new(&ctx, &scene.domain, &scene.sph, &scene.adaptive, &particles, 262_144).unwrap();
    sim.step(&ctx, 2);
    let state = sim.read_state(&ctx);
    assert_eq!(state.step, 2);
    let after = sim.read_particles(&ctx, 0);
    let (m1, _) = mass_and_momentum(&after);
    assert!(((m1 - m0) / m0).abs() < 1e-5, "mass {m0} -> {m1}");
    assert!(after.iter().all(|p| p.is_finite() && scene.domain.contains(p.position)), "a particle left the level or is not finite");
}

/// Issue 37: a particle with a non-finite field is counted apart by the statistics (on both
/// backends' measures) and left out of their figures, and the plugin's checkpoint keeps the last
/// good state while the statistics are healthy and puts it back when they find a fault (a NaN,
/// or a particle faster than `SphParams::max_speed`).
#[test]
fn a_fault_is_counted_and_the_checkpoint_puts_the_last_good_state_back() {
    let ctx = context();
    assert_eq!(ctx.precision().particle_bytes(), std::mem::size_of::<Particle>() as u64, "the test writes FP32 records");
    let cpu = evolved_solver(2000, 5);
    let mut gpu = gpu_for(&ctx, &cpu, 8000);
    gpu.step(&ctx, 3);
    let stats_and_checkpoint = |gpu: &GpuSimulation| {
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu.encode_stats(&mut encoder);
        gpu.encode_checkpoint(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        gpu.read_stats(&ctx)
    };
    assert_eq!(gpu.read_stats(&ctx).faults, 0);
    gpu.enable_checkpoint(&ctx, cpu.sph()).unwrap();
    assert!(gpu.checkpoint_bytes() >= 8000 * std::mem::size_of::<Particle>() as u64);
    // Healthy: the checkpoint takes the present state.
    assert_eq!(stats_and_checkpoint(&gpu).faults, 0);
    let good = gpu.read_particles(&ctx, 0);
    let good_state = gpu.read_state(&ctx);
    gpu.step(&ctx, 2);
    assert_eq!(gpu.read_state(&ctx).step, good_state.step + 2);

    // One particle's velocity becomes NaN.
    let n = gpu.read_state(&ctx).live as usize;
    let k = n / 2;
    let at = (k * std::mem::size_of::<Particle>() + std::mem::offset_of!(Particle, velocity)) as u64;
    ctx.queue.write_buffer(&gpu.particles[0], at, bytemuck::bytes_of(&[f32::NAN, 0.0, 0.0]));
    let faulty = gpu.read_particles(&ctx, 0);
    let cpu_measure = FluidStats::measure(&faulty);
    assert_eq!(cpu_measure.non_finite, 1);
    assert!(cpu_measure.rho_avg.is_finite() && cpu_measure.v_max.is_finite(), "{cpu_measure:?}");
    let stats = gpu.read_stats(&ctx);
    assert_eq!((stats.faults, stats.particles as usize), (1, n));
    let fluid = stats.to_fluid_stats();
    assert!(fluid.rho_avg.is_finite() && fluid.v_max.is_finite(), "{fluid:?}");
    assert!((fluid.rho_avg - cpu_measure.rho_avg).abs() < 1e-3 * fluid.rho_avg, "{} vs {}", fluid.rho_avg, cpu_measure.rho_avg);
    let reason = fluid.fault(cpu.sph().max_speed).expect("a fault");
    assert!(reason.contains("non-finite value in 1 of"), "{reason}");

    // The checkpoint's passes see the fault and put the last good state back, bit for bit.
    stats_and_checkpoint(&gpu);
    let restored = gpu.read_particles(&ctx, 0);
    assert_eq!(gpu.read_state(&ctx).step, good_state.step);
    assert_eq!(restored.len(), good.len());
    assert!(restored.iter().zip(&good).all(|(a, b)| bytemuck::bytes_of(a) == bytemuck::bytes_of(b)), "the restored particles differ");
    assert_eq!(gpu.read_stats(&ctx).faults, 0);

    // A runaway: healthy steps, then a speed limit below the flow's speed puts the state back too.
    gpu.step(&ctx, 2);
    let speed = gpu.read_stats(&ctx).v_max;
    assert!(speed > 0.0 && FluidStats { v_max: speed, ..Default::default() }.fault(0.5 * speed).is_some());
    gpu.set_checkpoint_control(&ctx, 0.5 * speed, false);
    stats_and_checkpoint(&gpu);
    assert_eq!(gpu.read_state(&ctx).step, good_state.step, "a runaway restores");
    // A forced restore with healthy statistics, under the default limit.
    gpu.set_checkpoint_control(&ctx, cpu.sph().max_speed, false);
    gpu.step(&ctx, 1);
    stats_and_checkpoint(&gpu);
    assert_eq!(gpu.read_state(&ctx).step, good_state.step + 1, "healthy: kept");
    gpu.step(&ctx, 1);
    gpu.set_checkpoint_control(&ctx, cpu.sph().max_speed, true);
    stats_and_checkpoint(&gpu);
    assert_eq!(gpu.read_state(&ctx).step, good_state.step + 1, "forced: put back");
}
