//! The ArduCopter behaviours a ground station can tell apart, on the
//! default (ArduCopter) model, driving one vehicle's state machine directly
//! in simulation time: streams only when asked, the boot timeline and its
//! refusals, health bits, parameters, FTP, mission requests, GUIDED
//! timeouts, BRAKE, landed state, AUTO slow-downs at dense waypoints.
#![allow(deprecated)]

mod common;

use mavdock_sitl::fleet::build_vehicles;
use mavdock_sitl::mission::Peer;
use mavdock_sitl::vehicle::Vehicle;
use mavdock_sitl::{FleetConfig, LocalFrame, MissionItem, VehicleConfig};
use mavlink::dialects::ardupilotmega::*;

const GCS: Peer = Peer {
    sysid: 255,
    compid: 190,
};

struct Sim {
    v: Vehicle,
    now_us: u64,
}

impl Sim {
    fn new(cfg: FleetConfig) -> Sim {
        Sim {
            v: build_vehicles(&cfg).remove(0),
            now_us: 0,
        }
    }

    fn landed() -> Sim {
        let mut cfg = FleetConfig::default();
        cfg.vehicles.push(VehicleConfig::at_enu(1, 0.0, 0.0));
        Sim::new(cfg)
    }

    /// Hovering at 20 m, boot done, in `mode`.
    fn hovering(mode: u32) -> Sim {
        let mut cfg = FleetConfig::default();
        let mut vc = VehicleConfig::at_enu(1, 0.0, 0.0);
        vc.start_alt_m = 20.0;
        cfg.vehicles.push(vc);
        let mut s = Sim::new(cfg);
        s.set_mode(mode);
        s
    }

    /// Runs until `t_s`, returning what the vehicle sent.
    fn run_until(&mut self, t_s: f64) -> Vec<MavMessage> {
        let mut out = Vec::new();
        while (self.now_us as f64) < t_s * 1e6 {
            self.now_us += 20_000;
            self.v.step(self.now_us, 0.02);
            out.extend(self.v.drain_outbox());
        }
        out
    }

    fn send(&mut self, m: MavMessage) -> Vec<MavMessage> {
        self.v.handle(GCS, &m, self.now_us);
        self.v.drain_outbox().collect()
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> (MavResult, Vec<MavMessage>) {
        let out = self.send(common::command_long(cmd, p));
        let r = out
            .iter()
            .find_map(|m| match m {
                MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
                _ => None,
            })
            .expect("a COMMAND_ACK");
        (r, out)
    }

    fn set_mode(&mut self, mode: u32) -> MavResult {
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .0
    }

    fn arm(&mut self) -> (MavResult, Vec<String>) {
        let (r, out) = self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        (r, texts(&out))
    }

    fn speed(&self) -> f64 {
        let v = self.v.truth(self.now_us).vel_enu_mps;
        (v[0] * v[0] + v[1] * v[1]).sqrt()
    }

    fn pos(&self) -> [f64; 3] {
        self.v.truth(self.now_us).pos_enu_m
    }

    fn velocity_setpoint(&mut self, east: f32) {
        self.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: 0.0,
                y: 0.0,
                z: 0.0,
                vx: 0.0,
                vy: east,
                vz: 0.0,
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw: 0.0,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(0b1101_1100_0111),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            },
        ));
    }
}

fn texts(out: &[MavMessage]) -> Vec<String> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect()
}

fn ids(out: &[MavMessage]) -> std::collections::BTreeSet<u32> {
    out.iter().map(mavlink::Message::message_id).collect()
}

fn interval(id: f32, us: f32) -> [f32; 7] {
    [id, us, 0.0, 0.0, 0.0, 0.0, 0.0]
}

#[test]
fn only_heartbeat_until_streams_are_requested_then_at_the_requested_rates() {
    let mut s = Sim::landed();
    let quiet = s.run_until(5.0);
    assert_eq!(ids(&quiet), [0].into(), "only HEARTBEAT unasked");
    assert!((5..=6).contains(&quiet.len()), "at 1 Hz: {}", quiet.len());
    let (r, _) = s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        interval(33.0, 100_000.0),
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let (r, _) = s.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        interval(32.0, 100_000.0),
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let out = s.run_until(7.0);
    let gpi: Vec<_> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::GLOBAL_POSITION_INT(p) => Some((p.lat, p.lon)),
            _ => None,
        })
        .collect();
    assert!((19..=21).contains(&gpi.len()), "10 Hz: {}", gpi.len());
    assert!(
        gpi.iter().all(|p| *p == (0, 0)),
        "lat = lon = 0 before the fix"
    );
    assert!(
        !ids(&out).contains(&32),
        "no LOCAL_POSITION_NED before the EKF origin"
    );
    // The origin at ~19.5 s: GPS_GLOBAL_ORIGIN and HOME_POSITION unasked,
    // then LOCAL_POSITION_NED.
    let out = s.run_until(21.0);
    assert!(
        ids(&out).is_superset(&[32, 49, 242].into()),
        "{:?}",
        ids(&out)
    );
    assert!(texts(&out).iter().any(|t| t == "EKF3 IMU0 origin set"));
    // REQUEST_DATA_STREAM works too (EXTENDED_STATUS: SYS_STATUS, GPS_RAW_INT...).
    s.send(MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: 2,
        target_system: 1,
        target_component: 1,
        req_stream_id: MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS,
        start_stop: 1,
    }));
    let out = s.run_until(23.0);
    assert!(
        ids(&out).is_superset(&[1, 24, 245].into()),
        "{:?}",
        ids(&out)
    );
}

#[test]
fn boot_follows_arducopter_and_arming_is_refused_until_ready() {
    let mut s = Sim::landed();
    let out = s.run_until(9.0);
    assert!(texts(&out).is_empty(), "{:?}", texts(&out));
    let (r, t) = s.arm();
    assert_eq!(r, MavResult::MAV_RESULT_FAILED);
    assert!(t[0].starts_with("PreArm: GPS"), "{t:?}");
    let out = s.run_until(11.0);
    assert!(
        texts(&out).iter().any(|t| t.contains("u-blox")),
        "the fix at 10 s"
    );
    let (r, t) = s.arm();
    assert_eq!(r, MavResult::MAV_RESULT_FAILED, "no origin yet");
    assert!(t[0].starts_with("PreArm:"), "{t:?}");
    let sys_status = |s: &Sim| match s.v.message(1, s.now_us) {
        MavMessage::SYS_STATUS(m) => m.onboard_control_sensors_health.bits(),
        _ => unreachable!(),
    };
    s.run_until(21.0);
    assert_eq!(
        sys_status(&s) & 0x1000_0000,
        0,
        "no pre-arm bit before armable"
    );
    assert_eq!(
        s.set_mode(4),
        MavResult::MAV_RESULT_ACCEPTED,
        "GUIDED once the origin is set"
    );
    s.run_until(24.0);
    assert_eq!(sys_status(&s), 0x5771_9c2f, "healthy, pre-arm bit set");
    let (r, t) = s.arm();
    assert_eq!(r, MavResult::MAV_RESULT_FAILED);
    assert_eq!(t, ["Arm: Need Position Estimate"]);
    // STABILIZE arms once armable.
    s.set_mode(0);
    assert_eq!(s.arm().0, MavResult::MAV_RESULT_ACCEPTED);
    let (r, _) = s.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let out = s.run_until(36.0);
    assert!(texts(&out).iter().any(|t| t == "EKF3 IMU0 is using GPS"));
    s.set_mode(4);
    assert_eq!(s.arm().0, MavResult::MAV_RESULT_ACCEPTED);
    let (r, _) = s.command(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let ess = |s: &Sim| match s.v.message(245, s.now_us) {
        MavMessage::EXTENDED_SYS_STATE(e) => e.landed_state,
        _ => unreachable!(),
    };
    s.run_until(38.0);
    assert_eq!(ess(&s), MavLandedState::MAV_LANDED_STATE_TAKEOFF);
    s.run_until(50.0);
    assert!((s.pos()[2] - 10.0).abs() < 0.5, "{:?}", s.pos());
    assert_eq!(ess(&s), MavLandedState::MAV_LANDED_STATE_IN_AIR);
}

/// Seen on the reference binary with MAVSDK's arm then take-off (COMMAND_ACK
/// 4 to DO_SET_MODE GUIDED, "Mode change to Guided failed: requires
/// position", repeated until "EKF3 IMU0 is using GPS"): armed, GUIDED needs
/// the EKF's absolute position; the vehicle stays armed in STABILIZE.
#[test]
fn guided_while_armed_before_the_ekf_uses_gps_is_refused() {
    let mut s = Sim::landed();
    s.run_until(24.0);
    s.set_mode(0);
    assert_eq!(s.arm().0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(s.set_mode(4), MavResult::MAV_RESULT_FAILED);
    assert!(s.v.armed());
    assert_eq!(s.v.truth(s.now_us).mode, mavdock_sitl::Mode::Stabilize);
    // Once the EKF uses GPS the same request is taken.
    s.run_until(36.0);
    if !s.v.armed() {
        assert_eq!(s.arm().0, MavResult::MAV_RESULT_ACCEPTED);
    }
    assert_eq!(s.set_mode(4), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn fast_boot_is_ready_at_the_fix() {
    let mut cfg = FleetConfig {
        fast_boot: true,
        gps_fix_s: 0.5,
        ..FleetConfig::default()
    };
    cfg.vehicles.push(VehicleConfig::at_enu(1, 0.0, 0.0));
    let mut s = Sim::new(cfg);
    s.run_until(0.6);
    s.set_mode(4);
    assert_eq!(s.arm().0, MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn parameters_ftp_and_autopilot_version_as_arducopter_4_8() {
    let mut s = Sim::landed();
    let out = s.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let params: Vec<(String, f32, u16)> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => Some((
                p.param_id.to_str().unwrap().to_owned(),
                p.param_value,
                p.param_count,
            )),
            _ => None,
        })
        .collect();
    assert_eq!(params.len(), usize::from(params[0].2));
    let get = |n: &str| params.iter().find(|p| p.0 == n).map(|p| p.1);
    assert_eq!(get("WP_SPD"), Some(10.0));
    assert_eq!(get("WPNAV_SPEED"), Some(1000.0));
    assert_eq!(get("PSC_NE_VEL_P"), Some(2.0));
    assert_eq!(get("GUID_TIMEOUT"), Some(3.0));
    assert_eq!(get("MAV_SYSID"), Some(1.0));
    assert_eq!(get("FENCE_ENABLE"), Some(0.0));
    // PARAM_SET persists and answers with the new value (and its alias).
    let mut id = [0u8; 16];
    id[..6].copy_from_slice(b"WP_SPD");
    let out = s.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 6.0,
        target_system: 1,
        target_component: 1,
        param_id: id.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let set: Vec<_> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => {
                Some((p.param_id.to_str().unwrap().to_owned(), p.param_value))
            }
            _ => None,
        })
        .collect();
    assert_eq!(set, [("WP_SPD".into(), 6.0), ("WPNAV_SPEED".into(), 600.0)]);
    // FTP: a clean NAK, so the peer falls back to PARAM_REQUEST_LIST.
    let mut payload = [0u8; 251];
    payload[0] = 7; // seq
    payload[3] = 4; // OpenFileRO
    let out = s.send(MavMessage::FILE_TRANSFER_PROTOCOL(
        FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 1,
            payload,
        },
    ));
    let MavMessage::FILE_TRANSFER_PROTOCOL(f) = &out[0] else {
        panic!("{out:?}")
    };
    assert_eq!(
        (f.payload[0], f.payload[3], f.payload[5], f.payload[12]),
        (8, 129, 4, 10)
    );
    assert_eq!((f.target_system, f.target_component), (255, 190));
    let (_, out) = s.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, interval(148.0, 0.0));
    let av = out
        .iter()
        .find_map(|m| match m {
            MavMessage::AUTOPILOT_VERSION(a) => Some(a.clone()),
            _ => None,
        })
        .unwrap();
    assert!(
        av.capabilities
            .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
    );
    assert_eq!(av.flight_sw_version >> 16, 0x0408);
}

#[test]
fn mission_count_is_answered_with_the_legacy_mission_request() {
    let mut s = Sim::landed();
    let out = s.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 2,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    }));
    assert!(
        matches!(&out[0], MavMessage::MISSION_REQUEST(r) if r.seq == 0),
        "{out:?}"
    );
}

#[test]
fn a_guided_velocity_stops_after_guid_timeout() {
    let mut s = Sim::hovering(4);
    s.velocity_setpoint(3.0);
    s.run_until(2.5);
    assert!((s.speed() - 3.0).abs() < 0.3, "speed {}", s.speed());
    // GUID_TIMEOUT (3 s): velocity to zero, so it stops about 1.7 m past
    // the 3 s mark (9 m from the start) and settles there.
    s.run_until(10.0);
    assert!(s.speed() < 0.1, "stopped: {}", s.speed());
    assert!(
        (8.0..10.0).contains(&s.pos()[0]),
        "stopped at {:?}",
        s.pos()
    );
    // A refreshed setpoint keeps it going.
    let mut s = Sim::hovering(4);
    for k in 1..=10 {
        s.velocity_setpoint(3.0);
        s.run_until(f64::from(k) * 0.5);
    }
    assert!((s.speed() - 3.0).abs() < 0.3, "speed {}", s.speed());
}

#[test]
fn brake_stops_quickly_loiter_more_gently() {
    let stop = |mode: u32| {
        let mut s = Sim::hovering(4);
        for k in 1..=16 {
            s.velocity_setpoint(6.0);
            s.run_until(f64::from(k) * 0.5);
        }
        assert!((s.speed() - 6.0).abs() < 0.4, "speed {}", s.speed());
        let at = s.pos();
        assert_eq!(s.set_mode(mode), MavResult::MAV_RESULT_ACCEPTED);
        s.run_until(20.0);
        assert!(s.speed() < 0.1);
        s.pos()[0] - at[0]
    };
    let brake = stop(17);
    let loiter = stop(5);
    // Measured on the reference ArduCopter 4.8 SITL from 6 m/s (GUIDED
    // velocity, then the mode change): BRAKE stops in 11.2 m, LOITER in
    // 12.2 m (it waits LOIT_BRK_DELAY before braking). Within 25 %:
    println!("from 6 m/s: BRAKE {brake:.1} m (reference 11.2), LOITER {loiter:.1} m (12.2)");
    assert!(
        (11.2 * 0.75..11.2 * 1.25).contains(&brake),
        "BRAKE stops in {brake:.1} m"
    );
    assert!(
        (12.2 * 0.75..12.2 * 1.25).contains(&loiter),
        "LOITER stops in {loiter:.1} m"
    );
}

#[test]
fn auto_slows_down_at_closely_spaced_waypoints() {
    let top_speed = |spacing_m: f64| {
        let mut cfg = FleetConfig::default();
        let mut vc = VehicleConfig::at_enu(1, 0.0, 0.0);
        vc.start_alt_m = 20.0;
        let f = LocalFrame::new(cfg.origin);
        let wp = |e: f64| {
            let g = f.to_geo([e, 0.0, 0.0]);
            MissionItem::waypoint(g.lat_deg, g.lon_deg, 20.0)
        };
        let mut items = vec![wp(0.0), MissionItem::change_speed(5.0)];
        items.extend((1..=(60.0 / spacing_m) as i32).map(|k| wp(f64::from(k) * spacing_m)));
        vc.mission = items;
        vc.start_mission = true;
        cfg.vehicles.push(vc);
        let mut s = Sim::new(cfg);
        let mut top: f64 = 0.0;
        for k in 1..=600 {
            s.run_until(f64::from(k) * 0.1);
            top = top.max(s.speed());
        }
        assert!(
            (s.pos()[0] - 60.0).abs() < 0.5,
            "ends at the last waypoint: {:?}",
            s.pos()
        );
        top
    };
    let sparse = top_speed(60.0);
    let dense = top_speed(4.0);
    assert!(
        sparse > 4.8,
        "a 60 m leg reaches the set 5 m/s: {sparse:.2}"
    );
    assert!(
        dense < 0.8 * sparse,
        "4 m legs stay slower: {dense:.2} vs {sparse:.2}"
    );
}

#[test]
fn rtl_climbs_flies_home_on_a_curve_and_lands() {
    let mut s = Sim::hovering(4);
    // 30 m east at 8 m up, then RTL (RTL_ALT_M 15).
    s.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 0,
            x: 0.0,
            y: 30.0,
            z: -8.0,
            vx: 0.0,
            vy: 0.0,
            vz: 0.0,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(0b1101_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        },
    ));
    s.run_until(25.0);
    let p = s.pos();
    assert!(
        (p[0] - 30.0).abs() < 0.3 && (p[2] - 8.0).abs() < 0.3,
        "{p:?}"
    );
    assert_eq!(s.set_mode(6), MavResult::MAV_RESULT_ACCEPTED);
    let mut top: f64 = 0.0;
    let mut out = Vec::new();
    for k in 251..=900 {
        out.extend(s.run_until(f64::from(k) * 0.1));
        top = top.max(s.pos()[2]);
    }
    let p = s.pos();
    assert!(
        (top - 15.0).abs() < 0.5,
        "climbed to RTL_ALT_M first: {top:.2}"
    );
    assert!(
        p[0].abs() < 0.5 && p[1].abs() < 0.5 && p[2] == 0.0,
        "landed home: {p:?}"
    );
    assert!(!s.v.armed(), "disarmed on touchdown");
    assert!(texts(&out).iter().any(|t| t == "Land complete"));
}
