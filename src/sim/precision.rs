//! **Precision**: how the GPU buffers store the particle and interaction records (the paper's
//! FP16 mode, Table 2's last row).
//!
//! Every pass reads and writes those buffers through `load_particle` / `store_particle` and
//! `load_interaction` / `store_interaction` (`shaders/records_fp32.wgsl`,
//! `shaders/records_fp16.wgsl`), compiled in front of it by `sim/shader.rs`, so a pass works
//! on the same `Particle` and `Interaction` structs in registers whatever the storage.
//!
//! Under [`Precision::Fp16`] half precision (`pack2x16float`, no device feature: it runs on
//! lavapipe) holds what is recomputed every step or written once and read once: the smoothing
//! length `h` (Eq 3, every step), the pressure solver's warm start and the interaction record
//! (acceleration, Eq 8 offset, neighbour mass; the counts as `u16`; its density rate stays `f32`:
//! it passes the `f16` range at impacts). The flags share `h`'s word as a 16-bit integer.
//! Position, velocity, density and mass stay `f32`: they accumulate step after step (a velocity
//! rounded to `f16` after each step of 0.06-0.1 ms stalls a free fall at 2-4 m/s; an `f16`
//! density is 0.5 kg/m^3 coarse near 1000, 10% of the hydrostatic pressure at 0.2 m depth), and
//! the mass must stay exact through split and merge. The particle record shrinks from 48 to 40
//! bytes (it is read for every neighbour candidate), the interaction record from 48 to 28
//! (docs/architecture.md, "Precision"). Whole-record copies (the fixed-sampling copy, the merge's
//! pass-through) move records as they are, in either precision.
//!
//! The precision belongs to the [`super::context::GpuContext`] (its pipeline set is compiled for
//! it: [`super::context::GpuContext::with_precision`]); the CPU reference always computes in
//! `f32`. Readbacks ([`super::engine::GpuSimulation::read_particles`]) return plain
//! [`Particle`]s in both precisions.

use std::fmt;

use bevy::prelude::*;
use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

use crate::particle::{Interaction, Particle};

/// How the GPU stores particle attributes (see the [module docs](self)).
///
/// In an app it is a resource read **once**, when the plugin is finished (its pipeline set is
/// compiled for it): insert it before the app runs, e.g.
/// `app.insert_resource(Precision::Fp16).add_plugins(AdaptiveSphPlugins)`. A change after
/// start-up is logged and has no effect. Default: [`Precision::Fp32`].
#[derive(Resource, Reflect, Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[reflect(Resource, Default, Debug)]
pub enum Precision {
    /// Every attribute in `f32` (48-byte particle and interaction records). The default.
    #[default]
    Fp32,
    /// `h`, the warm start and most of the interaction record in `f16` (40- and 28-byte records).
    Fp16,
}

impl Precision {
    /// The name used on the command line and in the bench's JSON (`fp32`, `fp16`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Fp16 => "fp16",
        }
    }

    /// The WGSL of the storage records and their load/store functions.
    pub fn records_wgsl(self) -> &'static str {
        match self {
            Precision::Fp32 => include_str!("../../shaders/records_fp32.wgsl"),
            Precision::Fp16 => include_str!("../../shaders/records_fp16.wgsl"),
        }
    }

    /// Bytes of one particle record in the particle buffers.
    pub fn particle_bytes(self) -> u64 {
        match self {
            Precision::Fp32 => size_of::<Particle>() as u64,
            Precision::Fp16 => size_of::<PackedParticle>() as u64,
        }
    }

    /// Bytes of one interaction record.
    pub fn interaction_bytes(self) -> u64 {
        match self {
            Precision::Fp32 => size_of::<Interaction>() as u64,
            Precision::Fp16 => size_of::<PackedInteraction>() as u64,
        }
    }

    /// The bytes of `particles` as this precision stores them.
    pub fn pack_particles(self, particles: &[Particle]) -> Vec<u8> {
        match self {
            Precision::Fp32 => bytemuck::cast_slice(particles).to_vec(),
            Precision::Fp16 => {
                let packed: Vec<PackedParticle> = particles.iter().map(PackedParticle::from_particle).collect();
                bytemuck::cast_slice(&packed).to_vec()
            }
        }
    }

    /// The particles stored in `bytes` (whole records; a trailing partial record is ignored).
    pub fn unpack_particles(self, bytes: &[u8]) -> Vec<Particle> {
        let record = self.particle_bytes() as usize;
        bytes
            .chunks_exact(record)
            .map(|chunk| match self {
                Precision::Fp32 => bytemuck::pod_read_unaligned::<Particle>(chunk),
                Precision::Fp16 => bytemuck::pod_read_unaligned::<PackedParticle>(chunk).to_particle(),
            })
            .collect()
    }

    /// The interactions stored in `bytes` (whole records), like [`Precision::unpack_particles`].
    pub fn unpack_interactions(self, bytes: &[u8]) -> Vec<Interaction> {
        let record = self.interaction_bytes() as usize;
        bytes
            .chunks_exact(record)
            .map(|chunk| match self {
                Precision::Fp32 => bytemuck::pod_read_unaligned::<Interaction>(chunk),
                Precision::Fp16 => bytemuck::pod_read_unaligned::<PackedInteraction>(chunk).to_interaction(),
            })
            .collect()
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "fp32" => Ok(Precision::Fp32),
            "fp16" => Ok(Precision::Fp16),
            other => Err(format!("the precision must be fp32 or fp16, got '{other}'")),
        }
    }
}

// The flags share a word with `h` as its high 16 bits.
const _: () = assert!(crate::particle::ParticleFlags::MERGED < 1 << 16, "the FP16 record keeps the flags in 16 bits");

/// The largest finite `f16`; values beyond it are clamped before packing (as the WGSL does).
pub const HALF_MAX: f32 = 65504.0;

/// `x` rounded to the nearest `f16` (ties to even), as bits; clamped to [`HALF_MAX`] first, NaN
/// kept NaN. The CPU side of WGSL's `pack2x16float` after the clamp, to one ulp: WGSL leaves the
/// rounding direction of f32 -> f16 to the implementation.
pub fn f16_bits(x: f32) -> u16 {
    let x = if x.is_nan() { x } else { x.clamp(-HALF_MAX, HALF_MAX) };
    let b = x.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    let exp = ((b >> 23) & 0xff) as i32;
    let man = b & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7e00;
    }
    let e = exp - 127 + 15;
    if e <= 0 {
        // Below the normal f16 range: a subnormal m 2^-24 (or zero).
        if e < -10 {
            return sign;
        }
        let full = man | 0x80_0000;
        let shift = (14 - e) as u32;
        let m = full >> shift;
        let rest = full & ((1 << shift) - 1);
        let half = 1 << (shift - 1);
        let round = u32::from(rest > half || (rest == half && m & 1 == 1));
        return sign | (m + round) as u16;
    }
    let m = man >> 13;
    let rest = man & 0x1fff;
    let round = u32::from(rest > 0x1000 || (rest == 0x1000 && m & 1 == 1));
    // A carry out of the mantissa moves to the next exponent, as it should.
    sign | (((e as u32) << 10 | m) + round) as u16
}

/// The `f32` value of `f16` bits (exact).
pub fn f16_value(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    match exp {
        0 => sign * man as f32 * f32::powi(2.0, -24),
        0x1f if man == 0 => sign * f32::INFINITY,
        0x1f => f32::NAN,
        _ => f32::from_bits(u32::from(h & 0x8000) << 16 | (exp + 112) << 23 | man << 13),
    }
}

fn pack2(a: f32, b: f32) -> u32 {
    u32::from(f16_bits(a)) | u32::from(f16_bits(b)) << 16
}

fn unpack2(w: u32) -> [f32; 2] {
    [f16_value(w as u16), f16_value((w >> 16) as u16)]
}

/// The FP16 particle record (WGSL `ParticleRecord` in `shaders/records_fp16.wgsl`): 40 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PackedParticle {
    /// Position (m), `f32`.
    pub position: [f32; 3],
    /// Mass (kg), `f32`.
    pub mass: f32,
    /// Velocity (m/s), `f32`.
    pub velocity: [f32; 3],
    /// Density (kg/m^3), `f32`.
    pub density: f32,
    /// `h` as `f16` (low half) and the flags (high half).
    pub h_flags: u32,
    /// The warm start as two `f16`.
    pub warm_start: u32,
}

impl PackedParticle {
    /// `p` as the FP16 record stores it.
    pub fn from_particle(p: &Particle) -> Self {
        Self {
            position: p.position.to_array(),
            mass: p.mass,
            velocity: p.velocity.to_array(),
            density: p.density,
            h_flags: u32::from(f16_bits(p.h)) | p.flags << 16,
            warm_start: pack2(p.warm_start[0], p.warm_start[1]),
        }
    }

    /// The particle this record holds.
    pub fn to_particle(&self) -> Particle {
        Particle {
            position: Vec3::from_array(self.position),
            mass: self.mass,
            velocity: Vec3::from_array(self.velocity),
            density: self.density,
            h: f16_value(self.h_flags as u16),
            flags: self.h_flags >> 16,
            warm_start: unpack2(self.warm_start),
        }
    }
}

/// The FP16 interaction record (WGSL `InteractionRecord`): 28 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PackedInteraction {
    /// Acceleration x, y as `f16` (clamped at [`HALF_MAX`] m/s^2).
    pub acceleration_xy: u32,
    /// Acceleration z and the neighbour mass as `f16`.
    pub acceleration_z_neighbour_mass: u32,
    /// Eq 8 offset x, y as `f16`.
    pub centre_offset_xy: u32,
    /// Eq 8 offset z as `f16` (low half).
    pub centre_offset_z: u32,
    /// Density rate (kg/m^3/s), `f32`: it passes 65504 at impacts.
    pub density_rate: f32,
    /// Neighbours (low half) and candidates (high half), saturated at 65535.
    pub counts: u32,
    /// Table slots read.
    pub slots: u32,
}

impl PackedInteraction {
    /// The interaction this record holds.
    pub fn to_interaction(&self) -> Interaction {
        let [ax, ay] = unpack2(self.acceleration_xy);
        let [az, mass] = unpack2(self.acceleration_z_neighbour_mass);
        let [cx, cy] = unpack2(self.centre_offset_xy);
        let [cz, _] = unpack2(self.centre_offset_z);
        Interaction {
            acceleration: Vec3::new(ax, ay, az),
            density_rate: self.density_rate,
            centre_offset: Vec3::new(cx, cy, cz),
            neighbour_mass: mass,
            neighbours: self.counts & 0xffff,
            candidates: self.counts >> 16,
            slots: self.slots,
            _pad: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_conversion_rounds_to_nearest_even_and_round_trips() {
        // Every finite f16 survives f16 -> f32 -> f16.
        for h in 0..=u16::MAX {
            let v = f16_value(h);
            if v.is_finite() {
                assert_eq!(f16_bits(v), h, "{h:#06x} = {v}");
            }
        }
        assert_eq!(f16_bits(1.0), 0x3c00);
        assert_eq!(f16_bits(-2.0), 0xc000);
        assert_eq!(f16_bits(65504.0), 0x7bff);
        assert_eq!(f16_bits(1e9), 0x7bff, "clamped, not infinite");
        assert_eq!(f16_bits(f32::NEG_INFINITY), 0xfbff);
        assert!(f16_value(f16_bits(f32::NAN)).is_nan());
        // 1 + 2^-11 is half-way between 1 and 1 + 2^-10: ties to even (1); above it rounds up.
        assert_eq!(f16_bits(1.0 + f32::powi(2.0, -11)), 0x3c00);
        assert_eq!(f16_bits(1.0 + 3.0 * f32::powi(2.0, -11)), 0x3c02);
        assert_eq!(f16_bits(1.0 + f32::powi(2.0, -11) + f32::powi(2.0, -20)), 0x3c01);
        // Subnormals: 2^-24 is the smallest; half of it ties to zero (even).
        assert_eq!(f16_bits(f32::powi(2.0, -24)), 0x0001);
        assert_eq!(f16_bits(f32::powi(2.0, -25)), 0x0000);
        assert_eq!(f16_bits(1.5 * f32::powi(2.0, -24)), 0x0002);
        // The relative error of a normal value is at most 2^-11.
        for x in [0.0123f32, 9.81, 1234.5, 3.3e-4, 0.5 + 1e-4] {
            let r = f16_value(f16_bits(x));
            assert!(((r - x) / x).abs() <= f32::powi(2.0, -11), "{x} -> {r}");
        }
    }

    #[test]
    fn packed_particles_keep_what_accumulates_exact() {
        let mut p = Particle::new(Vec3::new(0.1234567, 1.0e-3, 7.654321), Vec3::new(-1.2345678, 0.5, 3.3e-7), 1.953125e-4, 1000.123, 0.0123);
        p.flags = 0b1011;
        p.warm_start = [2.5, -0.125];
        let q = PackedParticle::from_particle(&p).to_particle();
        assert_eq!((q.position, q.velocity, q.mass, q.density, q.flags, q.warm_start), (p.position, p.velocity, p.mass, p.density, p.flags, p.warm_start));
        assert!((q.h - p.h).abs() <= p.h * f32::powi(2.0, -11) && q.h != p.h, "{} vs {}", q.h, p.h);
        for precision in [Precision::Fp32, Precision::Fp16] {
            let bytes = precision.pack_particles(&[p, p]);
            assert_eq!(bytes.len() as u64, 2 * precision.particle_bytes());
            let back = precision.unpack_particles(&bytes);
            assert_eq!(back.len(), 2);
            assert_eq!(back[1].mass, p.mass);
        }
        assert_eq!((Precision::Fp32.particle_bytes(), Precision::Fp16.particle_bytes()), (48, 40));
        assert_eq!((Precision::Fp32.interaction_bytes(), Precision::Fp16.interaction_bytes()), (48, 28));
        assert_eq!("FP16".parse::<Precision>(), Ok(Precision::Fp16));
        assert!("fp8".parse::<Precision>().unwrap_err().contains("fp32 or fp16"));
    }
}
