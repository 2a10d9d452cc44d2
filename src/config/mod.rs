//! The TOML configuration: schema, defaults, scenario overlays, validation,
//! and the map from configured vehicle positions to start cells.
//!
//! Sections (every field's unit in its doc comment): `[terminal]`, `[grid]`,
//! `[safety]` are required; `[plan]`, `[spline]`, `[mission]`, `[limits]`,
//! `[link]` default; `[[vehicle]]` is the
//! fleet. Unknown keys are errors. A scenario is a second TOML document laid
//! over the base: its tables merge key by key into the base's, and any other
//! value — in particular the `[[vehicle]]` array — replaces the base's. To add
//! a section: one field in [`Config`] (with `#[serde(default)]` if optional)
//! and one `validate` call in [`Config::validate`].
//!
//! Depends on [`crate::geo`], [`crate::hierarchy::grid`], the
//! [`crate::hierarchy::discrete::Policy`] enum and the
//! [`crate::hierarchy::capability::Limits`] struct; reads files only in
//! [`Config::load`] / [`read_scenario`].

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, de::Error as _};

use crate::geo::{Geo, LocalFrame};
use crate::hierarchy::capability::Limits;
use crate::hierarchy::discrete::{Policy, Vehicle};
use crate::hierarchy::grid::{Cell, MAX_COORD_CELLS, z_enu};
use crate::hierarchy::spline::EndCondition;

/// `config/default.toml`, embedded so `mavdock plan` works from anywhere.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// The built-in scenarios of `config/scenarios/`, by name.
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "fig1a-quadrant",
        include_str!("../../config/scenarios/fig1a-quadrant.toml"),
    ),
    (
        "fig1b-level",
        include_str!("../../config/scenarios/fig1b-level.toml"),
    ),
    (
        "fig1c-adjacent",
        include_str!("../../config/scenarios/fig1c-adjacent.toml"),
    ),
    ("dense", include_str!("../../config/scenarios/dense.toml")),
    (
        "random-large",
        include_str!("../../config/scenarios/random-large.toml"),
    ),
    (
        "feasible-100",
        include_str!("../../config/scenarios/feasible-100.toml"),
    ),
];

/// A whole, validated configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub terminal: Terminal,
    pub grid: Grid,
    pub safety: Safety,
    #[serde(default)]
    pub plan: PlanSection,
    #[serde(default)]
    pub spline: SplineSection,
    /// `[link]`: endpoints, ids, rates, retries (the MAVLink layer's settings).
    #[serde(default)]
    pub link: crate::link::LinkSettings,
    /// `[mission]`: how the bridge flies Level 0 (altitude, take-off, timeouts).
    #[serde(default)]
    pub mission: MissionSection,
    /// `[level0]`: how the vehicles are made to follow their splines.
    #[serde(default)]
    pub level0: Level0Section,
    /// `[limits]`: what the vehicles can fly (horizontal speed and
    /// acceleration); every plan is checked against it before upload.
    #[serde(default)]
    pub limits: Limits,
    /// The fleet: `[[vehicle]]` entries.
    #[serde(default, rename = "vehicle")]
    pub vehicles: Vec<VehicleEntry>,
}

/// `[terminal]`: the docking point, origin of the local ENU frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Terminal {
    /// Latitude, degrees (WGS84), in [-90, 90].
    pub lat_deg: f64,
    /// Longitude, degrees (WGS84), in [-180, 360].
    pub lon_deg: f64,
    /// Altitude, metres AMSL: the local frame's origin (and the demo's
    /// ground). Vehicles fly at `[mission] alt_m` above their home: altitude
    /// is held, not planned.
    pub alt_m: f64,
}

impl Terminal {
    pub fn geo(&self) -> Geo {
        Geo {
            lat_deg: self.lat_deg,
            lon_deg: self.lon_deg,
            alt_m: self.alt_m,
        }
    }
}

/// `[grid]`: the discretisation of space and time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Cell side, metres (> 0). Cell (i, j) is centred at (i·cell_m, j·cell_m) ENU.
    pub cell_m: f64,
    /// Duration of one discrete step, seconds (> 0).
    pub step_s: f64,
}

/// `[safety]`: the bounds the hierarchy guarantees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// Tracking bound ε of the vehicles, cells (0 < ε < 1/2).
    pub epsilon_cells: f64,
    /// Required separation ρ between vehicles, cells (≥ 0).
    pub rho_cells: f64,
    /// Operating radius, metres (> 0, default 2000, at most
    /// [`MAX_RANGE_CELLS`] cells): a vehicle farther from the terminal —
    /// in the config, in telemetry, in a log — is refused with its
    /// distance, never planned (planning time grows with the square of
    /// the distance, and a far position is a typo or a spoof).
    #[serde(default = "default_max_range_m")]
    pub max_range_m: f64,
}

fn default_max_range_m() -> f64 {
    2000.0
}

/// The largest operating radius in cells: planning a vehicle this far
/// takes well under a second.
pub const MAX_RANGE_CELLS: f64 = 5000.0;

impl Safety {
    /// Refuses a horizontal ENU position (metres) farther from the
    /// terminal than `max_range_m`; `what` names it.
    pub fn check_range(&self, what: &str, enu_m: [f64; 2]) -> Result<(), crate::geo::OutOfRange> {
        crate::geo::check_range(what, enu_m, self.max_range_m)
    }
}

/// `[plan]`: Level 2 options.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSection {
    /// What to do with levels that violate Assumption 3.1: `"refuse"`
    /// (default; name them, exit 3) or `"hold"` (delay the fewest vehicles).
    #[serde(default)]
    pub policy: Policy,
}

/// `[spline]`: Level 1 options (consumed by the Level 1 planner).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplineSection {
    /// Weight τ of the waypoint term, per cell² (dimensionless units; > 0,
    /// default 100).
    #[serde(default = "default_tau")]
    pub tau: f64,
    /// `"dock"` (default) or `"free"`.
    #[serde(default)]
    pub end: EndCondition,
    /// Samples per step used to sample and check splines (integer in
    /// 1..=64, default 8).
    #[serde(default = "default_samples_per_step")]
    pub samples_per_step: u32,
    /// Seconds over which a path from rest builds its acceleration and a
    /// docking path sheds it (zero acceleration at both ends, continuous
    /// in between; capped at a quarter step). 0: none, the path starts and
    /// docks with an acceleration step, which a jerk-limited autopilot
    /// (ArduCopter PSC_JERK_NE, 5 m/s³) takes most of a second to follow.
    #[serde(default)]
    pub ramp_s: f64,
}

impl SplineSection {
    /// The ramp in steps, as Level 1 takes it: `ramp_s` capped at a
    /// quarter step, so that the two ramps of a one-step path leave room
    /// between them.
    pub fn ramp_steps(&self, step_s: f64) -> f64 {
        (self.ramp_s / step_s).min(0.25)
    }
}

fn default_tau() -> f64 {
    100.0
}

/// One default, the one `config/default.toml` uses: at 4 a vehicle
/// tracked to 0.094–0.102 cells against ε = 0.1 (held in 1 of 2 runs).
fn default_samples_per_step() -> u32 {
    8
}

impl Default for SplineSection {
    fn default() -> Self {
        SplineSection {
            tau: default_tau(),
            end: EndCondition::default(),
            samples_per_step: default_samples_per_step(),
            ramp_s: 0.0,
        }
    }
}

/// `[mission]`: the bridge's Level 0 policy. Altitude is held, not planned:
/// every waypoint is flown at `alt_m` above home (MAV_FRAME_GLOBAL_RELATIVE_ALT).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    /// Flight altitude above home, metres (> 0, default 20).
    pub alt_m: f64,
    /// Waypoint acceptance radius sent as NAV_WAYPOINT param2, metres (> 0,
    /// default 0.5; keep it below the sample spacing).
    pub accept_radius_m: f64,
    /// Arm and take off vehicles found on the ground (default true).
    pub takeoff: bool,
    /// Read every uploaded mission back and compare (default false).
    pub verify_upload: bool,
    /// Seconds (wall clock) to wait for the configured fleet (default 30).
    pub wait_fleet_s: f64,
    /// Seconds of vehicle time after the last dock step allowed for landing
    /// and disarming before the run ends anyway (default 60).
    pub landing_budget_s: f64,
    /// Tracking error (cells) beyond which a vehicle is held; default ε.
    /// The guarantee of Def. 2.4 needs ε; an autopilot whose lag exceeds ε
    /// can still keep P0 (cells at the steps, ρ) with a larger value here.
    pub hold_error_cells: Option<f64>,
}

impl Default for MissionSection {
    fn default() -> Self {
        MissionSection {
            alt_m: 20.0,
            accept_radius_m: 0.5,
            takeoff: true,
            verify_upload: false,
            wait_fleet_s: 30.0,
            landing_budget_s: 60.0,
            hold_error_cells: None,
        }
    }
}

impl MissionSection {
    fn validate(&self) -> Result<(), ConfigError> {
        for (field, v) in [
            ("mission.alt_m", self.alt_m),
            ("mission.accept_radius_m", self.accept_radius_m),
            ("mission.wait_fleet_s", self.wait_fleet_s),
            ("mission.landing_budget_s", self.landing_budget_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    field,
                    format!("must be > 0, got {}", crate::num::show(v)),
                ));
            }
        }
        for (field, v) in [
            ("mission.wait_fleet_s", self.wait_fleet_s),
            ("mission.landing_budget_s", self.landing_budget_s),
        ] {
            if v > crate::timing::MAX_SECS {
                return Err(invalid(
                    field,
                    format!(
                        "must be at most {:e} seconds, got {v:e}",
                        crate::timing::MAX_SECS
                    ),
                ));
            }
        }
        if let Some(h) = self.hold_error_cells
            && !(h.is_finite() && h > 0.0 && h < 0.5)
        {
            return Err(invalid(
                "mission.hold_error_cells",
                format!("must be in (0, 0.5), got {h}"),
            ));
        }
        Ok(())
    }
}

/// How Level 0 flies the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level0Mode {
    /// The bridge streams each spline's position, velocity and acceleration
    /// to the vehicle's position controller (ArduPilot GUIDED, PX4
    /// OFFBOARD), on the bridge's clock: the tracking law of the design.
    #[default]
    Setpoints,
    /// The vehicles fly the uploaded waypoint missions alone, started
    /// together at a UTC second (for links too poor to stream on; an
    /// autopilot's waypoint navigation does not keep a schedule).
    Mission,
}

/// What the bridge does for a vehicle whose telemetry stops in setpoint
/// mode (its uplink may still work).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OnLinkLoss {
    /// Stop streaming and hold it (BRAKE). With the uplink dead too,
    /// ArduPilot GUIDED stops by itself GUID_TIMEOUT (3 s) after its last
    /// target.
    #[default]
    Hold,
    /// Stop streaming and have it fly the uploaded mission on from the
    /// item ahead of where its plan is now (DO_SET_MISSION_CURRENT, AUTO):
    /// the on-board plan, flown at the autopilot's own pace.
    Mission,
}

/// `[level0]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Level0Section {
    /// "setpoints" (default) or "mission".
    pub mode: Level0Mode,
    /// Setpoints per second of vehicle time (>= 4; default 10).
    pub rate_hz: f64,
    /// "hold" (default) or "mission".
    pub on_link_loss: OnLinkLoss,
    /// Send the setpoint of (now + the measured one-way link latency), so
    /// that it is current when it arrives (default true).
    pub latency_compensation: bool,
    /// Vehicle seconds by which every setpoint leads the plan on top of the
    /// latency (the position controller's own lag; default 0).
    pub lead_s: f64,
}

impl Default for Level0Section {
    fn default() -> Self {
        Level0Section {
            mode: Level0Mode::default(),
            rate_hz: 10.0,
            on_link_loss: OnLinkLoss::default(),
            latency_compensation: true,
            lead_s: 0.0,
        }
    }
}

/// The largest `[level0] lead_s` accepted, seconds.
pub const MAX_LEAD_S: f64 = 2.0;

impl Level0Section {
    fn validate(&self) -> Result<(), ConfigError> {
        if !(self.rate_hz.is_finite() && (4.0..=100.0).contains(&self.rate_hz)) {
            return Err(invalid(
                "level0.rate_hz",
                format!(
                    "must be in [4, 100] setpoints per second, got {}",
                    self.rate_hz
                ),
            ));
        }
        // A lead stands for the position controller's lag (tenths of a
        // second); NaN or seconds of lead fly a different plan than the
        // one certified.
        if !(self.lead_s.is_finite() && (0.0..=MAX_LEAD_S).contains(&self.lead_s)) {
            return Err(invalid(
                "level0.lead_s",
                format!("must be in [0, {MAX_LEAD_S}] seconds, got {}", self.lead_s),
            ));
        }
        Ok(())
    }
}

/// One `[[vehicle]]`: an identity and exactly one position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleEntry {
    /// The vehicle's identity, >= 1, unique in the fleet. Offline planning
    /// takes any u32; a command that talks MAVLink to the configured fleet
    /// needs a MAVLink system id, 1..=255 ([`Config::mavlink_sysids`]).
    #[serde(deserialize_with = "de_sysid")]
    pub sysid: u32,
    /// Start cell `[x, y]` (cells east, north of the terminal cell).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<Cell>,
    /// Start position `[east, north]`, metres in the local ENU frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enu_m: Option<[f64; 2]>,
    /// Start position `[lat_deg, lon_deg]`, degrees (WGS84).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geo: Option<[f64; 2]>,
}

fn de_sysid<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let v = i64::deserialize(d)?;
    u32::try_from(v)
        .ok()
        .filter(|&s| s >= 1)
        .ok_or_else(|| D::Error::custom(format!("sysid must be in 1..={}, got {v}", u32::MAX)))
}

/// The widest MAVLink system id: a live link addresses vehicles by a u8,
/// 0 being the broadcast address.
pub const MAX_MAVLINK_SYSID: u32 = 255;

/// Where a vehicle starts, as configured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Position {
    Cell(Cell),
    EnuM([f64; 2]),
    Geo { lat_deg: f64, lon_deg: f64 },
}

impl VehicleEntry {
    /// The one configured position (validated by [`Config::validate`]).
    pub fn position(&self) -> Option<Position> {
        match (self.cell, self.enu_m, self.geo) {
            (Some(c), None, None) => Some(Position::Cell(c)),
            (None, Some(e), None) => Some(Position::EnuM(e)),
            (None, None, Some([lat_deg, lon_deg])) => Some(Position::Geo { lat_deg, lon_deg }),
            _ => None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{what} is not valid TOML")]
    Syntax {
        what: String,
        #[source]
        source: toml::de::Error,
    },
    /// The TOML is well-formed but does not fit the schema (unknown key,
    /// wrong type, missing section); `message` is toml's, on one line.
    #[error("{what}: {message}")]
    Schema { what: String, message: String },
    #[error("{field} {problem}")]
    Invalid { field: String, problem: String },
    #[error(
        "scenario `{name}` is neither a built-in scenario ({}) nor a readable file",
        SCENARIOS.iter().map(|s| s.0).collect::<Vec<_>>().join(", ")
    )]
    UnknownScenario {
        name: String,
        #[source]
        source: std::io::Error,
    },
}

impl crate::exit::Coded for ConfigError {
    fn exit_code(&self) -> u8 {
        crate::exit::BAD_INPUT
    }
}

fn invalid(field: impl Into<String>, problem: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        problem: problem.into(),
    }
}

fn finite_gt0(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be > 0, got {}", crate::num::show(v)),
        ))
    }
}

impl Terminal {
    fn validate(&self) -> Result<(), ConfigError> {
        self.geo()
            .validate("terminal")
            .map_err(|e| invalid("terminal", e.to_string()))
    }
}

impl Grid {
    fn validate(&self) -> Result<(), ConfigError> {
        finite_gt0("grid.cell_m", self.cell_m)?;
        finite_gt0("grid.step_s", self.step_s)
    }
}

impl Safety {
    fn validate(&self) -> Result<(), ConfigError> {
        let e = self.epsilon_cells;
        if !(e.is_finite() && e > 0.0 && e < 0.5) {
            return Err(invalid(
                "safety.epsilon_cells",
                format!("must be in (0, 0.5), got {e}"),
            ));
        }
        let r = self.rho_cells;
        if !(r.is_finite() && r >= 0.0) {
            return Err(invalid(
                "safety.rho_cells",
                format!("must be >= 0, got {r}"),
            ));
        }
        finite_gt0("safety.max_range_m", self.max_range_m)
    }
}

impl PlanSection {
    fn validate(&self) -> Result<(), ConfigError> {
        Ok(()) // every value of the enum is valid
    }
}

impl SplineSection {
    fn validate(&self) -> Result<(), ConfigError> {
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(invalid(
                "spline.tau",
                format!("must be > 0, got {}", self.tau),
            ));
        }
        let max = crate::hierarchy::sample::MAX_SAMPLES_PER_STEP;
        if !(1..=max).contains(&self.samples_per_step) {
            return Err(invalid(
                "spline.samples_per_step",
                format!("must be in 1..={max}, got {}", self.samples_per_step),
            ));
        }
        if !(self.ramp_s.is_finite() && self.ramp_s >= 0.0) {
            return Err(invalid(
                "spline.ramp_s",
                format!("must be >= 0 seconds, got {}", self.ramp_s),
            ));
        }
        Ok(())
    }
}

/// Where a command's fleet comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fleet {
    /// The config's `[[vehicle]]` list (at least one).
    Configured,
    /// Elsewhere (a tlog): the list may be empty.
    Elsewhere,
}

impl Config {
    /// Parses and validates one TOML document; `what` names it in errors.
    pub fn from_toml(text: &str, what: &str) -> Result<Config, ConfigError> {
        Config::from_layers(&[(text, what)])
    }

    /// Parses TOML documents laid over one another (base first) and
    /// validates the result.
    pub fn from_layers(layers: &[(&str, &str)]) -> Result<Config, ConfigError> {
        Config::from_layers_for(layers, Fleet::Configured)
    }

    fn from_layers_for(layers: &[(&str, &str)], fleet: Fleet) -> Result<Config, ConfigError> {
        let mut merged = toml::Table::new();
        for (text, what) in layers {
            let table: toml::Table =
                toml::from_str(text).map_err(|source| ConfigError::Syntax {
                    what: what.to_string(),
                    source,
                })?;
            merge(&mut merged, table);
        }
        let what = layers.iter().map(|l| l.1).collect::<Vec<_>>().join(" + ");
        let cfg: Config = merged
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Schema {
                what,
                message: e.message().trim().replace('\n', " "),
            })?;
        match fleet {
            Fleet::Configured => cfg.validate()?,
            Fleet::Elsewhere => {
                cfg.validate_settings()?;
                if !cfg.vehicles.is_empty() {
                    cfg.validate_vehicles()?;
                }
            }
        }
        Ok(cfg)
    }

    /// Loads `--config FILE` (or the embedded default) and lays
    /// `--scenario NAME|FILE` over it.
    pub fn load(config: Option<&Path>, scenario: Option<&str>) -> Result<Config, ConfigError> {
        Config::load_for(config, scenario, Fleet::Configured)
    }

    /// [`Config::load`] for a command whose fleet comes from elsewhere (a
    /// tlog): the config may have no `[[vehicle]]`; vehicles it does list
    /// are still checked.
    pub fn load_without_fleet(
        config: Option<&Path>,
        scenario: Option<&str>,
    ) -> Result<Config, ConfigError> {
        Config::load_for(config, scenario, Fleet::Elsewhere)
    }

    fn load_for(
        config: Option<&Path>,
        scenario: Option<&str>,
        fleet: Fleet,
    ) -> Result<Config, ConfigError> {
        let (base, base_name) = match config {
            Some(p) => (read(p)?, p.display().to_string()),
            None => (
                DEFAULT_TOML.to_string(),
                "embedded config/default.toml".to_string(),
            ),
        };
        match scenario {
            None => Config::from_layers_for(&[(&base, &base_name)], fleet),
            Some(s) => {
                let (text, name) = read_scenario(s)?;
                Config::from_layers_for(&[(&base, &base_name), (&text, &name)], fleet)
            }
        }
    }

    /// Checks every value; errors name the field and what is wrong.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_settings()?;
        self.validate_vehicles()
    }

    /// [`Config::validate`] but for the `[[vehicle]]` list, which a fleet
    /// from elsewhere replaces.
    fn validate_settings(&self) -> Result<(), ConfigError> {
        self.terminal.validate()?;
        self.grid.validate()?;
        self.safety.validate()?;
        let range_cells = self.safety.max_range_m / self.grid.cell_m;
        if range_cells > MAX_RANGE_CELLS {
            return Err(invalid(
                "safety.max_range_m",
                format!(
                    "is {range_cells:.0} cells of grid.cell_m = {} m, more than the {MAX_RANGE_CELLS} cells a plan may span",
                    self.grid.cell_m
                ),
            ));
        }
        self.plan.validate()?;
        self.spline.validate()?;
        self.mission.validate()?;
        self.level0.validate()?;
        for (field, v) in [
            ("limits.max_speed_mps", self.limits.max_speed_mps),
            ("limits.max_accel_mps2", self.limits.max_accel_mps2),
        ] {
            finite_gt0(field, v)?;
        }
        self.link
            .validate()
            .map_err(|e| invalid(format!("link.{}", e.field), e.detail))?;
        Ok(())
    }

    fn validate_vehicles(&self) -> Result<(), ConfigError> {
        if self.vehicles.is_empty() {
            return Err(invalid(
                "vehicle",
                "list is empty: add at least one [[vehicle]]",
            ));
        }
        // Identities are u32: a map, not a table indexed by the id.
        let mut seen: HashMap<u32, usize> = HashMap::with_capacity(self.vehicles.len());
        for (i, v) in self.vehicles.iter().enumerate() {
            let field = format!("vehicle[{i}]");
            if let Some(j) = seen.insert(v.sysid, i) {
                return Err(invalid(
                    format!("{field}.sysid"),
                    format!("{} is already used by vehicle[{j}]", v.sysid),
                ));
            }
            let given = [v.cell.is_some(), v.enu_m.is_some(), v.geo.is_some()];
            if given.iter().filter(|&&g| g).count() != 1 {
                return Err(invalid(
                    field,
                    format!(
                        "(sysid {}) needs exactly one of `cell`, `enu_m`, `geo`, got {}",
                        v.sysid,
                        given.iter().filter(|&&g| g).count()
                    ),
                ));
            }
            match v.position() {
                Some(Position::Cell(c)) => {
                    if i64::from(c.x).abs() > MAX_COORD_CELLS
                        || i64::from(c.y).abs() > MAX_COORD_CELLS
                    {
                        return Err(invalid(
                            format!("{field}.cell"),
                            format!(
                                "must be within {MAX_COORD_CELLS} cells of the terminal, got {c}"
                            ),
                        ));
                    }
                }
                Some(Position::EnuM(e)) => {
                    if let Some(x) = e.iter().find(|x| !x.is_finite()) {
                        return Err(invalid(
                            format!("{field}.enu_m"),
                            format!("must be finite, got {x}"),
                        ));
                    }
                }
                Some(Position::Geo { lat_deg, lon_deg }) => {
                    let g = Geo {
                        lat_deg,
                        lon_deg,
                        alt_m: self.terminal.alt_m,
                    };
                    g.validate(&format!("{field}.geo"))
                        .map_err(|e| invalid(format!("{field}.geo"), e.to_string()))?;
                }
                None => unreachable!("exactly one position was checked above"),
            }
            let (what, enu_m) = match v.position() {
                Some(Position::Cell(c)) => (
                    format!("cell {c}"),
                    [
                        f64::from(c.x) * self.grid.cell_m,
                        f64::from(c.y) * self.grid.cell_m,
                    ],
                ),
                Some(Position::EnuM(e)) => (format!("enu_m {e:?}"), e),
                Some(Position::Geo { lat_deg, lon_deg }) => {
                    let frame = LocalFrame::new(self.terminal.geo())
                        .map_err(|e| invalid("terminal", e.to_string()))?;
                    (
                        format!("geo [{lat_deg}, {lon_deg}]"),
                        frame.horizontal_enu_m(lat_deg, lon_deg),
                    )
                }
                None => unreachable!("exactly one position was checked above"),
            };
            self.safety
                .check_range(&what, enu_m)
                .map_err(|e| invalid(field.clone(), e.to_string()))?;
        }
        Ok(())
    }

    /// The fleet as the planner sees it: each vehicle's start cell by Z
    /// (positions in metres or degrees are mapped through the local ENU frame
    /// of the terminal).
    pub fn fleet(&self) -> Result<Vec<Vehicle>, ConfigError> {
        let frame =
            LocalFrame::new(self.terminal.geo()).map_err(|e| invalid("terminal", e.to_string()))?;
        self.vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let cell = match v.position() {
                    Some(Position::Cell(c)) => c,
                    Some(Position::EnuM([e, n])) => {
                        z_enu(e, n, self.grid.cell_m, &format!("vehicle[{i}].enu_m"))
                            .map_err(|e| invalid(format!("vehicle[{i}].enu_m"), e.to_string()))?
                    }
                    Some(Position::Geo { lat_deg, lon_deg }) => {
                        let [e, n] = frame.horizontal_enu_m(lat_deg, lon_deg);
                        z_enu(e, n, self.grid.cell_m, &format!("vehicle[{i}].geo"))
                            .map_err(|e| invalid(format!("vehicle[{i}].geo"), e.to_string()))?
                    }
                    None => {
                        return Err(invalid(
                            format!("vehicle[{i}]"),
                            "needs exactly one of `cell`, `enu_m`, `geo`",
                        ));
                    }
                };
                Ok(Vehicle {
                    sysid: v.sysid,
                    cell,
                })
            })
            .collect()
    }

    /// The configured fleet's MAVLink system ids, in the config's order, for
    /// `command`, which talks MAVLink to that fleet: an identity beyond
    /// 1..=255 is refused (naming its entry), never truncated. Offline
    /// planning (`plan`) takes any identity and does not call this.
    pub fn mavlink_sysids(&self, command: &str) -> Result<Vec<u8>, ConfigError> {
        self.vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| {
                u8::try_from(v.sysid)
                    .ok()
                    .filter(|&s| s >= 1)
                    .ok_or_else(|| {
                        invalid(
                            format!("vehicle[{i}].sysid"),
                            format!(
                                "{} is beyond a MAVLink system id (1..={MAX_MAVLINK_SYSID}): \
                                 `{command}` talks MAVLink; `plan` accepts it",
                                v.sysid
                            ),
                        )
                    })
            })
            .collect()
    }
}

fn read(p: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
        path: p.display().to_string(),
        source,
    })
}

/// A scenario's text and display name: a built-in name (with or without
/// `.toml`), else a file path.
pub fn read_scenario(name_or_path: &str) -> Result<(String, String), ConfigError> {
    let name = name_or_path.strip_suffix(".toml").unwrap_or(name_or_path);
    if let Some((n, text)) = SCENARIOS.iter().find(|(n, _)| *n == name) {
        return Ok((text.to_string(), format!("scenario {n}")));
    }
    std::fs::read_to_string(name_or_path)
        .map(|t| (t, name_or_path.to_string()))
        .map_err(|source| ConfigError::UnknownScenario {
            name: name_or_path.to_string(),
            source,
        })
}

/// Lays `top` over `base`: tables merge key by key, anything else replaces.
fn merge(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests;
