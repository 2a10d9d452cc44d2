//! One simulated ArduCopter-like vehicle: modes, arming, commands, mission
//! execution, guidance, telemetry streams.
//!
//! An I/O-free state machine: [`Vehicle::handle`] takes a received message,
//! [`Vehicle::step`] advances one physics step, and both append the messages
//! to send to the vehicle's outbox. Time is the fleet's simulation clock in
//! microseconds, passed in. Depends on `dynamics`, `mission`, `geo`.
// MISSION_ITEM / MISSION_REQUEST and the *_INT frames are deprecated in the
// XML but still used by ArduPilot and its ground stations.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_RAW_INT_DATA, GpsFixType, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA,
    MESSAGE_INTERVAL_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_REACHED_DATA, MavAutopilot, MavCmd,
    MavDataStream, MavFrame, MavMessage, MavModeFlag, MavParamType, MavProtocolCapability,
    MavResult, MavSeverity, MavState, MavSysStatusSensor, MavSysStatusSensorExtended, MavType,
    MissionState, PARAM_VALUE_DATA, PositionTargetTypemask, STATUSTEXT_DATA, SYS_STATUS_DATA,
    SYSTEM_TIME_DATA,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::dynamics::{self, Body, GaussMarkov2, GpsNoise, Limits, Wind};
use crate::geo::LocalFrame;
use crate::mission::{MissionEvent, MissionItem, MissionServer, Peer, is_absolute_alt};

/// ArduCopter flight modes, numbered as ArduCopter's custom_mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Mode {
    Stabilize = 0,
    AltHold = 2,
    Auto = 3,
    Guided = 4,
    Loiter = 5,
    Rtl = 6,
    Land = 9,
    Brake = 17,
}

impl Mode {
    pub fn from_custom(n: u32) -> Option<Mode> {
        Some(match n {
            0 => Mode::Stabilize,
            2 => Mode::AltHold,
            3 => Mode::Auto,
            4 => Mode::Guided,
            5 => Mode::Loiter,
            6 => Mode::Rtl,
            9 => Mode::Land,
            17 => Mode::Brake,
            _ => return None,
        })
    }

    pub fn custom(self) -> u32 {
        self as u32
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Stabilize => "STABILIZE",
            Mode::AltHold => "ALT_HOLD",
            Mode::Auto => "AUTO",
            Mode::Guided => "GUIDED",
            Mode::Loiter => "LOITER",
            Mode::Rtl => "RTL",
            Mode::Land => "LAND",
            Mode::Brake => "BRAKE",
        }
    }

    /// Modes that need a position estimate (refused before the GPS fix).
    fn needs_position(self) -> bool {
        matches!(
            self,
            Mode::Auto | Mode::Guided | Mode::Loiter | Mode::Rtl | Mode::Brake
        )
    }
}

/// Per-vehicle settings resolved from the fleet configuration.
#[derive(Debug, Clone)]
pub struct VehicleParams {
    pub sysid: u8,
    pub limits: Limits,
    pub wind: Wind,
    pub gps_noise: GpsNoise,
    /// Simulation seconds from boot to the first GPS fix.
    pub gps_fix_s: f64,
    /// Disarm after this long armed on the ground (0 = never), ArduPilot DISARM_DELAY.
    pub disarm_delay_s: f64,
    /// Request upload items with legacy MISSION_REQUEST.
    pub legacy_mission_request: bool,
    /// Default interval of SYS_STATUS, GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED.
    pub telemetry_interval_us: u64,
    /// Seed of this vehicle's physics randomness (wind gusts, GPS error).
    pub seed: u64,
}

/// Messages the vehicle can stream, with ArduPilot-like default intervals.
const STREAM_IDS: [u32; 9] = [0, 1, 2, 24, 30, 32, 33, 42, 242];

/// Seconds a velocity setpoint stays in force without a refresh (ArduPilot: 3 s).
const VELOCITY_TIMEOUT_US: u64 = 3_000_000;
/// Default waypoint acceptance radius (ArduPilot WPNAV_RADIUS 2 m).
const DEFAULT_ACCEPT_RADIUS_M: f64 = 2.0;
/// Height reached counts when within this of the target.
const ALT_TOLERANCE_M: f64 = 0.5;
/// RTL return altitude (ArduPilot RTL_ALT 15 m).
const RTL_ALT_M: f64 = 15.0;
/// Below this height LAND descends at `land_speed_mps` (ArduPilot LAND_ALT_LOW 10 m).
const LAND_SLOW_BELOW_M: f64 = 10.0;
/// Horizontal position gain (1/s) and cross-track gain (1/s).
const KP_XY: f64 = 1.0;
const K_CROSS: f64 = 1.5;
const KP_Z: f64 = 1.0;
/// Parameter values sent to ground stations: (name, value).
const PARAM_NAMES: [&str; 5] = [
    "SYSID_THISMAV",
    "WPNAV_SPEED",
    "LAND_SPEED",
    "DISARM_DELAY",
    "RTL_ALT",
];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Nav {
    /// On the ground, motors idle or off.
    Idle,
    /// Hold a position (ENU).
    Hold([f64; 3]),
    /// Fly the straight leg from `from` to `to` at `speed_mps`, stopping at the end if `stop`.
    Leg {
        from: [f64; 2],
        to: [f64; 3],
        speed_mps: f64,
        stop: bool,
    },
    /// Follow a velocity (ENU) until the deadline.
    Velocity { vel: [f64; 3], until_us: u64 },
    /// Climb vertically to `alt_m` above ground.
    Takeoff { xy: [f64; 2], alt_m: f64 },
    /// Descend at `xy` until touchdown, then disarm.
    Land { xy: [f64; 2] },
    /// RTL: climb, then fly home, then land.
    RtlClimb { alt_m: f64 },
}

/// Phase of the current mission item in AUTO.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ItemPhase {
    /// Flying to / executing it.
    Going,
    /// Reached; holding until the given time.
    Holding { until_us: u64 },
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    default_us: u64,
    interval_us: u64,
    next_us: u64,
}

/// A snapshot of a vehicle's true state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VehicleTruth {
    pub sysid: u8,
    /// Simulation time, seconds since the fleet started.
    pub time_s: f64,
    pub pos_enu_m: [f64; 3],
    pub vel_enu_mps: [f64; 3],
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub mode: Mode,
    pub armed: bool,
    pub landed: bool,
    /// Current mission item.
    pub mission_seq: u16,
}

/// One simulated vehicle.
pub struct Vehicle {
    p: VehicleParams,
    frame: LocalFrame,
    body: Body,
    mode: Mode,
    armed: bool,
    landed: bool,
    gps_fix: bool,
    home_enu_m: [f64; 3],
    home_set: bool,
    rng: ChaCha8Rng,
    gust: GaussMarkov2,
    gps_err: GaussMarkov2,
    mission: MissionServer,
    current: u16,
    last_item: u16,
    mission_started: bool,
    mission_complete: bool,
    phase: ItemPhase,
    nav: Nav,
    speed_mps: f64,
    landed_armed_since_us: Option<u64>,
    streams: Vec<Stream>,
    out: Vec<MavMessage>,
    /// UTC (µs since the Unix epoch) at simulation time 0: the vehicle's
    /// simulated real-time clock is this plus its boot time, so it runs at
    /// the speed-up like everything else it does.
    utc_epoch_us: u64,
}

fn norm2(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

fn clamp2(v: [f64; 2], max: f64) -> [f64; 2] {
    let n = norm2(v);
    if n > max && n > 0.0 {
        [v[0] * max / n, v[1] * max / n]
    } else {
        v
    }
}

fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text.into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// Milliseconds from UTC `now_utc_ms` (since the Unix epoch) to the next
/// time of day `hour:min:sec` (whole second), as ArduPilot's
/// `AP_RTC::get_time_utc` with ms = 0: matching starts at the first field
/// that is not -1 (hour = -1 and min = 10 means "10 minutes past the next
/// hour"), a time already past wraps to its next occurrence, and all three
/// -1 means no wait.
pub fn ms_until_utc(now_utc_ms: u64, hour: i32, min: i32, sec: i32) -> u64 {
    let largest = if hour != -1 {
        4
    } else if min != -1 {
        3
    } else if sec != -1 {
        2
    } else {
        return 0;
    };
    let day_ms = now_utc_ms % 86_400_000;
    let (cur_h, cur_m, cur_s, cur_ms) = (
        (day_ms / 3_600_000) as i64,
        (day_ms / 60_000 % 60) as i64,
        (day_ms / 1000 % 60) as i64,
        (day_ms % 1000) as i64,
    );
    let mut total = -cur_ms; // target ms = 0
    total += (i64::from(sec) - cur_s) * 1000;
    if largest == 2 && total < 0 {
        return (total + 60_000) as u64;
    }
    if largest >= 3 {
        total += (i64::from(min) - cur_m) * 60_000;
    }
    if largest == 3 && total < 0 {
        return (total + 3_600_000) as u64;
    }
    if largest == 4 {
        total += (i64::from(hour) - cur_h) * 3_600_000;
        if total < 0 {
            return (total + 86_400_000) as u64;
        }
    }
    total.max(0) as u64
}

impl Vehicle {
    /// A vehicle at `start_enu_m` (up > 0 starts it hovering in LOITER, armed).
    pub fn new(p: VehicleParams, frame: LocalFrame, start_enu_m: [f64; 3]) -> Self {
        let tele = p.telemetry_interval_us;
        let streams = STREAM_IDS
            .iter()
            .map(|&id| {
                let default_us = match id {
                    0 | 2 | 42 | 242 => 1_000_000,
                    30 => 250_000,
                    _ => tele,
                };
                Stream {
                    id,
                    default_us,
                    interval_us: default_us,
                    next_us: 0,
                }
            })
            .collect();
        let hovering = start_enu_m[2] > 0.0;
        let mut v = Vehicle {
            rng: ChaCha8Rng::seed_from_u64(p.seed),
            mission: MissionServer::new(p.legacy_mission_request),
            speed_mps: p.limits.cruise_speed_mps.min(p.limits.max_speed_mps),
            p,
            frame,
            body: Body {
                pos_enu_m: start_enu_m,
                vel_enu_mps: [0.0; 3],
            },
            mode: if hovering {
                Mode::Loiter
            } else {
                Mode::Stabilize
            },
            armed: hovering,
            landed: !hovering,
            gps_fix: false,
            home_enu_m: [start_enu_m[0], start_enu_m[1], 0.0],
            home_set: false,
            gust: GaussMarkov2::default(),
            gps_err: GaussMarkov2::default(),
            current: 0,
            last_item: 0,
            mission_started: false,
            mission_complete: false,
            phase: ItemPhase::Going,
            nav: if hovering {
                Nav::Hold(start_enu_m)
            } else {
                Nav::Idle
            },
            landed_armed_since_us: None,
            streams,
            out: Vec::new(),
            utc_epoch_us: 0,
        };
        if hovering {
            // A vehicle configured in the air already has its fix and home.
            v.gps_fix = true;
            v.home_set = true;
        }
        v
    }

    pub fn sysid(&self) -> u8 {
        self.p.sysid
    }

    /// Sets the UTC at simulation time 0 (µs since the Unix epoch).
    pub fn set_utc_epoch_us(&mut self, utc_epoch_us: u64) {
        self.utc_epoch_us = utc_epoch_us;
    }

    /// The vehicle's UTC at simulation time `now_us`, µs since the Unix epoch.
    pub fn utc_us(&self, now_us: u64) -> u64 {
        self.utc_epoch_us.saturating_add(now_us)
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn body(&self) -> &Body {
        &self.body
    }

    pub fn mission(&self) -> &MissionServer {
        &self.mission
    }

    /// Messages produced since the last call.
    pub fn drain_outbox(&mut self) -> std::vec::Drain<'_, MavMessage> {
        self.out.drain(..)
    }

    pub fn truth(&self, now_us: u64) -> VehicleTruth {
        let g = self.frame.to_geo(self.body.pos_enu_m);
        VehicleTruth {
            sysid: self.p.sysid,
            time_s: now_us as f64 * 1e-6,
            pos_enu_m: self.body.pos_enu_m,
            vel_enu_mps: self.body.vel_enu_mps,
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            alt_m: g.alt_m,
            mode: self.mode,
            armed: self.armed,
            landed: self.landed,
            mission_seq: self.current,
        }
    }

    /// Preloads a mission (item 0 = home) and, if `start`, arms and starts it in AUTO.
    pub fn preload_mission(&mut self, items: Vec<MissionItem>, start: bool) {
        self.mission.set_items(items);
        self.current = if self.mission.is_empty() { 0 } else { 1 };
        if start && !self.mission.is_empty() {
            self.gps_fix = true;
            self.home_set = true;
            self.armed = true;
            self.set_mode(Mode::Auto, 0);
        }
    }

    /// The position the autopilot believes (truth plus GPS error).
    fn est_pos(&self) -> [f64; 3] {
        [
            self.body.pos_enu_m[0] + self.gps_err.value[0],
            self.body.pos_enu_m[1] + self.gps_err.value[1],
            self.body.pos_enu_m[2],
        ]
    }

    fn home_item(&self) -> MissionItem {
        let g = self.frame.to_geo(self.home_enu_m);
        MissionItem {
            frame: MavFrame::MAV_FRAME_GLOBAL,
            z: g.alt_m as f32,
            ..MissionItem::waypoint(g.lat_deg, g.lon_deg, 0.0)
        }
    }

    fn text(&mut self, severity: MavSeverity, text: &str) {
        self.out.push(statustext(severity, text));
    }

    // ----- messages in -------------------------------------------------------

    /// Handles one received message from `from` at simulation time `now_us`.
    pub fn handle(&mut self, from: Peer, msg: &MavMessage, now_us: u64) {
        if from.sysid == self.p.sysid {
            return; // our own traffic echoed back
        }
        if let Some(t) = target_of(msg)
            && t != 0
            && t != self.p.sysid
        {
            return;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(from, c.command, params, now_us);
            }
            MavMessage::COMMAND_INT(c) => {
                // None of the supported commands takes a position, so x and y
                // (degE7 or raw integers) are passed through as plain numbers.
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(from, c.command, params, now_us);
            }
            MavMessage::SET_MODE(m) => {
                let result = if m
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                {
                    self.try_set_mode(m.custom_mode, now_us)
                } else {
                    MavResult::MAV_RESULT_UNSUPPORTED
                };
                self.ack(from, MavCmd::MAV_CMD_DO_SET_MODE, result);
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                let interval = if r.start_stop == 0 || r.req_message_rate == 0 {
                    0
                } else {
                    1_000_000 / u64::from(r.req_message_rate)
                };
                for id in data_stream_ids(r.req_stream_id) {
                    self.set_interval(*id, interval, now_us);
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
                let frame_ok = matches!(
                    s.coordinate_frame,
                    MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_OFFSET_NED
                );
                if frame_ok {
                    let base = if s.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED {
                        self.home_enu_m
                    } else {
                        self.est_pos()
                    };
                    let pos = [
                        base[0] + f64::from(s.y),
                        base[1] + f64::from(s.x),
                        base[2] - f64::from(s.z),
                    ];
                    let vel = [f64::from(s.vy), f64::from(s.vx), -f64::from(s.vz)];
                    self.guided_target(s.type_mask, pos, vel, now_us);
                }
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(s) => {
                let g = crate::geo::Geo {
                    lat_deg: f64::from(s.lat_int) * 1e-7,
                    lon_deg: f64::from(s.lon_int) * 1e-7,
                    alt_m: f64::from(s.alt),
                };
                let mut pos = self.frame.to_enu(g);
                if !is_absolute_alt(s.coordinate_frame) {
                    pos[2] = f64::from(s.alt) + self.home_enu_m[2];
                }
                let vel = [f64::from(s.vy), f64::from(s.vx), -f64::from(s.vz)];
                self.guided_target(s.type_mask, pos, vel, now_us);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..PARAM_NAMES.len() {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let idx = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < PARAM_NAMES.len())
                } else {
                    let name = r.param_id.to_str().unwrap_or("");
                    PARAM_NAMES.iter().position(|n| *n == name)
                };
                if let Some(i) = idx {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_SET(s) => {
                let name = s.param_id.to_str().unwrap_or("").to_owned();
                if let Some(i) = PARAM_NAMES.iter().position(|n| *n == name) {
                    self.set_param(i, f64::from(s.param_value));
                    self.send_param(i);
                }
            }
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_SET_CURRENT(_) => {
                let home = self.home_item();
                let mut out = std::mem::take(&mut self.out);
                let ev = self.mission.handle(from, msg, now_us, home, &mut out);
                self.out = out;
                if let Some(ev) = ev {
                    self.on_mission_event(ev, now_us);
                }
            }
            _ => {}
        }
    }

    fn on_mission_event(&mut self, ev: MissionEvent, now_us: u64) {
        match ev {
            MissionEvent::Replaced => {
                self.text(MavSeverity::MAV_SEVERITY_INFO, "Flight plan received");
                self.mission_started = false;
                self.mission_complete = false;
                self.last_item = 0;
                if self.mode == Mode::Auto && !self.mission.is_empty() {
                    self.current = self.current.clamp(1, self.mission.len() - 1);
                    self.mission_started = true;
                    self.start_item(now_us);
                } else {
                    self.current = if self.mission.is_empty() { 0 } else { 1 };
                }
            }
            MissionEvent::Cleared => {
                self.current = 0;
                self.mission_started = false;
                self.mission_complete = false;
                if self.mode == Mode::Auto {
                    self.hold_here();
                }
            }
            MissionEvent::SetCurrent(seq) => {
                self.set_current(seq, now_us);
            }
        }
    }

    fn set_current(&mut self, seq: u16, now_us: u64) {
        self.current = seq.max(1).min(self.mission.len().saturating_sub(1));
        self.mission_complete = false;
        if self.mode == Mode::Auto {
            self.start_item(now_us);
        }
        self.emit(42, now_us);
    }

    fn send_param(&mut self, i: usize) {
        let v = match i {
            0 => f64::from(self.p.sysid),
            1 => self.speed_mps * 100.0,
            2 => self.p.limits.land_speed_mps * 100.0,
            3 => self.p.disarm_delay_s,
            _ => RTL_ALT_M * 100.0,
        };
        self.out.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: v as f32,
            param_count: PARAM_NAMES.len() as u16,
            param_index: i as u16,
            param_id: PARAM_NAMES[i].into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
    }

    fn set_param(&mut self, i: usize, v: f64) {
        if !v.is_finite() {
            return;
        }
        match i {
            1 if v > 0.0 => self.speed_mps = (v / 100.0).min(self.p.limits.max_speed_mps),
            2 if v > 0.0 => self.p.limits.land_speed_mps = v / 100.0,
            3 if v >= 0.0 => self.p.disarm_delay_s = v,
            _ => {} // read-only here
        }
    }

    fn ack(&mut self, to: Peer, command: MavCmd, result: MavResult) {
        self.out.push(Self::ack_msg(to, command, result));
    }

    fn ack_msg(to: Peer, command: MavCmd, result: MavResult) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: to.sysid,
            target_component: to.compid,
        })
    }

    fn command(&mut self, from: Peer, cmd: MavCmd, p: [f32; 7], now_us: u64) {
        use MavCmd::*;
        // The ack goes out before anything the command causes (mode reports,
        // MISSION_ITEM_REACHED of do-items, ...), as a client waits for it first.
        let mark = self.out.len();
        let mut after = Vec::new();
        let result = match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                self.arm_disarm(p[0] > 0.5, (p[1] - 21196.0).abs() < 0.5, now_us)
            }
            MAV_CMD_NAV_TAKEOFF => {
                if self.mode != Mode::Guided || !self.armed || !self.landed {
                    MavResult::MAV_RESULT_FAILED
                } else if !(p[6].is_finite() && p[6] > 0.0) {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    let pos = self.est_pos();
                    self.nav = Nav::Takeoff {
                        xy: [pos[0], pos[1]],
                        alt_m: f64::from(p[6]),
                    };
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_DO_SET_MODE => {
                if (p[0] as u32) & 1 == 1 {
                    self.try_set_mode(p[1] as u32, now_us)
                } else {
                    MavResult::MAV_RESULT_UNSUPPORTED
                }
            }
            MAV_CMD_MISSION_START => {
                if self.mission.is_empty() || !self.gps_fix {
                    MavResult::MAV_RESULT_FAILED
                } else if self.mission_state() == MissionState::MISSION_STATE_ACTIVE {
                    // As ArduCopter: a repeated MISSION_START (a ground station
                    // re-sending after a lost ACK) switches to AUTO, which it
                    // already is, and starts the mission only if it is not
                    // already running: the running mission goes on untouched.
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    let n = self.mission.len();
                    let first = (p[0] as u16).clamp(1, n - 1);
                    let last = if p[1] as u16 >= first {
                        (p[1] as u16).min(n - 1)
                    } else {
                        0
                    };
                    self.current = first;
                    self.last_item = last;
                    self.mission_complete = false;
                    self.mission_started = false;
                    self.mode = Mode::Auto;
                    self.enter_auto(now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_DO_CHANGE_SPEED => {
                if p[1] > 0.0 && p[1].is_finite() {
                    self.change_speed(f64::from(p[1]));
                    MavResult::MAV_RESULT_ACCEPTED
                } else if p[1] == -1.0 {
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                if !STREAM_IDS.contains(&id) {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    let us = if p[1] < 0.0 {
                        0
                    } else if p[1] == 0.0 {
                        self.stream(id).map_or(0, |s| s.default_us)
                    } else {
                        p[1] as u64
                    };
                    self.set_interval(id, us, now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let interval_us = match self.stream(id) {
                    Some(s) if s.interval_us == 0 => -1,
                    Some(s) => s.interval_us as i32,
                    None => 0,
                };
                after.push(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                    interval_us,
                    message_id: id as u16,
                }));
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                if id == 148 {
                    after.push(self.autopilot_version());
                    MavResult::MAV_RESULT_ACCEPTED
                } else if STREAM_IDS.contains(&id) {
                    if id == 242 && !self.home_set {
                        MavResult::MAV_RESULT_FAILED
                    } else {
                        after.push(self.message(id, now_us));
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                after.push(self.autopilot_version());
                MavResult::MAV_RESULT_ACCEPTED
            }
            MAV_CMD_GET_HOME_POSITION => {
                if self.home_set {
                    after.push(self.message(242, now_us));
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_FAILED
                }
            }
            MAV_CMD_DO_SET_MISSION_CURRENT => {
                let seq = p[0] as u16;
                if p[0] >= 0.0 && seq < self.mission.len() {
                    self.set_current(seq, now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_DENIED
                }
            }
            MAV_CMD_NAV_LAND => self.try_set_mode(Mode::Land.custom(), now_us),
            MAV_CMD_NAV_RETURN_TO_LAUNCH => self.try_set_mode(Mode::Rtl.custom(), now_us),
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        let ack = Self::ack_msg(from, cmd, result);
        self.out.insert(mark, ack);
        self.out.append(&mut after);
    }

    fn autopilot_version(&self) -> MavMessage {
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            uid: u64::from(self.p.sysid),
            // 4.5.0 official, encoded as ArduPilot does (major, minor, patch, type).
            flight_sw_version: (4 << 24) | (5 << 16) | 255,
            ..Default::default()
        })
    }

    fn arm_disarm(&mut self, arm: bool, force: bool, now_us: u64) -> MavResult {
        if arm {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !self.gps_fix && !force {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "PreArm: GPS 1: Bad fix");
                return MavResult::MAV_RESULT_FAILED;
            }
            if matches!(self.mode, Mode::Land | Mode::Rtl) && !force {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: Mode not armable");
                return MavResult::MAV_RESULT_FAILED;
            }
            self.armed = true;
            self.landed_armed_since_us = Some(now_us);
            // ArduPilot resets home to where it arms.
            let pos = self.est_pos();
            self.home_enu_m = [pos[0], pos[1], 0.0];
            self.home_set = true;
            self.text(MavSeverity::MAV_SEVERITY_INFO, "Arming motors");
            self.emit(242, now_us);
            if self.mode == Mode::Auto {
                self.enter_auto(now_us);
            }
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            if !self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !self.landed && !force {
                return MavResult::MAV_RESULT_FAILED;
            }
            self.disarm();
            MavResult::MAV_RESULT_ACCEPTED
        }
    }

    fn disarm(&mut self) {
        self.armed = false;
        self.landed_armed_since_us = None;
        self.nav = Nav::Idle;
        self.text(MavSeverity::MAV_SEVERITY_INFO, "Disarming motors");
    }

    fn try_set_mode(&mut self, custom: u32, now_us: u64) -> MavResult {
        let Some(mode) = Mode::from_custom(custom) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        if mode.needs_position() && !self.gps_fix {
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mode change failed: requires position",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        if mode == Mode::Auto && self.mission.is_empty() {
            self.text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mode change failed: no mission",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        self.set_mode(mode, now_us);
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn set_mode(&mut self, mode: Mode, now_us: u64) {
        let was = self.mode;
        self.mode = mode;
        if mode == was && mode == Mode::Auto {
            return;
        }
        match mode {
            Mode::Auto => self.enter_auto(now_us),
            Mode::Land => {
                if !self.landed {
                    let p = self.est_pos();
                    self.nav = Nav::Land { xy: [p[0], p[1]] };
                }
            }
            Mode::Rtl => {
                if !self.landed {
                    self.nav = Nav::RtlClimb {
                        alt_m: self.body.pos_enu_m[2].max(RTL_ALT_M),
                    };
                }
            }
            _ => self.hold_here(),
        }
    }

    fn hold_here(&mut self) {
        self.nav = if self.landed {
            Nav::Idle
        } else {
            Nav::Hold(self.est_pos())
        };
    }

    fn change_speed(&mut self, speed_mps: f64) {
        self.speed_mps = speed_mps.min(self.p.limits.max_speed_mps);
        if let Nav::Leg { speed_mps, .. } = &mut self.nav {
            *speed_mps = self.speed_mps;
        }
    }

    fn guided_target(
        &mut self,
        mask: PositionTargetTypemask,
        pos: [f64; 3],
        vel: [f64; 3],
        now_us: u64,
    ) {
        if self.mode != Mode::Guided || self.landed || !self.armed {
            return; // ArduPilot ignores setpoints outside GUIDED or on the ground
        }
        let bits = mask.bits();
        let pos_used = bits & 0b111 != 0b111;
        let vel_used = bits & 0b111000 != 0b111000;
        if pos_used && pos.iter().all(|v| v.is_finite()) {
            let here = self.est_pos();
            self.nav = Nav::Leg {
                from: [here[0], here[1]],
                to: pos,
                speed_mps: self.speed_mps,
                stop: true,
            };
        } else if vel_used && vel.iter().all(|v| v.is_finite()) {
            self.nav = Nav::Velocity {
                vel,
                until_us: now_us.saturating_add(VELOCITY_TIMEOUT_US),
            };
        }
    }

    // ----- mission execution -------------------------------------------------

    fn enter_auto(&mut self, now_us: u64) {
        if self.mission.is_empty() {
            return;
        }
        if self.current == 0 || self.current >= self.mission.len() {
            self.current = 1;
        }
        if self.mission_complete {
            self.current = 1;
            self.mission_complete = false;
        }
        if !self.armed {
            // Waits on the ground until armed (then starts from arm_disarm).
            self.nav = Nav::Idle;
            return;
        }
        self.mission_started = true;
        self.start_item(now_us);
    }

    fn item_enu(&self, it: &MissionItem) -> [f64; 3] {
        let here = self.est_pos();
        let (e, n) = if it.x == 0 && it.y == 0 {
            (here[0], here[1])
        } else {
            let g = self.frame.to_enu(crate::geo::Geo {
                lat_deg: f64::from(it.x) * 1e-7,
                lon_deg: f64::from(it.y) * 1e-7,
                alt_m: 0.0,
            });
            (g[0], g[1])
        };
        let up = if is_absolute_alt(it.frame) {
            f64::from(it.z) - self.frame.origin().alt_m
        } else {
            f64::from(it.z) + self.home_enu_m[2]
        };
        [e, n, up]
    }

    /// Whether the vehicle should stop at item `seq` rather than fly through it.
    fn stops_at(&self, seq: u16, it: &MissionItem) -> bool {
        if it.params[0] > 0.0 {
            return true;
        }
        let end = if self.last_item > 0 {
            self.last_item
        } else {
            self.mission.len() - 1
        };
        let next_nav = (seq + 1..=end).find_map(|s| self.mission.item(s).filter(|i| i.is_nav()));
        match next_nav {
            None => true,
            Some(n) => !matches!(n.command, MavCmd::MAV_CMD_NAV_WAYPOINT),
        }
    }

    fn start_item(&mut self, now_us: u64) {
        // Do-commands run at once; loop so a run of them completes in one step.
        loop {
            let Some(it) = self.mission.item(self.current).copied() else {
                self.finish_mission();
                return;
            };
            self.phase = ItemPhase::Going;
            let here = self.est_pos();
            match it.command {
                MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                    if it.params[1] > 0.0 {
                        self.change_speed(f64::from(it.params[1]));
                    }
                    if !self.advance(now_us) {
                        return;
                    }
                }
                MavCmd::MAV_CMD_NAV_TAKEOFF => {
                    let alt = f64::from(it.z).max(here[2]);
                    self.nav = Nav::Takeoff {
                        xy: [here[0], here[1]],
                        alt_m: alt,
                    };
                    return;
                }
                MavCmd::MAV_CMD_NAV_DELAY => {
                    // ArduCopter's do_nav_delay leaves the waypoint controller
                    // on its last destination: a vehicle that came to (or
                    // held at) a point keeps holding that point, not wherever
                    // wind or lag had it when the delay began.
                    self.nav = match self.nav {
                        _ if self.landed => Nav::Idle,
                        Nav::Hold(t) => Nav::Hold(t),
                        Nav::Leg { to, .. } => Nav::Hold(to),
                        _ => Nav::Hold(here),
                    };
                    // As ArduPilot's do_nav_delay: param1 > 0 is a delay in
                    // seconds; otherwise param2..4 are the UTC hour, minute
                    // and second to wait for (-1 = any), computed once, here.
                    let delay_us = if it.params[0] > 0.0 {
                        (f64::from(it.params[0]) * 1e6) as u64
                    } else {
                        let [_, h, m, s] =
                            it.params.map(|p| if p.is_finite() { p as i32 } else { -1 });
                        ms_until_utc(self.utc_us(now_us) / 1000, h, m, s) * 1000
                    };
                    self.phase = ItemPhase::Holding {
                        until_us: now_us.saturating_add(delay_us),
                    };
                    return;
                }
                MavCmd::MAV_CMD_NAV_LAND => {
                    let mut to = self.item_enu(&it);
                    to[2] = here[2];
                    self.nav = Nav::Leg {
                        from: [here[0], here[1]],
                        to,
                        speed_mps: self.speed_mps,
                        stop: true,
                    };
                    return;
                }
                _ => {
                    // NAV_WAYPOINT and NAV_LOITER_TIME
                    let to = self.item_enu(&it);
                    let stop = it.command == MavCmd::MAV_CMD_NAV_LOITER_TIME
                        || self.stops_at(self.current, &it);
                    // Legs start from the previous target when flying through,
                    // so cross-track is measured against the planned line.
                    let from = match self.nav {
                        Nav::Leg {
                            to: prev,
                            stop: false,
                            ..
                        } => [prev[0], prev[1]],
                        _ => [here[0], here[1]],
                    };
                    self.nav = Nav::Leg {
                        from,
                        to,
                        speed_mps: self.speed_mps,
                        stop,
                    };
                    return;
                }
            }
        }
    }

    /// Reports the current item reached and moves on. False when the mission ended.
    fn advance(&mut self, now_us: u64) -> bool {
        self.out.push(MavMessage::MISSION_ITEM_REACHED(
            MISSION_ITEM_REACHED_DATA { seq: self.current },
        ));
        let end = if self.last_item > 0 {
            self.last_item
        } else {
            self.mission.len() - 1
        };
        if self.current >= end {
            self.finish_mission();
            return false;
        }
        self.current += 1;
        self.emit(42, now_us);
        true
    }

    fn finish_mission(&mut self) {
        self.mission_complete = true;
        match self.nav {
            // Stop at the last item itself, not where it was declared reached.
            Nav::Leg { to, .. } => self.nav = Nav::Hold(to),
            Nav::Land { .. } | Nav::Idle | Nav::Hold(_) => {}
            _ => self.hold_here(),
        }
    }

    /// Checks progress of the current item in AUTO.
    fn update_auto(&mut self, now_us: u64) {
        if self.mode != Mode::Auto || !self.mission_started || self.mission_complete || !self.armed
        {
            return;
        }
        let Some(it) = self.mission.item(self.current).copied() else {
            return;
        };
        let pos = self.est_pos();
        match self.phase {
            ItemPhase::Holding { until_us } => {
                if now_us >= until_us && it.command != MavCmd::MAV_CMD_NAV_LAND {
                    if it.command == MavCmd::MAV_CMD_NAV_DELAY {
                        // NAV_DELAY reports reached when the delay ends.
                        if self.advance(now_us) {
                            self.start_item(now_us);
                        }
                    } else {
                        self.next_after_reached(now_us);
                    }
                }
            }
            ItemPhase::Going => match self.nav {
                Nav::Takeoff { alt_m, .. } if pos[2] >= alt_m - ALT_TOLERANCE_M => {
                    let more = self.advance(now_us);
                    if more {
                        self.start_item(now_us);
                    }
                }
                Nav::Leg { to, stop, .. } => {
                    let radius = if it.params[1] > 0.0 && it.command == MavCmd::MAV_CMD_NAV_WAYPOINT
                    {
                        f64::from(it.params[1])
                    } else {
                        DEFAULT_ACCEPT_RADIUS_M
                    };
                    let d = norm2([to[0] - pos[0], to[1] - pos[1]]);
                    let dz = (to[2] - pos[2]).abs();
                    // A stopping item counts as reached once nearly stopped near it.
                    let speed = norm2([self.body.vel_enu_mps[0], self.body.vel_enu_mps[1]]);
                    let arrived = d <= radius
                        && dz <= ALT_TOLERANCE_M.max(radius / 2.0)
                        && (!stop || speed < 1.0 || d < 0.3);
                    if arrived {
                        if it.command == MavCmd::MAV_CMD_NAV_LAND {
                            self.nav = Nav::Land { xy: [to[0], to[1]] };
                            return;
                        }
                        self.out.push(MavMessage::MISSION_ITEM_REACHED(
                            MISSION_ITEM_REACHED_DATA { seq: self.current },
                        ));
                        let hold_s = f64::from(it.params[0]).max(0.0);
                        if hold_s > 0.0 {
                            self.nav = Nav::Hold(to);
                            self.phase = ItemPhase::Holding {
                                until_us: now_us.saturating_add((hold_s * 1e6) as u64),
                            };
                        } else {
                            self.next_after_reached(now_us);
                        }
                    }
                }
                _ => {}
            },
        }
    }

    /// The current item was reported reached already; move to the next one.
    fn next_after_reached(&mut self, now_us: u64) {
        let end = if self.last_item > 0 {
            self.last_item
        } else {
            self.mission.len() - 1
        };
        if self.current >= end {
            self.finish_mission();
            return;
        }
        self.current += 1;
        self.emit(42, now_us);
        self.start_item(now_us);
    }

    // ----- physics step ------------------------------------------------------

    /// Advances the vehicle by one physics step ending at `now_us`.
    pub fn step(&mut self, now_us: u64, dt_s: f64) {
        // Sensors first: GPS fix and error, wind.
        if !self.gps_fix && now_us as f64 * 1e-6 >= self.p.gps_fix_s {
            self.gps_fix = true;
            self.text(
                MavSeverity::MAV_SEVERITY_INFO,
                "GPS 1: detected as u-blox at 230400 baud",
            );
            if !self.home_set {
                let pos = self.body.pos_enu_m;
                self.home_enu_m = [pos[0], pos[1], 0.0];
                self.home_set = true;
                self.text(MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS");
                self.emit(242, now_us);
            }
        }
        let (sigma, tau) = (self.p.gps_noise.sigma_m, self.p.gps_noise.tau_s);
        self.gps_err.step(sigma, tau, dt_s, &mut self.rng);
        let (gs, gt) = (self.p.wind.gust_mps, self.p.wind.gust_tau_s);
        self.gust.step(gs, gt, dt_s, &mut self.rng);
        let mean = self.p.wind.mean_enu_mps();
        let wind = [mean[0] + self.gust.value[0], mean[1] + self.gust.value[1]];

        self.update_auto(now_us);
        let cmd = self.control(now_us);
        let on_ground = self.landed && cmd[2] <= 0.0;
        if self.landed && cmd[2] > 0.0 && self.armed {
            self.landed = false;
            self.landed_armed_since_us = None;
        }
        let limits = self.p.limits;
        dynamics::step(&mut self.body, cmd, wind, &limits, on_ground, dt_s);
        if !self.landed
            && self.body.pos_enu_m[2] <= 0.0
            && self.body.vel_enu_mps[2] <= 0.0
            && cmd[2] <= 0.0
        {
            self.touchdown(now_us);
        }
        if self.armed && self.landed && self.p.disarm_delay_s > 0.0 {
            let since = *self.landed_armed_since_us.get_or_insert(now_us);
            if now_us.saturating_sub(since) as f64 * 1e-6 >= self.p.disarm_delay_s
                && !matches!(self.nav, Nav::Takeoff { .. })
            {
                self.disarm();
            }
        }
        let mut out = std::mem::take(&mut self.out);
        self.mission.tick(now_us, &mut out);
        self.out = out;
        self.streams_due(now_us);
    }

    fn touchdown(&mut self, now_us: u64) {
        self.landed = true;
        self.body.vel_enu_mps = [0.0; 3];
        let landing = matches!(self.nav, Nav::Land { .. });
        if landing {
            self.text(MavSeverity::MAV_SEVERITY_INFO, "Land complete");
            if self.mode == Mode::Auto
                && self
                    .mission
                    .item(self.current)
                    .is_some_and(|i| i.command == MavCmd::MAV_CMD_NAV_LAND)
            {
                let _ = self.advance(now_us);
                self.mission_complete = true;
            }
            if self.armed {
                self.disarm();
            }
        }
        self.nav = Nav::Idle;
    }

    /// The velocity command (ENU) of the current guidance target.
    fn control(&mut self, now_us: u64) -> [f64; 3] {
        if !self.armed {
            return [0.0; 3];
        }
        let lim = self.p.limits;
        let pos = self.est_pos();
        let vz_to =
            |target_up: f64| (KP_Z * (target_up - pos[2])).clamp(-lim.descent_mps, lim.climb_mps);
        // Braking distance bound with half the acceleration, for margin against the lag.
        let stop_speed = |d: f64| (lim.max_accel_mps2 * d).sqrt();
        let hold_xy = |t: [f64; 2]| {
            let e = [t[0] - pos[0], t[1] - pos[1]];
            let d = norm2(e);
            let s = (KP_XY * d).min(stop_speed(d)).min(lim.max_speed_mps);
            if d > 1e-9 {
                [e[0] / d * s, e[1] / d * s]
            } else {
                [0.0, 0.0]
            }
        };
        match self.nav {
            Nav::Idle => [0.0; 3],
            Nav::Hold(t) => {
                let h = hold_xy([t[0], t[1]]);
                [h[0], h[1], vz_to(t[2])]
            }
            Nav::Takeoff { xy, alt_m } => {
                let h = hold_xy(xy);
                let vz = vz_to(alt_m).max(0.3_f64.min(lim.climb_mps));
                if pos[2] >= alt_m - ALT_TOLERANCE_M && self.mode != Mode::Auto {
                    // GUIDED takeoff done: hold there.
                    self.nav = Nav::Hold([xy[0], xy[1], alt_m]);
                }
                [h[0], h[1], if pos[2] >= alt_m { vz_to(alt_m) } else { vz }]
            }
            Nav::Land { xy } => {
                let h = hold_xy(xy);
                let vz = if pos[2] > LAND_SLOW_BELOW_M {
                    lim.descent_mps
                } else {
                    lim.land_speed_mps
                };
                [h[0], h[1], -vz]
            }
            Nav::Velocity { vel, until_us } => {
                if now_us >= until_us {
                    self.nav = Nav::Hold(pos);
                    return [0.0, 0.0, 0.0];
                }
                let h = clamp2([vel[0], vel[1]], lim.max_speed_mps);
                [h[0], h[1], vel[2].clamp(-lim.descent_mps, lim.climb_mps)]
            }
            Nav::RtlClimb { alt_m } => {
                if pos[2] >= alt_m - ALT_TOLERANCE_M {
                    let home = self.home_enu_m;
                    self.nav = Nav::Leg {
                        from: [pos[0], pos[1]],
                        to: [home[0], home[1], alt_m],
                        speed_mps: self.speed_mps,
                        stop: true,
                    };
                }
                [0.0, 0.0, vz_to(alt_m)]
            }
            Nav::Leg {
                from,
                to,
                speed_mps,
                stop,
            } => {
                if self.mode == Mode::Rtl && norm2([to[0] - pos[0], to[1] - pos[1]]) < 0.5 {
                    self.nav = Nav::Land { xy: [to[0], to[1]] };
                }
                let seg = [to[0] - from[0], to[1] - from[1]];
                let len = norm2(seg);
                let speed = speed_mps.min(lim.max_speed_mps);
                let h = if len < 1e-6 {
                    hold_xy([to[0], to[1]])
                } else {
                    let u = [seg[0] / len, seg[1] / len];
                    let r = [pos[0] - from[0], pos[1] - from[1]];
                    let along = r[0] * u[0] + r[1] * u[1];
                    let cross = [r[0] - along * u[0], r[1] - along * u[1]];
                    let remaining = len - along;
                    let mut s = speed;
                    if stop {
                        s = s
                            .min(stop_speed(remaining.max(0.0)))
                            .min(KP_XY * remaining.max(0.0) + 0.2);
                        if remaining < 0.5 {
                            // At the end: plain position hold on the target.
                            return {
                                let h = hold_xy([to[0], to[1]]);
                                [h[0], h[1], vz_to(to[2])]
                            };
                        }
                    }
                    let v = [u[0] * s - K_CROSS * cross[0], u[1] * s - K_CROSS * cross[1]];
                    clamp2(v, lim.max_speed_mps)
                };
                [h[0], h[1], vz_to(to[2])]
            }
        }
    }

    // ----- telemetry ---------------------------------------------------------

    fn stream(&self, id: u32) -> Option<&Stream> {
        self.streams.iter().find(|s| s.id == id)
    }

    fn set_interval(&mut self, id: u32, interval_us: u64, now_us: u64) {
        if let Some(s) = self.streams.iter_mut().find(|s| s.id == id) {
            s.interval_us = interval_us;
            s.next_us = now_us;
        }
    }

    fn streams_due(&mut self, now_us: u64) {
        for i in 0..self.streams.len() {
            let s = self.streams[i];
            if s.interval_us == 0 || now_us < s.next_us {
                continue;
            }
            // Keep the cadence; skip missed slots instead of bursting.
            let mut next = s.next_us.saturating_add(s.interval_us);
            if next <= now_us {
                next = now_us.saturating_add(s.interval_us);
            }
            self.streams[i].next_us = next;
            if s.id == 242 && !self.home_set {
                continue;
            }
            let m = self.message(s.id, now_us);
            self.out.push(m);
        }
    }

    fn emit(&mut self, id: u32, now_us: u64) {
        if id == 242 && !self.home_set {
            return;
        }
        let m = self.message(id, now_us);
        self.out.push(m);
    }

    fn mission_state(&self) -> MissionState {
        if self.mission.is_empty() {
            MissionState::MISSION_STATE_NO_MISSION
        } else if self.mission_complete {
            MissionState::MISSION_STATE_COMPLETE
        } else if !self.mission_started {
            MissionState::MISSION_STATE_NOT_STARTED
        } else if self.mode == Mode::Auto {
            MissionState::MISSION_STATE_ACTIVE
        } else {
            MissionState::MISSION_STATE_PAUSED
        }
    }

    /// Builds the telemetry message with MAVLink id `id` (one of [`STREAM_IDS`]).
    pub fn message(&self, id: u32, now_us: u64) -> MavMessage {
        let time_boot_ms = (now_us / 1000) as u32;
        let est = self.est_pos();
        let v = self.body.vel_enu_mps;
        let g = self.frame.to_geo(est);
        let (lat, lon) = if self.gps_fix {
            (
                (g.lat_deg * 1e7).round() as i32,
                (g.lon_deg * 1e7).round() as i32,
            )
        } else {
            (0, 0) // as ArduPilot before the fix: never plan from such a sample
        };
        let course = v[0].atan2(v[1]); // radians clockwise from north
        let speed = norm2([v[0], v[1]]);
        let heading = if speed > 0.2 { course } else { 0.0 };
        match id {
            0 => {
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
                if self.armed {
                    base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
                }
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: self.mode.custom(),
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode: base,
                    system_status: if self.armed {
                        MavState::MAV_STATE_ACTIVE
                    } else {
                        MavState::MAV_STATE_STANDBY
                    },
                    mavlink_version: 3,
                })
            }
            1 => {
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 200,
                    voltage_battery: 12_600,
                    current_battery: if self.armed { 1500 } else { 0 },
                    battery_remaining: 100,
                    onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
                    ..Default::default()
                })
            }
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.utc_us(now_us),
                time_boot_ms,
            }),
            24 => MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: now_us,
                lat,
                lon,
                alt: if self.gps_fix {
                    (g.alt_m * 1000.0).round() as i32
                } else {
                    0
                },
                eph: if self.gps_fix { 80 } else { u16::MAX },
                epv: if self.gps_fix { 120 } else { u16::MAX },
                vel: (speed * 100.0).round() as u16,
                cog: ((course.to_degrees().rem_euclid(360.0)) * 100.0).round() as u16 % 36000,
                fix_type: if self.gps_fix {
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                } else {
                    GpsFixType::GPS_FIX_TYPE_NO_FIX
                },
                satellites_visible: if self.gps_fix { 12 } else { 0 },
                ..Default::default()
            }),
            30 => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                roll: 0.0,
                pitch: 0.0,
                yaw: heading as f32,
                ..Default::default()
            }),
            32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms,
                x: (est[1] - self.home_enu_m[1]) as f32,
                y: (est[0] - self.home_enu_m[0]) as f32,
                z: -(est[2] - self.home_enu_m[2]) as f32,
                vx: v[1] as f32,
                vy: v[0] as f32,
                vz: -v[2] as f32,
            }),
            33 => MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat,
                lon,
                alt: (g.alt_m * 1000.0).round() as i32,
                relative_alt: ((est[2] - self.home_enu_m[2]) * 1000.0).round() as i32,
                vx: (v[1] * 100.0).round() as i16,
                vy: (v[0] * 100.0).round() as i16,
                vz: (-v[2] * 100.0).round() as i16,
                hdg: ((heading.to_degrees().rem_euclid(360.0)) * 100.0).round() as u16 % 36000,
            }),
            42 => MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: self.current,
                total: self.mission.len().saturating_sub(1),
                mission_state: self.mission_state(),
                mission_mode: u8::from(self.mode == Mode::Auto),
                ..Default::default()
            }),
            _ => {
                let h = self.frame.to_geo(self.home_enu_m);
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: (h.lat_deg * 1e7).round() as i32,
                    longitude: (h.lon_deg * 1e7).round() as i32,
                    altitude: (h.alt_m * 1000.0).round() as i32,
                    q: [1.0, 0.0, 0.0, 0.0],
                    time_usec: now_us,
                    ..Default::default()
                })
            }
        }
    }
}

/// The message ids ArduPilot groups under a REQUEST_DATA_STREAM stream id.
fn data_stream_ids(s: MavDataStream) -> &'static [u32] {
    match s {
        MavDataStream::MAV_DATA_STREAM_ALL => &[1, 2, 24, 30, 32, 33, 42],
        MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => &[1, 24, 42],
        MavDataStream::MAV_DATA_STREAM_POSITION => &[32, 33],
        MavDataStream::MAV_DATA_STREAM_EXTRA1 => &[30],
        MavDataStream::MAV_DATA_STREAM_EXTRA3 => &[2],
        _ => &[],
    }
}

/// The target system of messages that carry one.
pub(crate) fn target_of(msg: &MavMessage) -> Option<u8> {
    Some(match msg {
        MavMessage::COMMAND_LONG(m) => m.target_system,
        MavMessage::COMMAND_ACK(m) => m.target_system,
        MavMessage::COMMAND_INT(m) => m.target_system,
        MavMessage::SET_MODE(m) => m.target_system,
        MavMessage::MISSION_COUNT(m) => m.target_system,
        MavMessage::MISSION_ITEM_INT(m) => m.target_system,
        MavMessage::MISSION_ITEM(m) => m.target_system,
        MavMessage::MISSION_REQUEST_LIST(m) => m.target_system,
        MavMessage::MISSION_REQUEST_INT(m) => m.target_system,
        MavMessage::MISSION_REQUEST(m) => m.target_system,
        MavMessage::MISSION_CLEAR_ALL(m) => m.target_system,
        MavMessage::MISSION_SET_CURRENT(m) => m.target_system,
        MavMessage::MISSION_ACK(m) => m.target_system,
        MavMessage::REQUEST_DATA_STREAM(m) => m.target_system,
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => m.target_system,
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => m.target_system,
        MavMessage::PARAM_REQUEST_LIST(m) => m.target_system,
        MavMessage::PARAM_REQUEST_READ(m) => m.target_system,
        MavMessage::PARAM_SET(m) => m.target_system,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A NAV_DELAY after a waypoint holds that waypoint, as ArduCopter's
    /// waypoint controller keeps its destination: in a 3 m/s wind the
    /// vehicle ends the delay at the point (less the wind's 7 cm hold
    /// offset), not where it was when the stop counted as reached (up to
    /// the 0.5 m acceptance radius short of it).
    #[test]
    fn nav_delay_holds_the_waypoint_it_follows() {
        let frame = LocalFrame::new(crate::geo::Geo::default());
        let p = VehicleParams {
            sysid: 1,
            limits: Limits::default(),
            wind: Wind {
                speed_mps: 3.0,
                from_deg: 270.0,
                ..Wind::default()
            },
            gps_noise: GpsNoise::default(),
            gps_fix_s: 0.0,
            disarm_delay_s: 0.0,
            legacy_mission_request: false,
            telemetry_interval_us: 100_000,
            seed: 1,
        };
        let mut v = Vehicle::new(p, frame, [0.0, 0.0, 10.0]);
        let at = |e: f64| {
            let g = frame.to_geo([e, 0.0, 0.0]);
            let mut it = MissionItem::waypoint(g.lat_deg, g.lon_deg, 10.0);
            it.params[1] = 0.5; // acceptance radius, m
            it
        };
        let delay = MissionItem {
            command: MavCmd::MAV_CMD_NAV_DELAY,
            frame: mavlink::dialects::ardupilotmega::MavFrame::MAV_FRAME_MISSION,
            params: [6.0, -1.0, -1.0, -1.0],
            x: 0,
            y: 0,
            z: 0.0,
            autocontinue: 1,
        };
        v.preload_mission(vec![at(0.0), at(6.0), delay, at(12.0)], true);
        let (mut now_us, dt_us) = (0u64, 20_000u64);
        let mut end_of_delay = None;
        while now_us < 60_000_000 {
            now_us += dt_us;
            v.step(now_us, dt_us as f64 * 1e-6);
            let t = v.truth(now_us);
            if t.mission_seq == 2 {
                end_of_delay = Some(t.pos_enu_m);
            } else if end_of_delay.is_some() {
                break;
            }
        }
        let e = end_of_delay.expect("the delay ran");
        assert!(
            (e[0] - 6.0).abs() < 0.15 && e[1].abs() < 0.05,
            "ended the delay at {e:?}, not at (6, 0)"
        );
    }

    /// 2026-12-15 04:30:15.250 UTC, ms since the Unix epoch.
    const NOW_MS: u64 = 1_797_309_015_250;

    #[test]
    fn utc_time_of_day_waits_like_ardupilot_get_time_utc() {
        assert_eq!(NOW_MS % 86_400_000, ((4 * 60 + 30) * 60 + 15) * 1000 + 250);
        // 04:30:20 is 4.75 s ahead.
        assert_eq!(ms_until_utc(NOW_MS, 4, 30, 20), 4_750);
        // A time just past wraps to tomorrow.
        assert_eq!(ms_until_utc(NOW_MS, 4, 30, 15), 86_400_000 - 250);
        // Hour unset: the next 31:00 past an hour; minute unset too: the
        // next :10 second.
        assert_eq!(ms_until_utc(NOW_MS, -1, 31, 0), 44_750);
        assert_eq!(ms_until_utc(NOW_MS, -1, 29, 0), 3_600_000 - 75_250);
        assert_eq!(ms_until_utc(NOW_MS, -1, -1, 10), 54_750);
        // Nothing set: no wait.
        assert_eq!(ms_until_utc(NOW_MS, -1, -1, -1), 0);
        // Crossing midnight.
        let late = NOW_MS - NOW_MS % 86_400_000 + 86_399_500; // 23:59:59.500
        assert_eq!(ms_until_utc(late, 0, 0, 1), 1_500);
    }
}
