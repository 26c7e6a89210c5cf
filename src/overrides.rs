//! Setting parameter fields by name (`--set key=value` in the headless runner), through `Reflect`.
//!
//! Keys are `sph.<field>`, `adaptive.<field>` or `metaball.<field>`, or a bare field name when it
//! belongs to exactly one of the three resources. `stiffness` (or `sph.stiffness`) sets the
//! Tait constant `B` in Pa through `speed_of_sound` ([`SphParams::set_stiffness`], with the
//! `rest_density` and `gamma` in effect at that point of the command line). Values: numbers, `true`/`false`, `x,y,z` for
//! vectors, `none` for optional values. The result is validated by the caller.

use bevy::math::Vec3;
use bevy::reflect::PartialReflect;
use bevy::reflect::structs::Struct;

use crate::params::{AdaptiveParams, MetaballParams, PressureSolver, SphParams};

/// The three parameter resources, borrowed for editing.
pub struct ParamSet<'a> {
    /// SPH parameters.
    pub sph: &'a mut SphParams,
    /// Adaptive parameters.
    pub adaptive: &'a mut AdaptiveParams,
    /// Metaball parameters.
    pub metaball: &'a mut MetaballParams,
}

impl ParamSet<'_> {
    /// Sets one field from text; the error says which key or value was not understood.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), String> {
        let (prefix, field) = match key.split_once('.') {
            Some((p, f)) => (Some(p), f),
            None => (None, key),
        };
        if field == "stiffness" && prefix.is_none_or(|p| p == "sph") {
            let b = parse_f32(value).map_err(|e| format!("--set {key}={value}: {e}"))?;
            if !(b.is_finite() && b > 0.0) {
                return Err(format!("--set {key}={value}: the stiffness (Tait B, Pa) must be a positive number"));
            }
            self.sph.set_stiffness(b);
            return Ok(());
        }
        let mut targets: Vec<(&str, &mut dyn Struct)> = vec![
            ("sph", &mut *self.sph as &mut dyn Struct),
            ("adaptive", &mut *self.adaptive as &mut dyn Struct),
            ("metaball", &mut *self.metaball as &mut dyn Struct),
        ];
        if let Some(p) = prefix {
            targets.retain(|(name, _)| *name == p);
            if targets.is_empty() {
                return Err(format!("unknown parameter group '{p}' in '{key}' (use sph., adaptive. or metaball.)"));
            }
        }
        let mut matches: Vec<(&str, &mut dyn Struct)> =
            targets.into_iter().filter(|(_, s)| s.field(field).is_some()).collect();
        match matches.len() {
            0 => Err(format!("unknown parameter '{key}'")),
            1 => {
                let (_, target) = matches.pop().unwrap();
                let slot = target.field_mut(field).expect("field exists");
                set_value(slot, value).map_err(|e| format!("--set {key}={value}: {e}"))
            }
            _ => Err(format!(
                "parameter '{field}' is ambiguous: prefix it with one of {}",
                matches.iter().map(|(n, _)| format!("{n}.")).collect::<Vec<_>>().join(", ")
            )),
        }
    }
}

fn parse_f32(value: &str) -> Result<f32, String> {
    value.trim().parse::<f32>().map_err(|_| format!("'{value}' is not a number"))
}

fn set_value(slot: &mut dyn PartialReflect, value: &str) -> Result<(), String> {
    if let Some(v) = slot.try_downcast_mut::<f32>() {
        *v = parse_f32(value)?;
    } else if let Some(v) = slot.try_downcast_mut::<u32>() {
        *v = value.trim().parse().map_err(|_| format!("'{value}' is not a non-negative integer"))?;
    } else if let Some(v) = slot.try_downcast_mut::<bool>() {
        *v = match value.trim() {
            "true" | "on" | "1" => true,
            "false" | "off" | "0" => false,
            _ => return Err(format!("'{value}' is not true/false")),
        };
    } else if let Some(v) = slot.try_downcast_mut::<Option<f32>>() {
        *v = match value.trim() {
            "none" | "None" | "auto" => None,
            s => Some(parse_f32(s)?),
        };
    } else if let Some(v) = slot.try_downcast_mut::<PressureSolver>() {
        *v = value.parse()?;
    } else if let Some(v) = slot.try_downcast_mut::<Vec3>() {
        let parts: Vec<&str> = value.split(',').collect();
        if parts.len() != 3 {
            return Err(format!("'{value}' is not a vector x,y,z"));
        }
        *v = Vec3::new(parse_f32(parts[0])?, parse_f32(parts[1])?, parse_f32(parts[2])?);
    } else {
        return Err(format!("fields of type {} cannot be set from text", slot.reflect_type_path()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_fields_by_name() {
        let (mut sph, mut adaptive, mut metaball) = Default::default();
        let mut set = ParamSet { sph: &mut sph, adaptive: &mut adaptive, metaball: &mut metaball };
        set.set("speed_of_sound", "35").unwrap();
        set.set("sph.gravity", "0,-1,0.5").unwrap();
        set.set("adaptive.enabled", "off").unwrap();
        set.set("epsilon_m", "0.002").unwrap();
        set.set("particle_capacity", "5000").unwrap();
        set.set("metaball.c2", "0.8").unwrap();
        set.set("solver", "dfsph").unwrap();
        set.set("sph.solver_tolerance", "0.002").unwrap();
        assert!(set.set("solver", "pcisph").unwrap_err().contains("wcsph or dfsph"));
        assert!(set.set("nonsense", "1").unwrap_err().contains("unknown parameter"));
        assert!(set.set("sph.c2", "1").is_err());
        assert!(set.set("foo.c2", "1").unwrap_err().contains("group"));
        assert!(set.set("viscosity", "abc").unwrap_err().contains("not a number"));
        assert!(set.set("gravity", "1,2").is_err());
        assert_eq!(sph.speed_of_sound, 35.0);
        assert_eq!(sph.gravity, Vec3::new(0.0, -1.0, 0.5));
        assert!(!adaptive.enabled);
        assert_eq!(adaptive.epsilon_m, Some(0.002));
        assert_eq!(adaptive.particle_capacity, 5000);
        assert_eq!(metaball.c2, 0.8);
        assert_eq!((sph.solver, sph.solver_tolerance), (PressureSolver::Dfsph, 0.002));
    }

    #[test]
    fn the_stiffness_is_set_by_name_through_the_speed_of_sound() {
        let (mut sph, mut adaptive, mut metaball) = Default::default();
        let mut set = ParamSet { sph: &mut sph, adaptive: &mut adaptive, metaball: &mut metaball };
        // The default: c_s = 20 m/s, rho0 = 1000, gamma = 7 -> B = 57,142.86 Pa.
        assert!((set.sph.stiffness() - 1000.0 * 400.0 / 7.0).abs() < 0.1);
        set.set("stiffness", "200000").unwrap();
        assert!((set.sph.speed_of_sound - (7.0f32 * 200_000.0 / 1000.0).sqrt()).abs() < 1e-4);
        assert!((set.sph.stiffness() - 200_000.0).abs() < 1.0, "{}", set.sph.stiffness());
        set.set("sph.stiffness", "57142.857").unwrap();
        assert!((set.sph.speed_of_sound - 20.0).abs() < 1e-4);
        for bad in ["0", "-5", "nan", "inf"] {
            let err = set.set("stiffness", bad).unwrap_err();
            assert!(err.contains("stiffness"), "{err}");
        }
        assert!((set.sph.speed_of_sound - 20.0).abs() < 1e-4, "a refused stiffness leaves the speed of sound");
        assert!(set.set("adaptive.stiffness", "1").unwrap_err().contains("unknown parameter"));
        // Through the setter, a bad stiffness is refused by validation, naming the field it sets.
        let mut p = SphParams::default();
        p.set_stiffness(-1.0);
        assert!(p.validate().unwrap_err().to_string().contains("speed_of_sound"));
    }
}
