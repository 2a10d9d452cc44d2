//! Fleet configuration: a plain struct buildable in code, and the TOML reader
//! for `config/sitl.toml` and for the `[terminal]`, `[grid]` and `[[vehicle]]`
//! parts of a mavdock configuration file (other sections are ignored).
//!
//! Depends on `geo`, `dynamics`, `faults`, `mission`; no I/O except
//! [`FleetConfig::from_file`].

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::dynamics::{GpsNoise, Limits, Wind};
use crate::faults::LinkFaults;
use crate::geo::{Geo, LocalFrame};
use crate::mission::MissionItem;

/// Errors reading or validating a fleet configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: malformed TOML: {source}")]
    Toml {
        path: String,
        source: Box<toml::de::Error>,
    },
    #[error("{0}")]
    Invalid(String),
}

/// One simulated vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    /// MAVLink system id, 1..=255, unique in the fleet.
    pub sysid: u8,
    /// Start position, ENU metres from the fleet origin (the terminal).
    pub start_enu_m: [f64; 2],
    /// 0 = landed and disarmed; > 0 = hovering armed in LOITER at this height.
    pub start_alt_m: f64,
    /// Overrides the fleet's limits.
    pub limits: Option<Limits>,
    /// The vehicle stops talking at this simulation time (it keeps flying).
    pub silent_at_s: Option<f64>,
    /// A mission (item 0 = home) loaded at boot.
    pub mission: Vec<MissionItem>,
    /// Arm and start the preloaded mission in AUTO at time 0.
    pub start_mission: bool,
}

impl VehicleConfig {
    pub fn at_enu(sysid: u8, east_m: f64, north_m: f64) -> Self {
        VehicleConfig {
            sysid,
            start_enu_m: [east_m, north_m],
            start_alt_m: 0.0,
            limits: None,
            silent_at_s: None,
            mission: Vec::new(),
            start_mission: false,
        }
    }
}

/// The whole simulated fleet.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetConfig {
    /// Fleet reference point (the terminal); ENU origin; ground altitude.
    pub origin: Geo,
    pub vehicles: Vec<VehicleConfig>,
    /// UDP port of the first vehicle on 127.0.0.1 (index i gets base + i); 0 = ephemeral.
    pub base_port: u16,
    /// Ground-station address every vehicle sends to (PX4-SITL style); replies
    /// also go to every address that sent to the vehicle.
    pub gcs: Option<SocketAddr>,
    /// Simulation time per wall-clock time.
    pub speedup: f64,
    pub seed: u64,
    pub physics_hz: f64,
    /// Default rate of SYS_STATUS, GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED.
    pub telemetry_hz: f64,
    /// Simulation seconds from boot to the GPS fix. The ArduCopter boot
    /// follows with the EKF origin and home 9.5 s later, armable 13 s later
    /// and "EKF3 IMU0 is using GPS" 25 s later; `fast_boot` has all of them
    /// at the fix.
    pub gps_fix_s: f64,
    /// Every boot milestone at the GPS fix (tests that do not care about
    /// ArduCopter's ~35 s boot).
    pub fast_boot: bool,
    /// Stream all telemetry from boot at `telemetry_hz` without being asked
    /// (ArduPilot sends only HEARTBEAT until a ground station asks).
    pub streams_on: bool,
    /// Fly the simple model (velocity loop, ideal straight legs, tight
    /// tracking) instead of the ArduCopter model.
    pub simple_guidance: bool,
    /// Parameter values at boot over ArduCopter's defaults (name, value),
    /// e.g. `WP_SPD`, `PSC_NE_VEL_P`, `GUID_TIMEOUT`.
    pub params: Vec<(String, f32)>,
    /// Disarm after this long armed on the ground; 0 = never.
    pub disarm_delay_s: f64,
    /// Request upload items with the legacy MISSION_REQUEST, as ArduCopter
    /// 4.8 does (default); false requests them with MISSION_REQUEST_INT.
    pub legacy_mission_request: bool,
    pub limits: Limits,
    pub wind: Wind,
    pub gps_noise: GpsNoise,
    /// Faults of every link, from time 0 (change at run time with `Fleet::set_faults`).
    pub faults: LinkFaults,
    /// Rate of the in-memory ground-truth history (0 = keep none; the truth
    /// file, if any, then samples at 10 Hz).
    pub truth_hz: f64,
    /// Stream ground truth to this file while running (`.csv`, else a JSON array).
    pub truth_path: Option<PathBuf>,
    /// MAVLink 2 signing key (32 bytes): every frame sent is signed with it
    /// and only frames signed with it are accepted (unsigned, MAVLink 1,
    /// wrongly signed and replayed frames are dropped). `None`: no signing.
    pub signing_key: Option<[u8; 32]>,
    /// Put the frames a vehicle sends to one peer at one instant into one
    /// datagram (up to [`crate::fleet::MAX_PACKED_DATAGRAM_BYTES`]) instead of
    /// one datagram per frame as ArduPilot does: MAVLink over UDP is a byte
    /// stream, so pymavlink, MAVSDK and the bridge read every frame, and a
    /// large fleet sends ~5x fewer datagrams.
    pub pack_datagrams: bool,
}

/// A signing key as 64 hex digits (`--signing-key`, as MAVProxy's
/// `signing setup` takes a passphrase's SHA-256: give the digest).
pub fn parse_signing_key(hex: &str) -> Result<[u8; 32], String> {
    let hex = hex.trim();
    if !hex.is_ascii() {
        return Err("a signing key is 64 hex digits (ASCII)".into());
    }
    if hex.len() != 64 {
        return Err(format!("a signing key is 64 hex digits, got {}", hex.len()));
    }
    let mut key = [0u8; 32];
    for (i, b) in key.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
            .map_err(|_| format!("a signing key is 64 hex digits: bad digit at {}", 2 * i))?;
    }
    Ok(key)
}

impl Default for FleetConfig {
    fn default() -> Self {
        FleetConfig {
            origin: Geo::default(),
            vehicles: Vec::new(),
            base_port: 0,
            gcs: None,
            speedup: 1.0,
            seed: 0,
            physics_hz: 50.0,
            telemetry_hz: 10.0,
            gps_fix_s: 10.0,
            fast_boot: false,
            streams_on: false,
            simple_guidance: false,
            params: Vec::new(),
            disarm_delay_s: 10.0,
            legacy_mission_request: true,
            limits: Limits::default(),
            wind: Wind::default(),
            gps_noise: GpsNoise::default(),
            faults: LinkFaults::default(),
            truth_hz: 0.0,
            truth_path: None,
            signing_key: None,
            pack_datagrams: false,
        }
    }
}

impl FleetConfig {
    /// `n` vehicles landed on a square grid `spacing_m` apart around the origin,
    /// system ids 1..=n.
    pub fn grid(n: usize, spacing_m: f64) -> Self {
        let side = (n as f64).sqrt().ceil().max(1.0) as usize;
        let vehicles = (0..n)
            .map(|i| {
                let (col, row) = ((i % side) as f64, (i / side) as f64);
                VehicleConfig::at_enu((i + 1) as u8, col * spacing_m, row * spacing_m)
            })
            .collect();
        FleetConfig {
            vehicles,
            ..FleetConfig::default()
        }
    }

    /// The SITL as it behaved before it modelled ArduCopter's boot,
    /// streams and guidance: telemetry streamed unasked, boot complete at a
    /// GPS fix 2 s in, MISSION_REQUEST_INT, the simple guidance model. For
    /// callers that depend on that behaviour until they handle ArduCopter's.
    pub fn simplified(mut self) -> Self {
        self.streams_on = true;
        self.fast_boot = true;
        self.gps_fix_s = 2.0;
        self.legacy_mission_request = false;
        self.simple_guidance = true;
        self
    }

    /// Checks every value; the error names the field and the value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |s: String| Err(ConfigError::Invalid(s));
        if self.vehicles.is_empty() {
            return bad("the fleet has no vehicles".into());
        }
        if self.vehicles.len() > 255 {
            return bad(format!("at most 255 vehicles, got {}", self.vehicles.len()));
        }
        if usize::from(self.base_port) + self.vehicles.len() > 65_536 && self.base_port != 0 {
            return bad(format!(
                "base_port {} + {} vehicles exceeds port 65535",
                self.base_port,
                self.vehicles.len()
            ));
        }
        if !(self.origin.lat_deg.abs() <= 90.0
            && self.origin.lon_deg.abs() <= 180.0
            && self.origin.alt_m.is_finite())
        {
            return bad(format!("terminal position out of range: {:?}", self.origin));
        }
        let positive = [
            ("speedup", self.speedup),
            ("physics_hz", self.physics_hz),
            ("telemetry_hz", self.telemetry_hz),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("sitl.{name} must be > 0, got {v}"));
            }
        }
        if !(0.01..=10_000.0).contains(&self.speedup) {
            return bad(format!(
                "sitl.speedup must be in [0.01, 10000], got {}",
                self.speedup
            ));
        }
        if self.physics_hz > 1000.0 {
            return bad(format!(
                "sitl.physics_hz must be <= 1000, got {}",
                self.physics_hz
            ));
        }
        for (name, v) in [
            ("gps_fix_s", self.gps_fix_s),
            ("disarm_delay_s", self.disarm_delay_s),
            ("truth_hz", self.truth_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("sitl.{name} must be >= 0, got {v}"));
            }
        }
        for (name, v) in &self.params {
            if crate::params::Params::index_of(name).is_none() {
                return bad(format!("sitl.params: unknown parameter {name:?}"));
            }
            if !v.is_finite() {
                return bad(format!("sitl.params.{name} must be finite, got {v}"));
            }
        }
        self.limits
            .validate("sitl.limits")
            .map_err(ConfigError::Invalid)?;
        self.wind.validate().map_err(ConfigError::Invalid)?;
        self.gps_noise.validate().map_err(ConfigError::Invalid)?;
        self.faults
            .validate("sitl.faults")
            .map_err(ConfigError::Invalid)?;
        let mut seen = [false; 256];
        for (i, v) in self.vehicles.iter().enumerate() {
            let what = format!("vehicle[{i}] (sysid {})", v.sysid);
            if v.sysid == 0 {
                return bad(format!("vehicle[{i}].sysid must be 1..=255, got 0"));
            }
            if std::mem::replace(&mut seen[usize::from(v.sysid)], true) {
                return bad(format!("{what}: duplicate sysid {}", v.sysid));
            }
            if !v.start_enu_m.iter().all(|x| x.is_finite()) {
                return bad(format!(
                    "{what}: start position must be finite, got {:?}",
                    v.start_enu_m
                ));
            }
            if !(v.start_alt_m.is_finite() && v.start_alt_m >= 0.0) {
                return bad(format!(
                    "{what}.start_alt_m must be >= 0, got {}",
                    v.start_alt_m
                ));
            }
            if let Some(l) = &v.limits {
                l.validate(&format!("{what}.limits"))
                    .map_err(ConfigError::Invalid)?;
            }
            if let Some(t) = v.silent_at_s
                && !(t.is_finite() && t >= 0.0)
            {
                return bad(format!("{what}.silent_at_s must be >= 0, got {t}"));
            }
        }
        Ok(())
    }

    /// Reads a fleet from a TOML file: `config/sitl.toml` or a mavdock config.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses a fleet from TOML text; `name` is used in error messages.
    pub fn from_toml_str(text: &str, name: &str) -> Result<Self, ConfigError> {
        let file: FileSchema = toml::from_str(text).map_err(|source| ConfigError::Toml {
            path: name.to_owned(),
            source: Box::new(source),
        })?;
        let mut cfg = FleetConfig::default();
        if let Some(t) = file.terminal {
            cfg.origin = Geo {
                lat_deg: t.lat_deg,
                lon_deg: t.lon_deg,
                alt_m: t.alt_m,
            };
        }
        let s = file.sitl.unwrap_or_default();
        let d = FleetConfig::default();
        cfg.base_port = s.base_port.unwrap_or(d.base_port);
        cfg.gcs = match s.gcs {
            Some(g) => Some(g.parse().map_err(|e| {
                ConfigError::Invalid(format!("{name}: sitl.gcs {g:?} is not HOST:PORT: {e}"))
            })?),
            None => None,
        };
        cfg.speedup = s.speedup.unwrap_or(d.speedup);
        cfg.seed = s.seed.unwrap_or(d.seed);
        cfg.physics_hz = s.physics_hz.unwrap_or(d.physics_hz);
        cfg.telemetry_hz = s.telemetry_hz.unwrap_or(d.telemetry_hz);
        cfg.gps_fix_s = s.gps_fix_s.unwrap_or(d.gps_fix_s);
        cfg.disarm_delay_s = s.disarm_delay_s.unwrap_or(d.disarm_delay_s);
        cfg.legacy_mission_request = s.legacy_mission_request.unwrap_or(d.legacy_mission_request);
        cfg.fast_boot = s.fast_boot.unwrap_or(d.fast_boot);
        cfg.streams_on = s.streams_on.unwrap_or(d.streams_on);
        cfg.pack_datagrams = s.pack_datagrams.unwrap_or(d.pack_datagrams);
        cfg.simple_guidance = s.simple_guidance.unwrap_or(d.simple_guidance);
        cfg.params = s.params.unwrap_or_default().into_iter().collect();
        cfg.limits = s.limits.unwrap_or_default();
        cfg.wind = s.wind.unwrap_or_default();
        cfg.gps_noise = s.gps_noise.unwrap_or_default();
        cfg.faults = s.faults.unwrap_or_default();
        cfg.truth_hz = s.truth_hz.unwrap_or(d.truth_hz);
        cfg.truth_path = s.truth_path.map(PathBuf::from);
        let frame = LocalFrame::new(cfg.origin);
        for (i, v) in file.vehicle.unwrap_or_default().into_iter().enumerate() {
            let what = format!("{name}: vehicle[{i}]");
            let sysid = match v.sysid {
                Some(n) if (1..=255).contains(&n) => n as u8,
                Some(n) => {
                    return Err(ConfigError::Invalid(format!(
                        "{what}.sysid must be 1..=255, got {n}"
                    )));
                }
                None => return Err(ConfigError::Invalid(format!("{what}: sysid is required"))),
            };
            let given = [v.cell.is_some(), v.enu_m.is_some(), v.geo.is_some()]
                .iter()
                .filter(|b| **b)
                .count();
            if given != 1 {
                return Err(ConfigError::Invalid(format!(
                    "{what} (sysid {sysid}) needs exactly one of cell, enu_m, geo; got {given}"
                )));
            }
            let start = if let Some([x, y]) = v.cell {
                let g = file.grid.as_ref().ok_or_else(|| {
                    ConfigError::Invalid(format!("{what} (sysid {sysid}) uses cell = [{x}, {y}] but there is no [grid] cell_m"))
                })?;
                if !(g.cell_m.is_finite() && g.cell_m > 0.0) {
                    return Err(ConfigError::Invalid(format!(
                        "{name}: grid.cell_m must be > 0, got {}",
                        g.cell_m
                    )));
                }
                [x as f64 * g.cell_m, y as f64 * g.cell_m]
            } else if let Some(e) = v.enu_m {
                e
            } else if let Some([lat, lon]) = v.geo {
                if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
                    return Err(ConfigError::Invalid(format!(
                        "{what} (sysid {sysid}): geo = [{lat}, {lon}] out of range"
                    )));
                }
                let e = frame.to_enu(Geo {
                    lat_deg: lat,
                    lon_deg: lon,
                    alt_m: cfg.origin.alt_m,
                });
                [e[0], e[1]]
            } else {
                unreachable!("exactly one position given")
            };
            cfg.vehicles.push(VehicleConfig {
                sysid,
                start_enu_m: start,
                start_alt_m: v.start_alt_m.unwrap_or(0.0),
                limits: v.limits,
                silent_at_s: v.silent_at_s,
                mission: Vec::new(),
                start_mission: false,
            });
        }
        cfg.validate().map_err(|e| match e {
            ConfigError::Invalid(s) if !s.starts_with(name) => {
                ConfigError::Invalid(format!("{name}: {s}"))
            }
            e => e,
        })?;
        Ok(cfg)
    }
}

// File schema. Unknown keys and sections are ignored so a mavdock config (with
// its planner sections and per-vehicle planner keys) reads as a fleet.

#[derive(Deserialize)]
struct FileSchema {
    terminal: Option<TerminalSchema>,
    grid: Option<GridSchema>,
    sitl: Option<SitlSchema>,
    vehicle: Option<Vec<VehicleSchema>>,
}

#[derive(Deserialize)]
struct TerminalSchema {
    lat_deg: f64,
    lon_deg: f64,
    alt_m: f64,
}

#[derive(Deserialize)]
struct GridSchema {
    cell_m: f64,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct SitlSchema {
    base_port: Option<u16>,
    gcs: Option<String>,
    speedup: Option<f64>,
    seed: Option<u64>,
    physics_hz: Option<f64>,
    telemetry_hz: Option<f64>,
    gps_fix_s: Option<f64>,
    disarm_delay_s: Option<f64>,
    legacy_mission_request: Option<bool>,
    fast_boot: Option<bool>,
    streams_on: Option<bool>,
    pack_datagrams: Option<bool>,
    simple_guidance: Option<bool>,
    params: Option<std::collections::BTreeMap<String, f32>>,
    truth_hz: Option<f64>,
    truth_path: Option<String>,
    limits: Option<Limits>,
    wind: Option<Wind>,
    gps_noise: Option<GpsNoise>,
    faults: Option<LinkFaults>,
}

#[derive(Deserialize)]
struct VehicleSchema {
    sysid: Option<i64>,
    cell: Option<[i64; 2]>,
    enu_m: Option<[f64; 2]>,
    geo: Option<[f64; 2]>,
    start_alt_m: Option<f64>,
    limits: Option<Limits>,
    silent_at_s: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signing_keys_are_64_hex_digits() {
        let k = parse_signing_key(&"0a".repeat(32)).unwrap();
        assert_eq!(k, [10u8; 32]);
        assert!(parse_signing_key("abc").unwrap_err().contains("got 3"));
        assert!(
            parse_signing_key(&"zz".repeat(32))
                .unwrap_err()
                .contains("bad digit at 0")
        );
        // 64 bytes, not 64 characters: never a panic on a char boundary.
        assert!(parse_signing_key(&format!("é{}", "0".repeat(62))).is_err());
    }

    const MAVDOCK: &str = r#"
        [terminal]
        lat_deg = 47.0
        lon_deg = 8.0
        alt_m = 400.0
        [grid]
        cell_m = 10.0
        step_s = 2.0
        [planner]
        policy = "refuse"
        [[vehicle]]
        sysid = 1
        cell = [3, -2]
        [[vehicle]]
        sysid = 2
        enu_m = [15.0, 5.0]
        [[vehicle]]
        sysid = 3
        geo = [47.0009, 8.0]
        name = "ignored"
    "#;

    #[test]
    fn reads_a_mavdock_config() {
        let c = FleetConfig::from_toml_str(MAVDOCK, "t.toml").unwrap();
        assert_eq!(c.origin.lat_deg, 47.0);
        assert_eq!(c.vehicles.len(), 3);
        assert_eq!(c.vehicles[0].start_enu_m, [30.0, -20.0]);
        assert_eq!(c.vehicles[1].start_enu_m, [15.0, 5.0]);
        assert!(
            (c.vehicles[2].start_enu_m[1] - 100.0).abs() < 0.5,
            "{:?}",
            c.vehicles[2]
        );
        assert!(c.vehicles[2].start_enu_m[0].abs() < 1e-6);
    }

    #[test]
    fn rejects_two_positions_and_duplicates_and_missing_grid() {
        let two = "[[vehicle]]\nsysid = 1\ncell = [1, 1]\nenu_m = [1.0, 1.0]\n";
        let e = FleetConfig::from_toml_str(two, "a.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("exactly one of cell, enu_m, geo"), "{e}");
        let dup = "[[vehicle]]\nsysid = 1\nenu_m = [0.0, 0.0]\n[[vehicle]]\nsysid = 1\nenu_m = [5.0, 0.0]\n";
        let e = FleetConfig::from_toml_str(dup, "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("duplicate sysid 1"), "{e}");
        let nogrid = "[[vehicle]]\nsysid = 4\ncell = [1, 1]\n";
        let e = FleetConfig::from_toml_str(nogrid, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no [grid]"), "{e}");
        let badid = "[[vehicle]]\nsysid = 300\nenu_m = [0.0, 0.0]\n";
        let e = FleetConfig::from_toml_str(badid, "d.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("1..=255, got 300"), "{e}");
    }

    #[test]
    fn sitl_section_is_strict_and_validated() {
        let typo = "[sitl]\nspeedupp = 2.0\n[[vehicle]]\nsysid = 1\nenu_m = [0.0, 0.0]\n";
        assert!(FleetConfig::from_toml_str(typo, "e.toml").is_err());
        let neg = "[sitl]\nspeedup = -3.0\n[[vehicle]]\nsysid = 1\nenu_m = [0.0, 0.0]\n";
        let e = FleetConfig::from_toml_str(neg, "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sitl.speedup must be > 0, got -3"), "{e}");
        let loss = "[sitl.faults]\nloss = 2.0\n[[vehicle]]\nsysid = 1\nenu_m = [0.0, 0.0]\n";
        let e = FleetConfig::from_toml_str(loss, "g.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sitl.faults.loss"), "{e}");
    }

    #[test]
    fn shipped_sitl_toml_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sitl.toml");
        let c = FleetConfig::from_file(&path).unwrap();
        assert!(!c.vehicles.is_empty());
    }

    #[test]
    fn grid_builder_places_unique_ids() {
        let c = FleetConfig::grid(10, 5.0);
        c.validate().unwrap();
        assert_eq!(c.vehicles[9].sysid, 10);
        assert_eq!(c.vehicles[5].start_enu_m, [5.0, 5.0]);
    }
}
