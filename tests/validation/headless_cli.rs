//! The headless runner's command line: outputs on a short run, one-line errors on bad arguments.

use std::path::PathBuf;
use std::process::Command;

use bevy_adaptive_sph::output::{read_ply, STATS_HEADER};

/// The `headless` example binary that `cargo test` builds next to this test binary.
fn headless() -> Command {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let bin = dir.join("examples").join(format!("headless{}", std::env::consts::EXE_SUFFIX));
    assert!(bin.exists(), "{} not built (cargo test builds the examples)", bin.display());
    Command::new(bin)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sph-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn short_cpu_run_writes_stats_and_snapshots() {
    let out = temp_dir("run");
    let status = headless()
        .args(["--scene", "dam_break", "--backend", "cpu", "--particles", "1000", "--adaptive", "on", "--steps", "12"])
        .args(["--snapshot-every", "5", "--set", "viscosity=0.06", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    // The summary names the real-time factor: simulated seconds per wall second.
    let stdout = String::from_utf8_lossy(&status.stdout);
    let rtf: f64 = stdout
        .split("real time x ")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no real-time factor in the summary: {stdout}"));
    assert!(rtf > 0.0 && rtf.is_finite(), "{stdout}");
    // No --solver: the crate's default solver, DFSPH.
    assert!(stdout.contains("solver dfsph"), "the default solver is not DFSPH: {stdout}");
    let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(STATS_HEADER));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 13, "a row for step 0 and each of 12 steps");
    assert!(rows[12].starts_with("12,"));
    for step in [0, 5, 10, 12] {
        let ply = std::fs::read_to_string(out.join(format!("particles_{step:06}.ply"))).unwrap();
        let particles = read_ply(&ply).unwrap();
        assert!(particles.len() > 500);
    }
    let scene = std::fs::read_to_string(out.join("scene.ron")).unwrap();
    assert!(scene.contains("viscosity: 0.06"), "the --set value is recorded");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_dfsph_run_reports_its_solver_columns_on_both_backends() {
    for backend in ["cpu", "gpu"] {
        let out = temp_dir(&format!("dfsph-{backend}"));
        let status = headless()
            .args(["--scene", "dam_break", "--backend", backend, "--solver", "dfsph", "--particles", "1000", "--steps", "6", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(status.status.success(), "{backend}: {}", String::from_utf8_lossy(&status.stderr));
        let stdout = String::from_utf8_lossy(&status.stdout);
        assert!(stdout.contains("solver dfsph (last step:"), "{backend}: {stdout}");
        let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        // The new columns come after the existing ones, which keep their names and order.
        assert_eq!(header[..18].join(","), "step,time,particles,surface,inner,splits,merges,suppressed_splits,rho_min,rho_avg,rho_max,v_max,mass,px,py,pz,kinetic_energy,wall_ms");
        assert_eq!(header[18..], ["real_time_factor", "solver_iterations", "density_error", "divergence_iterations", "unconverged_solves", "removed_mass"]);
        let last: Vec<f64> = csv.lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
        assert!(last[18] > 0.0 && last[18].is_finite(), "{backend}: real_time_factor {}", last[18]);
        assert!(last[19] >= 2.0, "{backend}: the density solve runs at least two iterations: {}", last[19]);
        assert!((0.0..0.01).contains(&last[20]), "{backend}: density error {}", last[20]);
        assert!(last[21] >= 1.0, "{backend}: the divergence solve runs at least one iteration: {}", last[21]);
        assert_eq!(last[22], 0.0, "{backend}: unconverged solves");
        // A DFSPH step is far longer than the weakly compressible one (0.08-0.13 ms here).
        assert!(last[1] / last[0] > 5e-4, "{backend}: mean dt {} s", last[1] / last[0]);
        let scene = std::fs::read_to_string(out.join("scene.ron")).unwrap();
        assert!(scene.contains("solver: Dfsph"), "the solver is recorded in scene.ron");
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn an_interrupted_run_keeps_its_rows_and_whole_snapshots() {
    // A run far longer than the test: kill it once rows have appeared, as a time limit would.
    let out = temp_dir("interrupted");
    let mut child = headless()
        .args(["--scene", "dam_break", "--backend", "cpu", "--particles", "1000", "--adaptive", "off", "--steps", "1000000"])
        .args(["--snapshot-every", "3", "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let csv_path = out.join("stats.csv");
    let start = std::time::Instant::now();
    let rows = loop {
        let rows = std::fs::read_to_string(&csv_path).map(|s| s.lines().count().saturating_sub(1)).unwrap_or(0);
        if rows >= 20 || start.elapsed().as_secs() > 120 {
            break rows;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(rows >= 20, "stats.csv must grow while the run goes: {rows} rows after {:?}", start.elapsed());
    // Every row is whole (a line-buffered writer never leaves half a row behind).
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    assert!(csv.ends_with('\n'));
    for (i, line) in csv.lines().skip(1).enumerate() {
        assert!(line.starts_with(&format!("{i},")) && line.split(',').count() == STATS_HEADER.split(',').count(), "row {i}: {line}");
    }
    // Every snapshot under its final name is complete (fixed sampling: all hold the first count).
    let first = read_ply(&std::fs::read_to_string(out.join("particles_000000.ply")).unwrap()).unwrap().len();
    assert!(first > 500);
    let mut snapshots = 0;
    for entry in std::fs::read_dir(&out).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("particles_") {
            let ply = std::fs::read_to_string(&path).unwrap();
            assert_eq!(read_ply(&ply).unwrap_or_else(|e| panic!("{name}: {e}")).len(), first, "{name}");
            snapshots += 1;
        }
    }
    assert!(snapshots >= 6, "snapshots every 3 steps: {snapshots}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_arguments_exit_non_zero_with_one_line() {
    let cases: [&[&str]; 19] = [
        &["--solver", "pcisph"],
        &["--precision", "fp8"],
        &["--precision", "fp16", "--backend", "cpu"],
        &["--backend", "cpu", "--solver", "dfsph", "--set", "solver_tolerance=0"],
        &["--backend", "cpu", "--solver", "dfsph", "--set", "solver_max_iterations=0"],
        &["--solver", "dfsph", "--set", "divergence_tolerance=nan"],
        &["--debug-view"],
        &["--render-every", "0"],
        &["--render-every", "5", "--size", "10x10"],
        &["--render-every", "5", "--backend", "cpu"],
        &["--render-every", "5", "--camera", "1,2,3"],
        &["--particles", "abc"],
        &["--backend", "quantum"],
        &["--adaptive", "maybe"],
        &["--time", "1", "--steps", "5"],
        &["--scene", "no_such_scene"],
        &["--set", "sph.speed_of_sound=-1"],
        &["--set", "no_such_param=1"],
        &["--bogus"],
    ];
    for args in cases {
        let out = headless().args(args).args(["--out"]).arg(temp_dir("bad")).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
    }
}

#[test]
fn a_scene_with_colliders_runs_on_both_backends_and_is_refused_with_the_weakly_compressible_solver() {
    let dir = temp_dir("colliders");
    std::fs::create_dir_all(&dir).unwrap();
    let mut scene = bevy_adaptive_sph::scene::SceneDescription::hydrostatic(Some(500));
    scene.colliders.push(bevy_adaptive_sph::collider::PosedCollider::fixed(
        bevy_adaptive_sph::collider::ColliderShape::Sphere { radius: 0.03 },
        bevy::math::Vec3::new(0.1, 0.05, 0.025),
    ));
    let file = dir.join("box.ron");
    scene.save(&file).unwrap();
    // The same steps on both backends: the particle counts of every row agree.
    let mut counts = Vec::new();
    for backend in ["gpu", "cpu"] {
        let run = headless().args(["--backend", backend, "--steps", "3", "--scene"]).arg(&file).args(["--out"]).arg(dir.join(backend)).output().unwrap();
        assert!(run.status.success(), "{backend}: {}", String::from_utf8_lossy(&run.stderr));
        let recorded = std::fs::read_to_string(dir.join(backend).join("scene.ron")).unwrap();
        assert!(recorded.contains("Sphere") && recorded.contains("colliders"), "{backend}: scene.ron records the colliders: {recorded}");
        let csv = std::fs::read_to_string(dir.join(backend).join("stats.csv")).unwrap();
        counts.push(csv.lines().skip(1).map(|l| l.split(',').nth(2).unwrap_or("").to_string()).collect::<Vec<_>>());
    }
    assert_eq!(counts[0], counts[1], "particle counts, GPU vs CPU");
    assert_eq!(counts[0].len(), 4);
    // The weakly compressible solver does not read colliders: one line saying so, on both.
    for backend in ["gpu", "cpu"] {
        let run = headless().args(["--backend", backend, "--solver", "wcsph", "--steps", "2", "--scene"]).arg(&file).args(["--out"]).arg(dir.join("wcsph")).output().unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{backend}: WCSPH must refuse colliders: {stderr}");
        assert!(stderr.trim().lines().count() == 1 && stderr.starts_with("error: ") && stderr.to_lowercase().contains("dfsph"), "{backend}: {stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scene file with an emitter and drains runs on both backends with the same counts; stats.csv's
/// `removed_mass` column rises, and `mass + removed_mass` stays what was there plus what was poured.
/// A drain that overlaps the emitter is refused in one line.
#[test]
fn a_scene_with_an_emitter_and_drains_runs_on_both_backends() {
    use bevy::math::Vec3;
    use bevy_adaptive_sph::prelude::{FluidDrain, FluidEmitter, SceneDescription};
    let dir = temp_dir("drains");
    std::fs::create_dir_all(&dir).unwrap();
    let mut scene = SceneDescription::dam_break(Some(600));
    let a = SceneDescription::DAM_BREAK_A;
    let dx = scene.blocks[0].spacing();
    scene.emitters.push(FluidEmitter::new(Vec3::new(3.0 * a, 2.2 * a, 0.25 * a), Vec3::new(0.0, -1.5, 0.0), 1.6 * dx, dx));
    scene.drains.push(FluidDrain::sphere(Vec3::new(a, 2.0 * a, 0.25 * a), 0.45 * a));
    let file = dir.join("fountain.ron");
    scene.save(&file).unwrap();
    let column = |csv: &str, name: &str| -> Vec<String> {
        let index = STATS_HEADER.split(',').position(|c| c == name).unwrap();
        csv.lines().skip(1).map(|l| l.split(',').nth(index).unwrap_or("").to_string()).collect()
    };
    let mut counts = Vec::new();
    for backend in ["gpu", "cpu"] {
        let out = dir.join(backend);
        let run = headless().args(["--backend", backend, "--steps", "6", "--scene"]).arg(&file).args(["--out"]).arg(&out).output().unwrap();
        assert!(run.status.success(), "{backend}: {}", String::from_utf8_lossy(&run.stderr));
        let recorded = std::fs::read_to_string(out.join("scene.ron")).unwrap();
        assert!(recorded.contains("emitters") && recorded.contains("drains") && recorded.contains("Sphere"), "{backend}: scene.ron: {recorded}");
        // The summary's mass drift counts what was poured and drained.
        let stdout = String::from_utf8_lossy(&run.stdout);
        let drift: f64 = stdout.split("mass drift ").nth(1).and_then(|r| r.split(' ').next()).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{stdout}"));
        assert!(drift.abs() < 1e-5 && stdout.contains("kg poured") && stdout.contains("kg drained"), "{backend}: {stdout}");
        let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        assert_eq!(csv.lines().next().unwrap(), STATS_HEADER);
        let removed: Vec<f64> = column(&csv, "removed_mass").iter().map(|v| v.parse().unwrap()).collect();
        let mass: Vec<f64> = column(&csv, "mass").iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(removed[0], 0.0, "{backend}: nothing removed at the start");
        assert!(removed.last().unwrap() > &0.0 && removed.windows(2).all(|w| w[1] >= w[0]), "{backend}: removed mass {removed:?}");
        // Each step the nozzle adds at most a layer; what the drains take shows in removed_mass.
        let m_e = (scene.sph.rest_density * dx.powi(3)) as f64;
        let layer = scene.emitters[0].layer_offsets().len() as f64;
        for (i, (m, r)) in mass.iter().zip(&removed).enumerate() {
            let poured = (m + r - mass[0]) / (layer * m_e);
            assert!((poured - poured.round()).abs() < 1e-3 && poured.round() <= i as f64, "{backend} row {i}: {poured} layers poured");
        }
        counts.push(column(&csv, "particles"));
    }
    assert_eq!(counts[0], counts[1], "particle counts, GPU vs CPU");
    // A drain over the nozzle: one line naming both.
    scene.drains.push(FluidDrain::sphere(Vec3::new(3.0 * a, 2.0 * a, 0.25 * a), 0.3 * a));
    scene.save(&file).unwrap();
    let run = headless().args(["--backend", "cpu", "--steps", "2", "--scene"]).arg(&file).args(["--out"]).arg(dir.join("bad")).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && stderr.trim().lines().count() == 1 && stderr.contains("drain 1 overlaps emitter 0"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn gpu_backend_writes_the_same_outputs_as_the_cpu_backend() {
    let mut counts = Vec::new();
    for backend in ["gpu", "cpu"] {
        let out = temp_dir(&format!("backend-{backend}"));
        let run = headless()
            .args(["--scene", "dam_break", "--backend", backend, "--particles", "1500", "--steps", "15", "--snapshot-every", "15", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(run.status.success(), "{backend}: {}", String::from_utf8_lossy(&run.stderr));
        let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        let rows: Vec<Vec<String>> = csv.lines().skip(1).map(|l| l.split(',').map(str::to_string).collect()).collect();
        assert_eq!(rows.len(), 16, "{backend}: a row for step 0 and each of 15 steps");
        // step, particles, splits, merges, suppressed per row.
        counts.push(rows.iter().map(|r| (r[0].clone(), r[2].clone(), r[5].clone(), r[6].clone(), r[7].clone())).collect::<Vec<_>>());
        let ply = std::fs::read_to_string(out.join("particles_000015.ply")).unwrap();
        assert_eq!(read_ply(&ply).unwrap().len().to_string(), rows[15][2], "{backend}: snapshot size");
        let _ = std::fs::remove_dir_all(&out);
    }
    assert_eq!(counts[0], counts[1], "GPU and CPU backends disagree on particle, split or merge counts");
}

/// Decodes a PNG written by the runner: (width, height, RGBA bytes).
fn read_png(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[test]
fn rendering_runs_write_frames_and_the_same_statistics() {
    let mut counts = Vec::new();
    for render in [false, true] {
        let out = temp_dir(&format!("render-{render}"));
        let mut cmd = headless();
        cmd.args(["--scene", "dam_break", "--particles", "1500", "--steps", "10", "--out"]).arg(&out);
        if render {
            cmd.args(["--render-every", "5", "--size", "96x64"]);
        }
        let run = cmd.output().unwrap();
        assert!(run.status.success(), "render {render}: {}", String::from_utf8_lossy(&run.stderr));
        let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
        // step, particles, splits, merges per row.
        counts.push(rows.iter().map(|r| (r[0].to_string(), r[2].to_string(), r[5].to_string(), r[6].to_string())).collect::<Vec<_>>());
        if render {
            for step in [5, 10] {
                let (w, h, rgba) = read_png(&out.join(format!("frame_{step:06}.png")));
                assert_eq!((w, h), (96, 64));
                // The background is one colour; the floor and the water are not.
                let first = &rgba[..4];
                let other = rgba.chunks(4).filter(|p| *p != first).count();
                println!("frame {step}: {other} of {} pixels differ from the background", w * h);
                assert!(other > 100, "frame {step} is empty");
            }
            assert!(String::from_utf8_lossy(&run.stdout).contains("2 frames"));
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    assert_eq!(counts[0], counts[1], "the rendering run simulates differently");
}

/// `--precision fp16`: the GPU engine with half-precision records, alone and inside the Bevy app
/// (the `Precision` resource read by the plugin), simulating alike; frames drawn.
#[test]
fn fp16_runs_plain_and_rendered_with_the_same_statistics() {
    let mut counts = Vec::new();
    for render in [false, true] {
        let out = temp_dir(&format!("fp16-{render}"));
        let mut cmd = headless();
        cmd.args(["--scene", "dam_break", "--precision", "fp16", "--particles", "1500", "--steps", "10", "--out"]).arg(&out);
        if render {
            cmd.args(["--render-every", "10", "--size", "96x64"]);
        }
        let run = cmd.output().unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "render {render}: {stderr}");
        assert!(stderr.contains("fp16 records"), "render {render}: the progress header names the precision: {stderr}");
        let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 11);
        counts.push(rows.iter().map(|r| (r[0].to_string(), r[2].to_string(), r[5].to_string(), r[6].to_string())).collect::<Vec<_>>());
        if render {
            let (w, h, rgba) = read_png(&out.join("frame_000010.png"));
            let other = rgba.chunks(4).filter(|p| *p != &rgba[..4]).count();
            assert!(other > 100, "the fp16 frame is empty ({other} of {} pixels)", w * h);
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    assert_eq!(counts[0], counts[1], "the rendering run simulates differently in fp16");
}

/// An example binary that `cargo test` builds next to this test binary.
fn example(name: &str) -> Command {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let bin = dir.join("examples").join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(bin.exists(), "{} not built (cargo test builds the examples)", bin.display());
    Command::new(bin)
}

#[test]
fn the_minimal_example_runs_headless() {
    if let Err(e) = bevy_adaptive_sph::gpu::probe_adapter() {
        panic!("{e}");
    }
    let run = example("minimal").args(["--frames", "30"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    println!("{}", stdout.trim());
    assert!(run.status.success(), "minimal failed: {stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("Running") && stdout.contains("particles"), "{stdout}");
}

#[test]
fn the_pour_example_fills_the_basin_headless() {
    if let Err(e) = bevy_adaptive_sph::gpu::probe_adapter() {
        panic!("{e}");
    }
    let run = example("pour").args(["--frames", "40"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    println!("{}", stdout.trim());
    assert!(run.status.success(), "pour failed: {stdout}\n{}", String::from_utf8_lossy(&run.stderr));
}

/// The built-in `level` scene (stairs, pillar, a paddle swinging in simulated time, nozzle, drain
/// and two floating crates) runs on both backends with the same counts and the same crate tracks
/// (bodies.csv), and no particle is inside a solid or a crate at the end (the paddle taken where
/// the runner posed it).
#[test]
fn the_level_scene_runs_on_both_backends() {
    use bevy_adaptive_sph::prelude::SceneDescription;
    let dir = temp_dir("level");
    let (mut counts, mut tracks) = (Vec::new(), Vec::new());
    for backend in ["gpu", "cpu"] {
        let out = dir.join(backend);
        let run = headless().args(["--scene", "level", "--particles", "1500", "--steps", "8", "--backend", backend, "--out"]).arg(&out).output().unwrap();
        assert!(run.status.success(), "{backend}: {}", String::from_utf8_lossy(&run.stderr));
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(stdout.contains("kg poured"), "{backend}: {stdout}");
        let recorded = SceneDescription::load(&out.join("scene.ron")).unwrap();
        assert_eq!(recorded, SceneDescription::level(Some(1500)), "{backend}: scene.ron");
        let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        let time: f64 = csv.lines().last().unwrap().split(',').nth(1).unwrap().parse().unwrap();
        let particles = read_ply(&std::fs::read_to_string(out.join("particles_000008.ply")).unwrap()).unwrap();
        // The paddle was posed at the last step's start; a step moves it by under 1 mm.
        for c in recorded.colliders.iter().map(|c| c.at_time(time)) {
            let inside = particles.iter().filter(|p| c.distance(p.position).0 < -1e-3).count();
            assert_eq!(inside, 0, "{backend}: {inside} particles inside {:?} at {}", c.shape, c.translation);
        }
        counts.push(csv.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().to_string()).collect::<Vec<_>>());
        // The two crates (the scene's floating bodies), integrated after every step: their track
        // in bodies.csv (step, time, body, position, velocity, force), pushed up by the water
        // they start in, no particle inside them at the end.
        let rows: Vec<Vec<f64>> = std::fs::read_to_string(out.join("bodies.csv")).unwrap().lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
        assert_eq!(rows.len(), 2 * 8, "{backend}: a row per body and step");
        for (k, body) in recorded.bodies.iter().enumerate() {
            let last = rows.iter().rfind(|r| r[2] as usize == k).unwrap();
            let at = bevy::math::Vec3::new(last[3] as f32, last[4] as f32, last[5] as f32);
            assert!(last[10] > 0.0, "{backend}: the water pushes crate {k} up: {last:?}");
            let c = bevy_adaptive_sph::collider::PosedCollider { translation: at, ..body.collider.clone() };
            let inside = particles.iter().filter(|p| c.distance(p.position).0 < -1e-3).count();
            assert_eq!(inside, 0, "{backend}: {inside} particles inside crate {k} at {at}");
        }
        tracks.push(rows);
    }
    assert_eq!(counts[0], counts[1], "particle counts, GPU vs CPU");
    for (g, c) in tracks[0].iter().zip(&tracks[1]) {
        assert!((3..6).all(|i| (g[i] - c[i]).abs() < 1e-4), "crate track, GPU {g:?} vs CPU {c:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The `level` example headless: the nozzle pours, the drain removes, the paddle swings with the
/// fluid's time (and, with avian, the crates are coupled); it exits non-zero otherwise.
#[test]
fn the_level_example_runs_headless() {
    if let Err(e) = bevy_adaptive_sph::gpu::probe_adapter() {
        panic!("{e}");
    }
    // At most 60 frames: it exits as soon as the water has been drained and the paddle moved.
    let run = example("level").args(["--frames", "60"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    println!("{}", stdout.trim());
    assert!(run.status.success(), "level failed: {stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("(at most 60), Running"), "{stdout}");
}

/// Issue 37: a run that diverges stops with exit status 1 and a one-line reason on every backend
/// (the CPU reference refuses the step; the GPU paths find it in the statistics reduction), and
/// the rows before it are kept. Provoked as a runaway (`max_speed` below the dam break's speed,
/// under both solvers): every step's time step is bounded by the CFL condition, so no parameter
/// makes it far too large; the non-finite path is provoked in
/// `gpu::a_fault_is_counted_and_the_checkpoint_puts_the_last_good_state_back`.
#[test]
fn a_diverging_run_exits_non_zero_with_one_line_on_every_backend() {
    let provocations: [&[&str]; 2] = [&["--set", "sph.max_speed=0.3"], &["--solver", "wcsph", "--set", "sph.max_speed=0.3"]];
    for (k, extra) in provocations.iter().enumerate() {
        // "app": the GPU backend rendering, which runs the plugin in a headless app.
        for backend in ["cpu", "gpu", "app"] {
            let out = temp_dir(&format!("diverge-{k}-{backend}"));
            let backend_args: Vec<&str> = match backend {
                "app" => vec!["--backend", "gpu", "--render-every", "50", "--size", "64x36"],
                b => vec!["--backend", b],
            };
            let run = headless()
                .env("WGPU_ADAPTER_NAME", "llvmpipe")
                .args(["--scene", "dam_break", "--particles", "1500", "--adaptive", "off", "--time", "0.5"])
                .args(&backend_args)
                .args(*extra)
                .arg("--out")
                .arg(&out)
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&run.stderr);
            let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error: ")).collect();
            assert_eq!(run.status.code(), Some(1), "{extra:?} on {backend}: {stderr}");
            assert_eq!(errors.len(), 1, "{extra:?} on {backend}: {stderr}");
            let line = errors[0];
            assert!(line.contains("run away") && line.contains("max_speed = 0.3"), "{extra:?} on {backend}: {line}");
            println!("{backend} {extra:?}: {line}");
            let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
            assert!(csv.lines().count() >= 2, "the rows before the fault are kept");
            let _ = std::fs::remove_dir_all(&out);
        }
    }
}
