//! One simulated ArduCopter-like vehicle: modes, arming, commands, mission
//! execution, guidance, telemetry streams.
//!
//! An I/O-free state machine: [`Vehicle::handle`] takes a received message,
//! [`Vehicle::step`] advances one physics step, and both append the messages
//! to send to the vehicle's outbox. Time is the fleet's simulation clock in
//! microseconds, passed in. Depends on `dynamics`, `mission`, `geo`,
//! `boot`, `streams`, `params`, `psc`, `scurve`.
//!
//! Two guidance models: the ArduCopter model (default; `copter`: position
//! controller, S-curve legs, airframe lag and drag, calibrated against
//! recordings of the real ArduCopter) and the simple model
//! (`simple_guidance`: a velocity loop with ideal straight legs, as the SITL
//! flew before; kept for tests that depend on its tight tracking).
// MISSION_ITEM / MISSION_REQUEST and the *_INT frames are deprecated in the
// XML but still used by ArduPilot and its ground stations.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA, MESSAGE_INTERVAL_DATA, MISSION_ITEM_REACHED_DATA,
    MavCmd, MavFrame, MavMessage, MavModeFlag, MavProtocolCapability, MavResult, MavSeverity,
    MissionState, PARAM_VALUE_DATA, PositionTargetTypemask, STATUSTEXT_DATA,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::boot::{Boot, BootEvent, BootTimes};
use crate::dynamics::{self, Body, GaussMarkov2, GpsNoise, Limits, Wind};
use crate::geo::LocalFrame;
use crate::mission::{MissionEvent, MissionItem, MissionServer, Peer, is_absolute_alt};
use crate::params::Params;
use crate::psc::Kin2;
use crate::streams::{Streams, data_stream_ids};

mod copter;
mod telemetry;
use copter::{CopterState, Tuning};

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
    PosHold = 16,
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
            16 => Mode::PosHold,
            17 => Mode::Brake,
            _ => return None,
        })
    }

    pub fn custom(self) -> u32 {
        self as u32
    }

    /// The name in ArduCopter's "Mode change to … failed" text ("Guided"
    /// as seen on the reference binary; the others by the same pattern).
    pub fn display_name(self) -> &'static str {
        match self {
            Mode::Stabilize => "Stabilize",
            Mode::AltHold => "AltHold",
            Mode::Auto => "Auto",
            Mode::Guided => "Guided",
            Mode::Loiter => "Loiter",
            Mode::Rtl => "RTL",
            Mode::Land => "Land",
            Mode::PosHold => "PosHold",
            Mode::Brake => "Brake",
        }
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
            Mode::PosHold => "POSHOLD",
            Mode::Brake => "BRAKE",
        }
    }

    /// Modes that need a position estimate (refused before the GPS fix).
    fn needs_position(self) -> bool {
        matches!(
            self,
            Mode::Auto | Mode::Guided | Mode::Loiter | Mode::Rtl | Mode::Brake | Mode::PosHold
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
    /// Boot milestones (GPS fix, EKF origin, armable, EKF using GPS).
    pub boot: BootTimes,
    /// Stream telemetry from boot without being asked (else HEARTBEAT only).
    pub streams_on: bool,
    /// Fly the simple model instead of the ArduCopter one.
    pub simple_guidance: bool,
    /// Parameter values set at boot over ArduCopter's defaults.
    pub param_overrides: Vec<(String, f32)>,
    /// Disarm after this long armed on the ground (0 = never), ArduPilot DISARM_DELAY.
    pub disarm_delay_s: f64,
    /// Request upload items with legacy MISSION_REQUEST.
    pub legacy_mission_request: bool,
    /// Default interval of SYS_STATUS, GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED.
    pub telemetry_interval_us: u64,
    /// Seed of this vehicle's physics randomness (wind gusts, GPS error).
    pub seed: u64,
}

/// Seconds a velocity setpoint stays in force without a refresh in the
/// simple model (the ArduCopter model reads GUID_TIMEOUT).
const VELOCITY_TIMEOUT_US: u64 = 3_000_000;
/// Height reached counts when within this of the target.
const ALT_TOLERANCE_M: f64 = 0.5;
/// Horizontal position gain (1/s) and cross-track gain (1/s).
const KP_XY: f64 = 1.0;
const K_CROSS: f64 = 1.5;
const KP_Z: f64 = 1.0;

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
    /// Follow a velocity (ENU) and horizontal acceleration until the deadline.
    Velocity {
        vel: [f64; 3],
        acc: [f64; 2],
        until_us: u64,
    },
    /// Decelerate to a stop, then hold (BRAKE, LOITER, POSHOLD; ArduCopter
    /// model); until `coast_until_us` the velocity is only eased off.
    Stop {
        decel_mps2: f64,
        coast_until_us: u64,
    },
    /// GUIDED position + velocity + acceleration setpoint (ArduCopter model):
    /// horizontal command dead-reckoned between setpoints, height and climb rate.
    GuidedPva {
        cmd: Kin2,
        z: f64,
        vz: f64,
        updated_us: u64,
    },
    /// GUIDED position-only setpoint (ArduCopter model).
    GuidedPos { pos: [f64; 3] },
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
    boot: Boot,
    /// EKF origin (ENU): LOCAL_POSITION_NED and frame-1 setpoints are relative to it.
    origin_enu_m: [f64; 3],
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
    streams: Streams,
    params: Params,
    /// MAVLink FTP: `@PARAM/param.pck` for parameter downloads.
    ftp: crate::ftp::FtpServer,
    tuning: Tuning,
    copter: CopterState,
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
        let streams = Streams::new(p.telemetry_interval_us, p.streams_on);
        let mut params = Params::default();
        let wind_turb = p.wind.gust_mps as f32;
        let initial: [(&str, f32); 6] = [
            ("MAV_SYSID", f32::from(p.sysid)),
            ("DISARM_DELAY", p.disarm_delay_s as f32),
            ("SIM_WIND_SPD", p.wind.speed_mps as f32),
            ("SIM_WIND_DIR", p.wind.from_deg as f32),
            ("SIM_WIND_TURB", wind_turb),
            ("SIM_GPS1_NOISE", p.gps_noise.sigma_m as f32),
        ];
        for (n, v) in initial {
            params.set(n, v);
        }
        if p.simple_guidance {
            // The simple model's speeds come from its limits.
            params.set("WP_SPD", p.limits.cruise_speed_mps as f32);
            params.set("LAND_SPD_MS", p.limits.land_speed_mps as f32);
        }
        for (n, v) in &p.param_overrides {
            params.set(n, *v);
        }
        let tuning = Tuning::from_params(&params);
        let speed_mps = if p.simple_guidance {
            p.limits.cruise_speed_mps
        } else {
            tuning.wp_spd
        }
        .min(p.limits.max_speed_mps);
        let hovering = start_enu_m[2] > 0.0;
        let mut boot = Boot::new(p.boot);
        if hovering {
            // A vehicle configured in the air has long finished booting.
            boot.complete();
        }
        let ground = [start_enu_m[0], start_enu_m[1], 0.0];
        let mut v = Vehicle {
            rng: ChaCha8Rng::seed_from_u64(p.seed),
            mission: MissionServer::new(p.legacy_mission_request),
            speed_mps,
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
            boot,
            origin_enu_m: ground,
            home_enu_m: ground,
            home_set: hovering,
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
            params,
            ftp: crate::ftp::FtpServer::default(),
            tuning,
            copter: CopterState::default(),
            out: Vec::new(),
            utc_epoch_us: 0,
        };
        v.copter.psc.init(start_enu_m, [0.0; 3]);
        v
    }

    /// Places the EKF origin (and home) at `enu_m`, for replays of recorded
    /// flights whose vehicle did not boot where it now is.
    pub fn set_ekf_origin_enu(&mut self, enu_m: [f64; 3]) {
        self.origin_enu_m = enu_m;
        self.home_enu_m = enu_m;
        self.home_set = true;
    }

    /// Sets the mode of a vehicle configured in the air (GUIDED to take
    /// setpoints at once, as a recorded flight starts).
    pub fn set_initial_mode(&mut self, mode: Mode) {
        if !self.landed {
            self.mode = mode;
            let p = self.est_pos();
            self.nav = Nav::Hold(p);
        }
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
            self.boot.complete();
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
                    self.streams.set(*id, interval, now_us);
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
                // Frames as ArduCopter takes them: LOCAL_NED relative to the
                // EKF origin; LOCAL_OFFSET_NED relative to the vehicle;
                // BODY_NED / BODY_OFFSET_NED relative to the vehicle, rotated
                // by its heading. Others are ignored.
                let here = self.est_pos();
                let yaw = self.heading_rad();
                let (base, rotate) = match s.coordinate_frame {
                    MavFrame::MAV_FRAME_LOCAL_NED => (self.origin_enu_m, false),
                    MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (here, false),
                    MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => {
                        (here, true)
                    }
                    _ => return,
                };
                // NED (x north, y east) -> ENU, rotated from body axes if asked.
                let ne = |x: f32, y: f32| {
                    let (x, y) = (f64::from(x), f64::from(y));
                    if rotate {
                        let (sn, cs) = yaw.sin_cos();
                        (x * cs - y * sn, x * sn + y * cs)
                    } else {
                        (x, y)
                    }
                };
                let (pn, pe) = ne(s.x, s.y);
                let pos = [base[0] + pe, base[1] + pn, base[2] - f64::from(s.z)];
                let (vn, ve) = ne(s.vx, s.vy);
                let vel = [ve, vn, -f64::from(s.vz)];
                let (an, ae) = ne(s.afx, s.afy);
                let acc = [ae, an, -f64::from(s.afz)];
                self.guided_target(s.type_mask, pos, vel, acc, now_us);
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
                let acc = [f64::from(s.afy), f64::from(s.afx), -f64::from(s.afz)];
                self.guided_target(s.type_mask, pos, vel, acc, now_us);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.params.len() {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let idx = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < self.params.len())
                } else {
                    Params::index_of(r.param_id.to_str().unwrap_or(""))
                };
                if let Some(i) = idx {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_SET(s) => {
                let name = s.param_id.to_str().unwrap_or("").to_owned();
                self.set_param(&name, s.param_value);
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                // The target was checked above (target_of).
                for payload in self.ftp.handle(&f.payload, &self.params) {
                    self.out.push(MavMessage::FILE_TRANSFER_PROTOCOL(
                        mavlink::dialects::ardupilotmega::FILE_TRANSFER_PROTOCOL_DATA {
                            target_network: 0,
                            target_system: from.sysid,
                            target_component: from.compid,
                            payload,
                        },
                    ));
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
        let Some(d) = Params::def(i) else { return };
        self.out.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.params.value(i),
            param_count: self.params.len() as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.ty,
        }));
    }

    /// PARAM_SET: stores the value for this run, applies it to the model
    /// where it means something, and answers with PARAM_VALUE (an unknown
    /// name is not answered, as ArduPilot does).
    fn set_param(&mut self, name: &str, v: f32) {
        let Some(changed) = self.params.set(name, v) else {
            return;
        };
        self.tuning = Tuning::from_params(&self.params);
        let g = |n: &str| self.params.get_f64(n);
        match Params::def(changed[0]).map(|d| d.name).unwrap_or("") {
            "WP_SPD" | "WPNAV_SPEED" => {
                let w = g("WP_SPD");
                if w > 0.0 {
                    self.change_speed(w);
                }
            }
            "LAND_SPD_MS" | "LAND_SPEED" => {
                let w = g("LAND_SPD_MS");
                if w > 0.0 {
                    self.p.limits.land_speed_mps = w;
                }
            }
            "DISARM_DELAY" => self.p.disarm_delay_s = g("DISARM_DELAY").max(0.0),
            "SIM_WIND_SPD" => self.p.wind.speed_mps = g("SIM_WIND_SPD").max(0.0),
            "SIM_WIND_DIR" => self.p.wind.from_deg = g("SIM_WIND_DIR"),
            "SIM_WIND_TURB" => {
                self.p.wind.gust_mps = g("SIM_WIND_TURB").max(0.0);
                if self.p.wind.gust_tau_s <= 0.0 {
                    self.p.wind.gust_tau_s = 2.0;
                }
            }
            "SIM_GPS1_NOISE" => {
                self.p.gps_noise.sigma_m = g("SIM_GPS1_NOISE").max(0.0);
                if self.p.gps_noise.tau_s <= 0.0 {
                    self.p.gps_noise.tau_s = 5.0;
                }
            }
            _ => {} // stored; read by the model through `tuning` or not at all
        }
        for i in changed {
            self.send_param(i);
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
                } else if !self.boot.ekf_gps {
                    // As ArduCopter: refused, and the idle vehicle disarms.
                    self.disarm();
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
                if self.mission.is_empty() || !self.boot.origin {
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
                if !Streams::known(id) {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    let us = if p[1] < 0.0 {
                        0
                    } else if p[1] == 0.0 {
                        self.streams.default_us(id).unwrap_or(0)
                    } else {
                        p[1] as u64
                    };
                    self.streams.set(id, us, now_us);
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let interval_us = match self.streams.interval_us(id) {
                    Some(0) => -1,
                    Some(us) => us as i32,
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
                } else if Streams::known(id) {
                    match self.message_if_available(id, now_us) {
                        Some(m) => {
                            after.push(m);
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        None => MavResult::MAV_RESULT_FAILED,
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
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION,
            uid: u64::from(self.p.sysid),
            // 4.8.0-dev, encoded as ArduPilot does (major, minor, patch, type 0 = dev).
            flight_sw_version: (4 << 24) | (8 << 16),
            ..Default::default()
        })
    }

    fn arm_disarm(&mut self, arm: bool, force: bool, now_us: u64) -> MavResult {
        if arm {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !force && let Some(why) = self.boot.arm_refusal(self.mode.needs_position()) {
                self.text(MavSeverity::MAV_SEVERITY_CRITICAL, why);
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
        // ArduCopter's position_ok(): disarmed, the EKF's predicted position
        // (there from the origin on) will do; armed, it needs an absolute
        // one (the EKF using GPS). So on the reference binary an arm in
        // STABILIZE followed by GUIDED is refused until "EKF3 IMU0 is using
        // GPS", and the vehicle stays armed in STABILIZE (as MAVSDK's
        // arm-then-takeoff shows).
        let position_ok = self.boot.origin && (!self.armed || self.boot.ekf_gps);
        if mode.needs_position() && !position_ok {
            let text = format!(
                "Mode change to {} failed: requires position",
                mode.display_name()
            );
            self.text(MavSeverity::MAV_SEVERITY_WARNING, &text);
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
                        alt_m: self.body.pos_enu_m[2].max(self.tuning.rtl_alt),
                    };
                }
            }
            Mode::Brake | Mode::Loiter | Mode::PosHold
                if !self.p.simple_guidance && !self.landed =>
            {
                // BRAKE brakes at once; LOITER / POSHOLD after
                // LOIT_BRK_DELAY without pilot input, as ArduCopter.
                let (decel_mps2, delay_s) = if mode == Mode::Brake {
                    (copter::BRAKE_DECEL_MPS2, 0.0)
                } else {
                    (self.tuning.loit_brk_acc, self.tuning.loit_brk_delay)
                };
                self.nav = Nav::Stop {
                    decel_mps2,
                    coast_until_us: now_us.saturating_add((delay_s * 1e6) as u64),
                };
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
        acc: [f64; 3],
        now_us: u64,
    ) {
        if self.mode != Mode::Guided || self.landed || !self.armed {
            return; // ArduPilot ignores setpoints outside GUIDED or on the ground
        }
        let bits = mask.bits();
        let pos_used = bits & 0b111 != 0b111;
        let vel_used = bits & 0b111000 != 0b111000;
        let acc_used = bits & 0b111000000 != 0b111000000;
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
        if self.p.simple_guidance {
            if pos_used && finite(&pos) {
                let here = self.est_pos();
                self.nav = Nav::Leg {
                    from: [here[0], here[1]],
                    to: pos,
                    speed_mps: self.speed_mps,
                    stop: true,
                };
            } else if vel_used && finite(&vel) {
                self.nav = Nav::Velocity {
                    vel,
                    acc: [0.0; 2],
                    until_us: now_us.saturating_add(VELOCITY_TIMEOUT_US),
                };
            }
            return;
        }
        // As ArduCopter's GUIDED: position with velocity (and acceleration)
        // is a moving target; position alone a point to fly to; velocity
        // (and acceleration) alone a velocity to hold for GUID_TIMEOUT.
        let vel = if vel_used && finite(&vel) {
            vel
        } else {
            [0.0; 3]
        };
        let acc = if acc_used && finite(&acc) {
            acc
        } else {
            [0.0; 3]
        };
        if pos_used && finite(&pos) {
            if vel_used || acc_used {
                self.nav = Nav::GuidedPva {
                    cmd: Kin2 {
                        pos: [pos[0], pos[1]],
                        vel: [vel[0], vel[1]],
                        acc: [acc[0], acc[1]],
                    },
                    z: pos[2],
                    vz: vel[2],
                    updated_us: now_us,
                };
            } else {
                self.nav = Nav::GuidedPos { pos };
            }
        } else if vel_used || acc_used {
            self.nav = Nav::Velocity {
                vel,
                acc: [acc[0], acc[1]],
                until_us: now_us.saturating_add(self.tuning.guid_timeout_us),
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
                        self.tuning.radius
                    };
                    let d = norm2([to[0] - pos[0], to[1] - pos[1]]);
                    let dz = (to[2] - pos[2]).abs();
                    // A stopping item counts as reached once nearly stopped near it.
                    let speed = norm2([self.body.vel_enu_mps[0], self.body.vel_enu_mps[1]]);
                    let arrived = if self.p.simple_guidance {
                        d <= radius
                            && dz <= ALT_TOLERANCE_M.max(radius / 2.0)
                            && (!stop || speed < 1.0 || d < 0.3)
                    } else {
                        self.copter_leg_reached(now_us as f64 * 1e-6, stop, d, radius)
                    };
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
        // Sensors first: boot milestones, GPS error, wind.
        for ev in self.boot.update(now_us as f64 * 1e-6) {
            self.on_boot_event(ev, now_us);
        }
        let (sigma, tau) = (self.p.gps_noise.sigma_m, self.p.gps_noise.tau_s);
        self.gps_err.step(sigma, tau, dt_s, &mut self.rng);
        let (gs, gt) = (self.p.wind.gust_mps, self.p.wind.gust_tau_s);
        self.gust.step(gs, gt, dt_s, &mut self.rng);
        let mean = self.p.wind.mean_enu_mps();
        let wind = [mean[0] + self.gust.value[0], mean[1] + self.gust.value[1]];

        self.update_auto(now_us);
        let lift;
        if self.p.simple_guidance {
            let cmd = self.control(now_us);
            lift = cmd[2];
            let on_ground = self.landed && cmd[2] <= 0.0;
            if self.landed && cmd[2] > 0.0 && self.armed {
                self.landed = false;
                self.landed_armed_since_us = None;
            }
            let limits = self.p.limits;
            dynamics::step(&mut self.body, cmd, wind, &limits, on_ground, dt_s);
        } else {
            let demand = self.copter_control(now_us, dt_s);
            lift = if matches!(self.nav, Nav::Land { .. }) {
                0.0
            } else {
                demand[2]
            };
            if self.landed && demand[2] > 0.05 && self.armed {
                self.landed = false;
                self.landed_armed_since_us = None;
            }
            let tau = self.tuning.input_tc + copter::AIRFRAME_LAG_S;
            let n = (copter::AIRFRAME_DELAY_S / dt_s).round() as usize;
            self.copter.delayed.push_back(demand);
            let mut applied = demand;
            while self.copter.delayed.len() > n {
                applied = self.copter.delayed.pop_front().unwrap_or(demand);
            }
            dynamics::step_airframe(
                &mut self.body,
                &mut self.copter.acc,
                applied,
                wind,
                tau,
                self.landed,
                dt_s,
            );
        }
        if !self.landed
            && self.body.pos_enu_m[2] <= 0.0
            && self.body.vel_enu_mps[2] <= 0.0
            && lift <= 0.0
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

    fn on_boot_event(&mut self, ev: BootEvent, now_us: u64) {
        let info = MavSeverity::MAV_SEVERITY_INFO;
        match ev {
            BootEvent::GpsFix => self.text(info, "GPS 1: detected u-blox"),
            BootEvent::Origin => {
                let pos = self.body.pos_enu_m;
                self.origin_enu_m = [pos[0], pos[1], 0.0];
                if !self.home_set {
                    self.home_enu_m = self.origin_enu_m;
                    self.home_set = true;
                }
                // Sent unasked, as ArduPilot does when the origin is set.
                self.emit(49, now_us);
                self.emit(242, now_us);
                self.text(info, "EKF3 IMU0 origin set");
                let alt = self.frame.origin().alt_m.round();
                self.text(info, &format!("Field Elevation Set: {alt}m"));
            }
            BootEvent::Armable => {}
            BootEvent::EkfUsingGps => self.text(info, "EKF3 IMU0 is using GPS"),
        }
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
                let vz = if pos[2] > self.tuning.land_alt_low {
                    lim.descent_mps
                } else {
                    lim.land_speed_mps
                };
                [h[0], h[1], -vz]
            }
            Nav::Stop { .. } => {
                let h = hold_xy([pos[0], pos[1]]);
                self.nav = Nav::Hold(pos);
                [h[0], h[1], 0.0]
            }
            Nav::GuidedPos { pos: t } => {
                let h = hold_xy([t[0], t[1]]);
                [h[0], h[1], vz_to(t[2])]
            }
            Nav::GuidedPva { cmd, z, .. } => {
                let h = hold_xy(cmd.pos);
                [h[0], h[1], vz_to(z)]
            }
            Nav::Velocity { vel, until_us, .. } => {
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
        MavMessage::FILE_TRANSFER_PROTOCOL(m) => m.target_system,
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
            boot: BootTimes::fast(0.0),
            streams_on: true,
            simple_guidance: true,
            param_overrides: Vec::new(),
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

    /// The reference binary, armed in STABILIZE after the pre-arm checks
    /// pass but before its EKF uses GPS, refuses GUIDED ("Mode change to
    /// Guided failed: requires position", seen with MAVSDK's arm then
    /// take-off) and stays armed; disarmed, GUIDED is taken from the EKF
    /// origin on; once the EKF uses GPS, armed too.
    #[test]
    fn guided_while_armed_needs_the_ekf_using_gps() {
        let frame = LocalFrame::new(crate::geo::Geo::default());
        let p = VehicleParams {
            sysid: 1,
            limits: Limits::default(),
            wind: Wind::default(),
            gps_noise: GpsNoise::default(),
            boot: BootTimes::arducopter(1.0),
            streams_on: false,
            simple_guidance: false,
            param_overrides: Vec::new(),
            disarm_delay_s: 0.0,
            legacy_mission_request: false,
            telemetry_interval_us: 100_000,
            seed: 1,
        };
        let mut v = Vehicle::new(p, frame, [0.0, 0.0, 0.0]);
        let gcs = Peer {
            sysid: 255,
            compid: 190,
        };
        let mut now_us = 0u64;
        let mut run_to = |v: &mut Vehicle, t_s: f64| {
            while (now_us as f64) < t_s * 1e6 {
                now_us += 20_000;
                v.step(now_us, 0.02);
            }
            v.drain_outbox().for_each(drop);
            now_us
        };
        // (COMMAND_ACK result, STATUSTEXTs) of one COMMAND_LONG.
        let command = |v: &mut Vehicle, cmd: MavCmd, p1: f32, p2: f32, now_us: u64| {
            let c = mavlink::dialects::ardupilotmega::COMMAND_LONG_DATA {
                target_system: 1,
                target_component: 1,
                command: cmd,
                confirmation: 0,
                param1: p1,
                param2: p2,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
            };
            v.handle(gcs, &MavMessage::COMMAND_LONG(c), now_us);
            let (mut result, mut texts) = (None, Vec::new());
            for m in v.drain_outbox() {
                match m {
                    MavMessage::COMMAND_ACK(a) if a.command == cmd => result = Some(a.result),
                    MavMessage::STATUSTEXT(t) => {
                        let n = t.text.iter().position(|b| *b == 0).unwrap_or(t.text.len());
                        texts.push(String::from_utf8_lossy(&t.text[..n]).into_owned());
                    }
                    _ => {}
                }
            }
            (result, texts)
        };
        let guided = Mode::Guided.custom() as f32;
        let set_mode = MavCmd::MAV_CMD_DO_SET_MODE;
        let arm = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
        // Armable (1 + 13 s), the EKF not yet using GPS (1 + 25 s).
        let t = run_to(&mut v, 15.0);
        assert_eq!(
            command(&mut v, arm, 1.0, 0.0, t).0,
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        let (r, texts) = command(&mut v, set_mode, 1.0, guided, t);
        assert_eq!(r, Some(MavResult::MAV_RESULT_FAILED));
        assert!(
            texts
                .iter()
                .any(|t| t == "Mode change to Guided failed: requires position"),
            "{texts:?}"
        );
        assert!(v.armed() && v.mode == Mode::Stabilize);
        // Disarmed, the predicted position will do.
        assert_eq!(
            command(&mut v, arm, 0.0, 0.0, t).0,
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        let (r, _) = command(&mut v, set_mode, 1.0, guided, t);
        assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
        assert_eq!(v.mode, Mode::Guided);
        // Once the EKF uses GPS, GUIDED is taken armed too.
        let (r, _) = command(&mut v, set_mode, 1.0, 0.0, t);
        assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
        let t = run_to(&mut v, 27.0);
        assert_eq!(
            command(&mut v, arm, 1.0, 0.0, t).0,
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        let (r, _) = command(&mut v, set_mode, 1.0, guided, t);
        assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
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
