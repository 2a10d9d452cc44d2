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
