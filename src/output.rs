//! Writers for the headless runner's outputs: `stats.csv` and `particles_<step>.ply`.

use std::io::{self, Write};

use crate::particle::Particle;
use crate::stats::FluidStats;

/// Header line of `stats.csv` (the columns of [`write_stats_row`]). The last three, added with
/// the DFSPH solver: `real_time_factor` (simulated over wall-clock seconds since the run started),
/// `solver_iterations` (the constant-density solve's iterations of the step; 0 under WCSPH) and
/// `density_error` ([`FluidStats::density_error`]). Then `divergence_iterations` (the divergence
/// solve's iterations of the step; 0 under WCSPH) and `unconverged_solves` (the run's total, see
/// [`FluidStats::unconverged_solves`]). Then `removed_mass` (kg the drains removed since the
/// start, [`FluidStats::removed_mass`]: `mass + removed_mass` is what was there and poured).
pub const STATS_HEADER: &str = "step,time,particles,surface,inner,splits,merges,suppressed_splits,rho_min,rho_avg,rho_max,v_max,mass,px,py,pz,kinetic_energy,wall_ms,real_time_factor,solver_iterations,density_error,divergence_iterations,unconverged_solves,removed_mass";

/// Writes one `stats.csv` row.
pub fn write_stats_row(out: &mut impl Write, s: &FluidStats) -> io::Result<()> {
    writeln!(
        out,
        "{},{:.6},{},{},{},{},{},{},{:.3},{:.3},{:.3},{:.5},{:.9e},{:.6e},{:.6e},{:.6e},{:.6e},{:.3},{:.6},{},{:.3e},{},{},{:.9e}",
        s.step,
        s.time,
        s.particles,
        s.surface,
        s.inner,
        s.splits,
        s.merges,
        s.suppressed_splits,
        s.rho_min,
        s.rho_avg,
        s.rho_max,
        s.v_max,
        s.mass,
        s.momentum.x,
        s.momentum.y,
        s.momentum.z,
        s.kinetic_energy,
        s.wall_ms,
        s.real_time_factor,
        s.solver_iterations,
        s.density_error,
        s.divergence_iterations,
        s.unconverged_solves,
        s.removed_mass
    )
}

/// Writes particles as an ASCII PLY point cloud with the properties
/// `x y z vx vy vz mass density h flags`.
pub fn write_ply(out: &mut impl Write, particles: &[Particle]) -> io::Result<()> {
    writeln!(out, "ply\nformat ascii 1.0\ncomment bevy_adaptive_sph particle snapshot")?;
    writeln!(out, "element vertex {}", particles.len())?;
    for name in ["x", "y", "z", "vx", "vy", "vz", "mass", "density", "h"] {
        writeln!(out, "property float {name}")?;
    }
    writeln!(out, "property uint flags\nend_header")?;
    for p in particles {
        writeln!(
            out,
            "{} {} {} {} {} {} {:e} {} {} {}",
            p.position.x, p.position.y, p.position.z, p.velocity.x, p.velocity.y, p.velocity.z, p.mass, p.density, p.h, p.flags
        )?;
    }
    Ok(())
}

/// Reads back a PLY written by [`write_ply`] (for tests and tools).
pub fn read_ply(text: &str) -> Result<Vec<Particle>, String> {
    let (header, body) = text.split_once("end_header\n").ok_or("missing end_header")?;
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .ok_or("missing vertex count")?
        .trim()
        .parse()
        .map_err(|_| "bad vertex count")?;
    let mut out = Vec::with_capacity(count);
    for line in body.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 10 {
            return Err(format!("bad vertex line '{line}'"));
        }
        let v = |i: usize| f[i].parse::<f32>().map_err(|_| format!("bad number '{}'", f[i]));
        let mut p = Particle::new(
            bevy::math::Vec3::new(v(0)?, v(1)?, v(2)?),
            bevy::math::Vec3::new(v(3)?, v(4)?, v(5)?),
            v(6)?,
            v(7)?,
            v(8)?,
        );
        p.flags = f[9].parse().map_err(|_| "bad flags")?;
        out.push(p);
    }
    if out.len() != count {
        return Err(format!("expected {count} vertices, found {}", out.len()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::math::Vec3;

    #[test]
    fn ply_round_trip_is_exact() {
        let mut p = Particle::new(Vec3::new(0.1, 0.2, 0.3), Vec3::new(-1.5, 0.0, 2.25e-7), 1.25e-4, 1003.7, 0.0065);
        p.flags = 5;
        let ps = vec![p, Particle::new(Vec3::ONE, Vec3::ZERO, 1.0, 1000.0, 0.01)];
        let mut buf = Vec::new();
        write_ply(&mut buf, &ps).unwrap();
        let back = read_ply(std::str::from_utf8(&buf).unwrap()).unwrap();
        assert_eq!(back, ps);
    }

    #[test]
    fn stats_row_has_every_column() {
        let mut buf = Vec::new();
        write_stats_row(&mut buf, &FluidStats::default()).unwrap();
        let row = String::from_utf8(buf).unwrap();
        assert_eq!(row.trim().split(',').count(), STATS_HEADER.split(',').count());
    }
}
