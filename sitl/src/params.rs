//! The parameter table: names, types and defaults as ArduCopter 4.8 reports
//! them (read from the reference binary with PARAM_REQUEST_LIST), plus a few
//! pre-4.7 names kept as aliases for older ground stations.
//!
//! Every 4.8 name, type and default here was checked against the reference
//! binary's PARAM_REQUEST_LIST (SIM_SPEEDUP is the fleet's speed-up).
//!
//! Pure: a value store indexed like the table. Units are ArduPilot's: the
//! 4.8 names are in metres and m/s (`WP_SPD`, `LAND_SPD_MS`, `RTL_ALT_M`),
//! the legacy aliases in centimetres (`WPNAV_SPEED` = 100 × `WP_SPD`).

use mavlink::dialects::ardupilotmega::MavParamType;

/// One parameter: its name, MAVLink type and ArduCopter 4.8 default.
#[derive(Debug, Clone, Copy)]
pub struct ParamDef {
    pub name: &'static str,
    pub ty: MavParamType,
    pub default: f32,
}

const fn real(name: &'static str, default: f32) -> ParamDef {
    ParamDef {
        name,
        ty: MavParamType::MAV_PARAM_TYPE_REAL32,
        default,
    }
}

const fn int8(name: &'static str, default: f32) -> ParamDef {
    ParamDef {
        name,
        ty: MavParamType::MAV_PARAM_TYPE_INT8,
        default,
    }
}

const fn int16(name: &'static str, default: f32) -> ParamDef {
    ParamDef {
        name,
        ty: MavParamType::MAV_PARAM_TYPE_INT16,
        default,
    }
}

const fn int32(name: &'static str, default: f32) -> ParamDef {
    ParamDef {
        name,
        ty: MavParamType::MAV_PARAM_TYPE_INT32,
        default,
    }
}

/// The table. Order is the PARAM_VALUE index.
pub const TABLE: &[ParamDef] = &[
    int16("MAV_SYSID", 1.0),
    real("WP_SPD", 10.0),
    real("WP_ACC", 2.5),
    real("WP_JERK", 1.0),
    real("WP_SPD_UP", 2.5),
    real("WP_SPD_DN", 1.5),
    real("WP_ACC_Z", 1.0),
    real("WP_RADIUS_M", 2.0),
    real("PSC_NE_POS_P", 1.0),
    real("PSC_NE_VEL_P", 2.0),
    real("PSC_NE_VEL_I", 1.0),
    real("PSC_NE_VEL_D", 0.25),
    real("PSC_NE_VEL_IMAX", 10.0),
    real("PSC_JERK_NE", 5.0),
    real("PSC_D_POS_P", 1.0),
    real("PSC_D_VEL_P", 5.0),
    real("PSC_JERK_D", 5.0),
    real("ATC_INPUT_TC", 0.15),
    real("ATC_ANGLE_MAX", 30.0),
    real("LOIT_SPEED_MS", 12.5),
    real("LOIT_BRK_ACC_M", 2.5),
    real("LOIT_BRK_JRK_M", 5.0),
    real("LOIT_BRK_DELAY", 1.0),
    real("LAND_SPD_MS", 0.5),
    real("LAND_SPD_HIGH_MS", 0.0),
    real("LAND_ALT_LOW_M", 10.0),
    real("RTL_ALT_M", 15.0),
    real("RTL_SPEED_MS", 0.0),
    int8("DISARM_DELAY", 10.0),
    real("GUID_TIMEOUT", 3.0),
    int8("FENCE_ENABLE", 0.0),
    int8("FENCE_TYPE", 7.0),
    real("FENCE_RADIUS", 150.0),
    real("FENCE_ALT_MAX", 100.0),
    int8("FENCE_ACTION", 1.0),
    int8("FS_GCS_ENABLE", 0.0),
    int8("FS_THR_ENABLE", 1.0),
    int32("ARMING_SKIPCHK", 0.0),
    real("SIM_WIND_SPD", 0.0),
    real("SIM_WIND_DIR", 180.0),
    real("SIM_WIND_TURB", 0.0),
    real("SIM_GPS1_NOISE", 0.0),
    real("SIM_SPEEDUP", 1.0),
    // Pre-4.7 names (centimetres), aliases of the entries above.
    int16("SYSID_THISMAV", 1.0),
    real("WPNAV_SPEED", 1000.0),
    real("WPNAV_ACCEL", 250.0),
    real("WPNAV_SPEED_UP", 250.0),
    real("WPNAV_SPEED_DN", 150.0),
    real("WPNAV_RADIUS", 200.0),
    real("WPNAV_JERK", 1.0),
    real("LAND_SPEED", 50.0),
    real("RTL_ALT", 1500.0),
];

/// Legacy alias -> (4.8 name, factor from the 4.8 value to the alias value).
const ALIASES: &[(&str, &str, f32)] = &[
    ("SYSID_THISMAV", "MAV_SYSID", 1.0),
    ("WPNAV_SPEED", "WP_SPD", 100.0),
    ("WPNAV_ACCEL", "WP_ACC", 100.0),
    ("WPNAV_SPEED_UP", "WP_SPD_UP", 100.0),
    ("WPNAV_SPEED_DN", "WP_SPD_DN", 100.0),
    ("WPNAV_RADIUS", "WP_RADIUS_M", 100.0),
    ("WPNAV_JERK", "WP_JERK", 1.0),
    ("LAND_SPEED", "LAND_SPD_MS", 100.0),
    ("RTL_ALT", "RTL_ALT_M", 100.0),
];

/// A vehicle's parameter values, indexed like [`TABLE`]. Set values last
/// for the vehicle's run (the simulated EEPROM is not written to disk).
#[derive(Debug, Clone)]
pub struct Params {
    values: Vec<f32>,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            values: TABLE.iter().map(|d| d.default).collect(),
        }
    }
}

impl Params {
    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn index_of(name: &str) -> Option<usize> {
        TABLE.iter().position(|d| d.name == name)
    }

    pub fn def(i: usize) -> Option<&'static ParamDef> {
        TABLE.get(i)
    }

    pub fn value(&self, i: usize) -> f32 {
        self.values.get(i).copied().unwrap_or(f32::NAN)
    }

    /// The value of `name`; panics on a name not in the table (a bug here).
    pub fn get(&self, name: &str) -> f32 {
        let i = Self::index_of(name).unwrap_or_else(|| panic!("no parameter {name}"));
        self.values[i]
    }

    pub fn get_f64(&self, name: &str) -> f64 {
        f64::from(self.get(name))
    }

    /// Sets `name` (and its alias or aliased entry, scaled). Integer types
    /// are rounded, as ArduPilot stores them. Returns the indices changed,
    /// or None for an unknown name or a non-finite value.
    pub fn set(&mut self, name: &str, v: f32) -> Option<Vec<usize>> {
        let i = Self::index_of(name)?;
        if !v.is_finite() {
            return None;
        }
        let store = |ty: MavParamType, v: f32| {
            if ty == MavParamType::MAV_PARAM_TYPE_REAL32 {
                v
            } else {
                v.round()
            }
        };
        let v = store(TABLE[i].ty, v);
        self.values[i] = v;
        let mut changed = vec![i];
        for (alias, base, k) in ALIASES {
            let other = if *alias == name {
                Self::index_of(base).map(|j| (j, v / k))
            } else if *base == name {
                Self::index_of(alias).map(|j| (j, v * k))
            } else {
                None
            };
            if let Some((j, w)) = other {
                self.values[j] = store(TABLE[j].ty, w);
                changed.push(j);
            }
        }
        Some(changed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_at_most_16_chars() {
        for (i, d) in TABLE.iter().enumerate() {
            assert!(d.name.len() <= 16, "{}", d.name);
            assert_eq!(Params::index_of(d.name), Some(i), "{}", d.name);
        }
    }

    #[test]
    fn aliases_are_consistent_with_their_base_at_defaults_and_after_set() {
        let mut p = Params::default();
        for (alias, base, k) in ALIASES {
            assert_eq!(p.get(alias), p.get(base) * k, "{alias}");
        }
        p.set("WPNAV_SPEED", 650.0).unwrap();
        assert_eq!(p.get("WP_SPD"), 6.5);
        p.set("RTL_ALT_M", 30.0).unwrap();
        assert_eq!(p.get("RTL_ALT"), 3000.0);
        p.set("DISARM_DELAY", 4.6).unwrap();
        assert_eq!(p.get("DISARM_DELAY"), 5.0);
        assert!(p.set("NO_SUCH_PARAM", 1.0).is_none());
        assert!(p.set("WP_SPD", f32::NAN).is_none());
    }
}
