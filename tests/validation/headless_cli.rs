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
fn bad_arguments_exit_non_zero_with_one_line() {
    let cases: [&[&str]; 8] = [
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
