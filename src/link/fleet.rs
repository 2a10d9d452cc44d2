//! Fleet state: what the latest telemetry says about each system id — its
//! HEARTBEAT (type, autopilot, mode, armed, status), position
//! (GLOBAL_POSITION_INT, LOCAL_POSITION_NED), velocity, GPS fix and the time
//! of its last message; stale after a configurable silence.
//!
//! Pure bookkeeping fed by the hub: times are `Duration`s on the caller's
//! monotonic clock. Depends on `mavlink` and [`super::command`] (mode names).

use std::collections::BTreeMap;
use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{GpsFixType, MavAutopilot, MavModeFlag, MavState, MavType};

use super::command::{ModeFamily, mode_name};
use super::frame::Msg;

/// The last HEARTBEAT of a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    pub mavtype: MavType,
    pub autopilot: MavAutopilot,
    pub custom_mode: u32,
    pub armed: bool,
    pub system_status: MavState,
}

impl Heartbeat {
    /// Mode name for ArduPilot copters and PX4, else the number.
    pub fn mode(&self) -> String {
        let family = match self.autopilot {
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(ModeFamily::Px4),
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(ModeFamily::ArduCopter),
            _ => None,
        };
        family
            .and_then(|f| mode_name(f, self.custom_mode))
            .map(str::to_string)
            .unwrap_or_else(|| format!("mode {}", self.custom_mode))
    }
}

/// A position fix from GLOBAL_POSITION_INT.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalPosition {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Altitude above mean sea level, metres.
    pub alt_amsl_m: f64,
    /// Altitude above home, metres.
    pub alt_rel_m: f64,
    /// Velocity north, east, down in m/s.
    pub vel_ned_mps: [f64; 3],
    pub time_boot_ms: u32,
}

/// LOCAL_POSITION_NED: metres and m/s in the vehicle's local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPositionNed {
    pub pos_m: [f64; 3],
    pub vel_mps: [f64; 3],
    pub time_boot_ms: u32,
}

/// GPS_RAW_INT summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsStatus {
    pub fix: GpsFixType,
    pub satellites: u8,
}

/// A geodetic point a vehicle reported (HOME_POSITION, GPS_GLOBAL_ORIGIN).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Metres above mean sea level.
    pub alt_amsl_m: f64,
}

/// SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorHealth {
    pub present: u32,
    pub enabled: u32,
    pub health: u32,
}

/// MAV_SYS_STATUS_PREARM_CHECK: set in `health` once pre-arm checks pass.
pub const SENSOR_PREARM_CHECK: u32 = 0x1000_0000;

impl SensorHealth {
    /// Whether the vehicle says it may be armed: its pre-arm bit is healthy,
    /// or it does not report that bit at all (then only an ARM tells).
    pub fn armable(&self) -> bool {
        self.present & SENSOR_PREARM_CHECK == 0 || self.health & SENSOR_PREARM_CHECK != 0
    }
}

/// Everything known about one system id.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleState {
    pub system_id: u8,
    /// Component of the autopilot (the HEARTBEAT sender).
    pub component_id: u8,
    pub heartbeat: Option<Heartbeat>,
    /// `None` until a sample with a fix: ArduPilot reports lat = lon = 0
    /// before its GPS fix, and such samples are never stored.
    pub global: Option<GlobalPosition>,
    pub local: Option<LocalPositionNed>,
    pub gps: Option<GpsStatus>,
    /// The latest SYS_STATUS sensor bits.
    pub sensors: Option<SensorHealth>,
    /// HOME_POSITION.
    pub home: Option<GeoPoint>,
    /// GPS_GLOBAL_ORIGIN: the EKF origin, which LOCAL_POSITION_NED and
    /// local setpoints are relative to.
    pub origin: Option<GeoPoint>,
    /// The latest SYSTEM_TIME with a UTC: (µs since the Unix epoch, time_boot_ms).
    pub utc: Option<(u64, u32)>,
    /// The latest time_boot_ms of any message that carries one.
    pub time_boot_ms: Option<u32>,
    /// Times time_boot_ms went back by more than 5 s: the vehicle rebooted.
    pub reboots: u32,
    /// When the last message from this system id arrived.
    pub last_seen: Duration,
    pub messages: u64,
    /// GLOBAL_POSITION_INT samples dropped because they had no fix.
    pub unfixed_samples: u64,
}

/// One line of a fleet view.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleView {
    pub state: VehicleState,
    /// Seconds since the last message.
    pub age_s: f64,
    pub lost: bool,
}

/// Whether a HEARTBEAT's MAV_TYPE is something that moves on its own (not a
/// ground station, a tracker, a peripheral or a component).
pub fn is_vehicle_type(t: MavType) -> bool {
    use MavType::*;
    !matches!(
        t,
        MAV_TYPE_GCS
            | MAV_TYPE_ANTENNA_TRACKER
            | MAV_TYPE_ONBOARD_CONTROLLER
            | MAV_TYPE_GIMBAL
            | MAV_TYPE_ADSB
            | MAV_TYPE_CAMERA
            | MAV_TYPE_CHARGING_STATION
            | MAV_TYPE_FLARM
            | MAV_TYPE_SERVO
            | MAV_TYPE_ODID
            | MAV_TYPE_BATTERY
            | MAV_TYPE_PARACHUTE
            | MAV_TYPE_LOG
            | MAV_TYPE_OSD
            | MAV_TYPE_IMU
            | MAV_TYPE_GPS
            | MAV_TYPE_WINCH
            | MAV_TYPE_ILLUMINATOR
            | MAV_TYPE_GRIPPER
            | MAV_TYPE_RADIO
    )
}

/// time_boot_ms going back by more than this is a reboot, not reordering.
const REBOOT_BACK_MS: u32 = 5_000;

/// The time_boot_ms of the messages that carry one.
pub fn time_boot_ms(msg: &Msg) -> Option<u32> {
    Some(match msg {
        Msg::GLOBAL_POSITION_INT(d) => d.time_boot_ms,
        Msg::LOCAL_POSITION_NED(d) => d.time_boot_ms,
        Msg::SYSTEM_TIME(d) => d.time_boot_ms,
        Msg::ATTITUDE(d) => d.time_boot_ms,
        _ => return None,
    })
}

/// All vehicles heard, by system id.
#[derive(Debug, Clone)]
pub struct Fleet {
    vehicles: BTreeMap<u8, VehicleState>,
    stale_after: Duration,
    own_system_id: u8,
}

impl Fleet {
    pub fn new(own_system_id: u8, stale_after: Duration) -> Self {
        Self {
            vehicles: BTreeMap::new(),
            stale_after,
            own_system_id,
        }
    }

    /// Feeds one received message. Returns true if it came from a vehicle
    /// (not from a ground station, not from ourselves).
    pub fn update(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> bool {
        let Ok(sys) = u8::try_from(header.system_id) else {
            return false;
        };
        if sys == self.own_system_id {
            return false;
        }
        if let Msg::HEARTBEAT(hb) = msg {
            // Other ground stations, peripherals (a gimbal, a camera on the
            // vehicle's system id) and non-autopilot components do not make
            // a vehicle, nor take over its autopilot's entry.
            if !is_vehicle_type(hb.mavtype) || hb.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID {
                return false;
            }
        }
        let v = match self.vehicles.get_mut(&sys) {
            Some(v) => v,
            None => {
                // A vehicle is created by its autopilot's HEARTBEAT only.
                if !matches!(msg, Msg::HEARTBEAT(_)) {
                    return false;
                }
                self.vehicles.entry(sys).or_insert(VehicleState {
                    system_id: sys,
                    component_id: header.component_id,
                    heartbeat: None,
                    global: None,
                    local: None,
                    gps: None,
                    sensors: None,
                    home: None,
                    origin: None,
                    utc: None,
                    time_boot_ms: None,
                    reboots: 0,
                    last_seen: now,
                    messages: 0,
                    unfixed_samples: 0,
                })
            }
        };
        v.last_seen = now;
        v.messages += 1;
        if let Some(tb) = time_boot_ms(msg) {
            if v.time_boot_ms
                .is_some_and(|last| tb.saturating_add(REBOOT_BACK_MS) < last)
            {
                // Rebooted: what it said before no longer holds.
                v.reboots += 1;
                v.global = None;
                v.local = None;
                v.gps = None;
                v.sensors = None;
                v.home = None;
                v.origin = None;
                v.utc = None;
            }
            v.time_boot_ms = Some(tb);
        }
        match msg {
            Msg::HEARTBEAT(hb) => {
                v.component_id = header.component_id;
                v.heartbeat = Some(Heartbeat {
                    mavtype: hb.mavtype,
                    autopilot: hb.autopilot,
                    custom_mode: hb.custom_mode,
                    armed: hb
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    system_status: hb.system_status,
                });
            }
            Msg::GLOBAL_POSITION_INT(p) => {
                if p.lat == 0 && p.lon == 0 {
                    v.unfixed_samples += 1;
                } else {
                    v.global = Some(GlobalPosition {
                        lat_deg: f64::from(p.lat) * 1e-7,
                        lon_deg: f64::from(p.lon) * 1e-7,
                        alt_amsl_m: f64::from(p.alt) * 1e-3,
                        alt_rel_m: f64::from(p.relative_alt) * 1e-3,
                        vel_ned_mps: [
                            f64::from(p.vx) * 0.01,
                            f64::from(p.vy) * 0.01,
                            f64::from(p.vz) * 0.01,
                        ],
                        time_boot_ms: p.time_boot_ms,
                    });
                }
            }
            Msg::LOCAL_POSITION_NED(p) => {
                v.local = Some(LocalPositionNed {
                    pos_m: [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
                    vel_mps: [f64::from(p.vx), f64::from(p.vy), f64::from(p.vz)],
                    time_boot_ms: p.time_boot_ms,
                });
            }
            Msg::GPS_RAW_INT(g) => {
                v.gps = Some(GpsStatus {
                    fix: g.fix_type,
                    satellites: g.satellites_visible,
                });
            }
            Msg::SYS_STATUS(s) => {
                v.sensors = Some(SensorHealth {
                    present: s.onboard_control_sensors_present.bits(),
                    enabled: s.onboard_control_sensors_enabled.bits(),
                    health: s.onboard_control_sensors_health.bits(),
                });
            }
            Msg::HOME_POSITION(h) => {
                v.home = Some(GeoPoint {
                    lat_deg: f64::from(h.latitude) * 1e-7,
                    lon_deg: f64::from(h.longitude) * 1e-7,
                    alt_amsl_m: f64::from(h.altitude) * 1e-3,
                });
            }
            Msg::GPS_GLOBAL_ORIGIN(o) => {
                v.origin = Some(GeoPoint {
                    lat_deg: f64::from(o.latitude) * 1e-7,
                    lon_deg: f64::from(o.longitude) * 1e-7,
                    alt_amsl_m: f64::from(o.altitude) * 1e-3,
                });
            }
            Msg::SYSTEM_TIME(t) if t.time_unix_usec != 0 => {
                v.utc = Some((t.time_unix_usec, t.time_boot_ms));
            }
            _ => {}
        }
        true
    }

    pub fn get(&self, system_id: u8) -> Option<&VehicleState> {
        self.vehicles.get(&system_id)
    }

    /// Every vehicle with its age and whether it is lost.
    pub fn view(&self, now: Duration) -> Vec<VehicleView> {
        self.vehicles
            .values()
            .map(|v| {
                let age = now.saturating_sub(v.last_seen);
                VehicleView {
                    state: v.clone(),
                    age_s: age.as_secs_f64(),
                    lost: age > self.stale_after,
                }
            })
            .collect()
    }

    /// System ids silent for longer than the stale limit.
    pub fn lost(&self, now: Duration) -> Vec<u8> {
        self.view(now)
            .into_iter()
            .filter(|v| v.lost)
            .map(|v| v.state.system_id)
            .collect()
    }

    pub fn len(&self) -> usize {
        self.vehicles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    fn hdr(sys: u32) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: 1,
            sequence: 0,
        }
    }

    fn hb(mavtype: MavType, armed: bool) -> Msg {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        Msg::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: base,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn pos(lat: i32, lon: i32) -> Msg {
        Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 1000,
            lat,
            lon,
            alt: 488_000,
            relative_alt: 20_000,
            vx: 150,
            vy: -50,
            vz: 0,
            hdg: 0,
        })
    }

    fn s(v: f64) -> Duration {
        Duration::from_secs_f64(v)
    }

    #[test]
    fn heartbeat_creates_vehicle_and_positions_update_it_in_si_units() {
        let mut f = Fleet::new(255, s(3.0));
        assert!(
            !f.update(&hdr(1), &pos(1, 1), s(0.0)),
            "no vehicle before its heartbeat"
        );
        assert!(f.update(&hdr(1), &hb(MavType::MAV_TYPE_QUADROTOR, true), s(0.1)));
        f.update(&hdr(1), &pos(473_977_000, 85_455_000), s(0.2));
        let v = f.get(1).unwrap();
        let hb = v.heartbeat.unwrap();
        assert!(hb.armed);
        assert_eq!(hb.mode(), "GUIDED");
        let g = v.global.unwrap();
        assert!((g.lat_deg - 47.3977).abs() < 1e-9);
        assert_eq!(g.alt_amsl_m, 488.0);
        assert_eq!(g.alt_rel_m, 20.0);
        assert_eq!(g.vel_ned_mps, [1.5, -0.5, 0.0]);
    }

    #[test]
    fn unfixed_positions_are_never_stored() {
        let mut f = Fleet::new(255, s(3.0));
        f.update(&hdr(1), &hb(MavType::MAV_TYPE_QUADROTOR, false), s(0.0));
        f.update(&hdr(1), &pos(0, 0), s(0.1));
        let v = f.get(1).unwrap();
        assert!(v.global.is_none());
        assert_eq!(v.unfixed_samples, 1);
    }

    #[test]
    fn ground_stations_and_ourselves_are_not_vehicles() {
        let mut f = Fleet::new(255, s(3.0));
        f.update(&hdr(255), &hb(MavType::MAV_TYPE_QUADROTOR, false), s(0.0));
        f.update(&hdr(200), &hb(MavType::MAV_TYPE_GCS, false), s(0.0));
        f.update(
            &hdr(201),
            &hb(MavType::MAV_TYPE_ANTENNA_TRACKER, false),
            s(0.0),
        );
        assert!(f.is_empty());
        // A gimbal on a vehicle's system id leaves the autopilot's entry.
        f.update(&hdr(1), &hb(MavType::MAV_TYPE_QUADROTOR, false), s(0.0));
        let gimbal = MavHeader {
            component_id: 154,
            ..hdr(1)
        };
        assert!(!f.update(&gimbal, &hb(MavType::MAV_TYPE_GIMBAL, false), s(0.1)));
        let v = f.get(1).unwrap();
        assert_eq!(v.component_id, 1);
        assert_eq!(v.heartbeat.unwrap().mavtype, MavType::MAV_TYPE_QUADROTOR);
    }

    #[test]
    fn silent_vehicle_becomes_lost() {
        let mut f = Fleet::new(255, s(3.0));
        f.update(&hdr(1), &hb(MavType::MAV_TYPE_QUADROTOR, false), s(0.0));
        f.update(&hdr(2), &hb(MavType::MAV_TYPE_QUADROTOR, false), s(2.0));
        assert!(f.lost(s(3.0)).is_empty());
        assert_eq!(f.lost(s(3.5)), vec![1]);
        f.update(&hdr(1), &pos(5, 5), s(3.6));
        assert!(f.lost(s(3.7)).is_empty());
        let view = f.view(s(4.0));
        assert_eq!(view.len(), 2);
        assert!((view[1].age_s - 2.0).abs() < 1e-9);
    }
}
