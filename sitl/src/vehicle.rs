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
//!
//! Files: this one holds the state, message dispatch and the physics step;
//! `commands` (commands, arming, modes, parameters, guided setpoints),
//! `auto` (mission execution), `copter` and `simple` (the two guidance
//! models), `telemetry` (the streams).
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

mod auto;
mod commands;
mod copter;
mod simple;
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
mod tests;
