//! The neutral mission model: a list of MAVLink mission items *without* the
//! home item, plus an optional planned home, and its two file formats
//! (QGroundControl `.plan` JSON in [`plan`], `QGC WPL 110` text in [`wpl`]).
//!
//! Coordinates follow MAVLink's param5/6/7: for global frames `x` is latitude
//! and `y` longitude in degrees (WGS84), `z` altitude in metres (its datum set
//! by the frame); for local frames `x`, `y` are metres. On the wire global
//! coordinates are degE7 integers, so [`MissionItem::wire_x`]/[`wire_y`] give
//! the exact values compared after a download.
//!
//! Pure data and parsing: depends on serde/serde_json only.
//!
//! [`wire_y`]: MissionItem::wire_y

pub mod plan;
pub mod wpl;

use crate::exit::{self, Coded};

/// MAV_FRAME numbers that mavdock treats as global (lat/lon in degrees).
const GLOBAL_FRAMES: [u8; 6] = [0, 3, 5, 6, 10, 11];
/// MAV_FRAME_MISSION: x/y are plain parameters, sent as integers.
const FRAME_MISSION: u8 = 2;

/// MAV_CMD_NAV_WAYPOINT.
pub const CMD_NAV_WAYPOINT: u16 = 16;
/// MAV_CMD_NAV_LAND.
pub const CMD_NAV_LAND: u16 = 21;
/// MAV_CMD_NAV_TAKEOFF.
pub const CMD_NAV_TAKEOFF: u16 = 22;
/// MAV_CMD_DO_CHANGE_SPEED.
pub const CMD_DO_CHANGE_SPEED: u16 = 178;
/// MAV_FRAME_GLOBAL (altitude AMSL).
pub const FRAME_GLOBAL: u8 = 0;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT (altitude above home).
pub const FRAME_GLOBAL_RELATIVE_ALT: u8 = 3;

/// One mission item, in MAVLink's own numbering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionItem {
    /// MAV_CMD number.
    pub command: u16,
    /// MAV_FRAME number.
    pub frame: u8,
    /// param1..param4 (NaN means "unset", as QGroundControl writes `null`).
    pub params: [f32; 4],
    /// param5: latitude in degrees (global frames) or x in metres.
    pub x: f64,
    /// param6: longitude in degrees (global frames) or y in metres.
    pub y: f64,
    /// param7: altitude in metres (datum from `frame`).
    pub z: f32,
    pub autocontinue: bool,
}

/// A geodetic point: degrees, degrees, metres AMSL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

/// A mission: items without home, and the planned home if the file has one.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mission {
    pub home: Option<GeoPoint>,
    pub items: Vec<MissionItem>,
}

/// A mission file that cannot be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum MissionFileError {
    #[error("cannot read mission file {path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{what}: {detail}")]
    Format { what: String, detail: String },
    /// `number` as [`item_label`] numbers items.
    #[error("{}: {detail}", item_label(*.number))]
    Item { number: usize, detail: String },
    #[error(
        "unknown mission file format for {path}: expected a .plan (JSON) or 'QGC WPL 110' file"
    )]
    UnknownFormat { path: std::path::PathBuf },
}

impl Coded for MissionFileError {
    fn exit_code(&self) -> u8 {
        // A missing or unreadable mission file is bad input too.
        let _ = self;
        exit::BAD_INPUT
    }
}

/// How every message numbers mission items: from 1, home not counted — the
/// numbers QGroundControl shows, the `seq` column of a WPL file and
/// ArduPilot's sequence numbers (whose item 0 is home). Item `number` is
/// `Mission::items[number - 1]`.
pub fn item_label(number: usize) -> String {
    format!("mission item {number} (counted from 1, home not counted)")
}

/// The two supported file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileFormat {
    Plan,
    Wpl,
}

impl FileFormat {
    /// From the file name: `.plan` is JSON, `.waypoints`/`.txt`/`.wpl` is WPL.
    pub fn from_path(path: &std::path::Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "plan" | "json" => Some(Self::Plan),
            "waypoints" | "txt" | "wpl" | "mission" => Some(Self::Wpl),
            _ => None,
        }
    }
}

impl Mission {
    /// Parses either format, recognised by content.
    pub fn parse(text: &str) -> Result<Self, MissionFileError> {
        let trimmed = text.trim_start();
        if trimmed.starts_with("QGC WPL") {
            wpl::parse(text)
        } else if trimmed.starts_with('{') {
            plan::parse(text)
        } else {
            Err(MissionFileError::Format {
                what: "mission file".into(),
                detail: "neither JSON (.plan) nor a 'QGC WPL 110' header".into(),
            })
        }
    }

    /// Reads a mission file of either format.
    pub fn read(path: &std::path::Path) -> Result<Self, MissionFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| MissionFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text)
    }

    /// Writes the mission in `format`.
    pub fn to_text(&self, format: FileFormat) -> String {
        match format {
            FileFormat::Plan => plan::write(self),
            FileFormat::Wpl => wpl::write(self),
        }
    }

    /// Checks every item; the first problem names the item.
    pub fn validate(&self) -> Result<(), MissionFileError> {
        if let Some(h) = &self.home
            && !(h.lat_deg.is_finite()
                && h.lon_deg.is_finite()
                && h.alt_m.is_finite()
                && h.lat_deg.abs() <= 90.0
                && h.lon_deg.abs() <= 180.0)
        {
            return Err(MissionFileError::Format {
                what: "planned home".into(),
                detail: format!("not a valid position: {h:?}"),
            });
        }
        if self.items.len() >= usize::from(u16::MAX) {
            return Err(MissionFileError::Format {
                what: "mission".into(),
                detail: format!("{} items, at most 65534 fit", self.items.len()),
            });
        }
        for (index, item) in self.items.iter().enumerate() {
            item.validate().map_err(|detail| MissionFileError::Item {
                number: index + 1,
                detail,
            })?;
        }
        Ok(())
    }
}

impl MissionItem {
    /// A waypoint at a global position, altitude relative to home.
    pub fn waypoint(lat_deg: f64, lon_deg: f64, rel_alt_m: f32) -> Self {
        Self {
            command: CMD_NAV_WAYPOINT,
            frame: FRAME_GLOBAL_RELATIVE_ALT,
            params: [0.0; 4],
            x: lat_deg,
            y: lon_deg,
            z: rel_alt_m,
            autocontinue: true,
        }
    }

    /// Whether `x`/`y` are latitude/longitude.
    pub fn is_global(&self) -> bool {
        GLOBAL_FRAMES.contains(&self.frame)
    }

    fn validate(&self) -> Result<(), String> {
        if !self.x.is_finite() || !self.y.is_finite() {
            // NaN coordinates are legal for commands without a position in
            // MAVLink floats, but they cannot go into MISSION_ITEM_INT.
            if self.is_global() {
                return Err(format!(
                    "command {} has a non-finite position x={} y={}",
                    self.command, self.x, self.y
                ));
            }
        }
        if self.is_global() && (self.x.abs() > 90.0 || self.y.abs() > 180.0) {
            return Err(format!(
                "latitude {} / longitude {} out of range",
                self.x, self.y
            ));
        }
        if !self.is_global() && self.frame != FRAME_MISSION {
            let scaled = (self.x * 1e4).abs().max((self.y * 1e4).abs());
            if scaled > f64::from(i32::MAX) {
                return Err(format!(
                    "local position {} / {} m too large",
                    self.x, self.y
                ));
            }
        }
        Ok(())
    }

    fn scale(&self) -> f64 {
        if self.is_global() {
            1e7
        } else if self.frame == FRAME_MISSION {
            1.0
        } else {
            1e4
        }
    }

    /// `x` as sent in MISSION_ITEM_INT (degE7, metres·1e4, or plain).
    pub fn wire_x(&self) -> i32 {
        to_wire(self.x, self.scale())
    }

    /// `y` as sent in MISSION_ITEM_INT.
    pub fn wire_y(&self) -> i32 {
        to_wire(self.y, self.scale())
    }

    /// Rebuilds `x`/`y` from wire integers for this item's frame.
    pub fn set_from_wire(&mut self, x: i32, y: i32) {
        let s = self.scale();
        self.x = f64::from(x) / s;
        self.y = f64::from(y) / s;
    }

    /// Compares two items as a vehicle stores them: positions at wire
    /// precision, deprecated `_INT` frames equal to their plain twins
    /// (ArduPilot reads frame 6 back as 3), params and altitude within 1e-3
    /// (autopilots keep some params in narrower types), NaN equal to NaN or 0.
    pub fn same_on_vehicle(&self, other: &Self) -> bool {
        fn close(a: f32, b: f32) -> bool {
            let (a, b) = (
                if a.is_nan() { 0.0 } else { a },
                if b.is_nan() { 0.0 } else { b },
            );
            (a - b).abs() <= 1e-3 * (1.0 + a.abs().max(b.abs()))
        }
        self.command == other.command
            && normal_frame(self.frame) == normal_frame(other.frame)
            && self.wire_x() == other.wire_x()
            && self.wire_y() == other.wire_y()
            && close(self.z, other.z)
            && self
                .params
                .iter()
                .zip(&other.params)
                .all(|(a, b)| close(*a, *b))
            && self.autocontinue == other.autocontinue
    }
}

/// Frame numbers with the deprecated `_INT` variants folded onto their twins.
pub fn normal_frame(frame: u8) -> u8 {
    match frame {
        5 => 0,
        6 => 3,
        11 => 10,
        f => f,
    }
}

fn to_wire(v: f64, scale: f64) -> i32 {
    if v.is_finite() {
        (v * scale)
            .round()
            .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_coordinates_round_to_deg_e7() {
        let mut item = MissionItem::waypoint(47.397_742_123_4, 8.545_594_987_6, 20.0);
        assert_eq!(item.wire_x(), 473_977_421);
        assert_eq!(item.wire_y(), 85_455_950);
        let copy = item;
        item.set_from_wire(item.wire_x(), item.wire_y());
        assert!(item.same_on_vehicle(&copy));
    }

    #[test]
    fn same_on_vehicle_folds_int_frames_and_tolerates_float_noise() {
        let a = MissionItem::waypoint(1.0, 2.0, 20.0);
        let mut b = a;
        b.frame = 6;
        b.z = 20.000_01;
        assert!(a.same_on_vehicle(&b));
        b.x = 1.000_001;
        assert!(!a.same_on_vehicle(&b));
    }

    #[test]
    fn validate_names_the_item() {
        let mut m = Mission {
            home: None,
            items: vec![MissionItem::waypoint(1.0, 2.0, 3.0); 3],
        };
        assert!(m.validate().is_ok());
        m.items[2].x = 91.0;
        let err = m.validate().unwrap_err().to_string();
        // The third item: number 3 in every message.
        assert!(
            err.starts_with("mission item 3 (counted from 1, home not counted):"),
            "{err}"
        );
        m.items[2].x = f64::NAN;
        assert!(m.validate().is_err());
    }
}
