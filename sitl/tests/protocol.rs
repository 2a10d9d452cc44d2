//! Protocol behaviour of the simulated vehicles against a test ground station
//! over loopback UDP: streams, arming rules, command acks, message intervals,
//! mission upload / download / clear, retries, timeouts, DENIED, INVALID_SEQUENCE.
#![allow(deprecated)]

mod common;

use std::time::Duration;

use common::*;
use mavdock_sitl::{Fleet, FleetConfig};
use mavlink::dialects::ardupilotmega::*;

const WAIT: Duration = Duration::from_secs(3);

fn fleet_cfg(n: usize, speedup: f64) -> FleetConfig {
    let mut c = FleetConfig::grid(n, 10.0).simplified();
    c.speedup = speedup;
    c.gps_fix_s = 1.0;
    c
}

/// Starts `cfg` and a ground station for its first vehicle.
async fn connect(cfg: FleetConfig) -> (Fleet, Gcs) {
    let fleet = Fleet::start(cfg).await.unwrap();
    let g = Gcs::new(fleet.vehicles()[0].addr).await;
    (fleet, g)
}

/// The next `n` GLOBAL_POSITION_INT that `keep` accepts.
async fn positions(
    g: &Gcs,
    n: usize,
    keep: impl Fn(&GLOBAL_POSITION_INT_DATA) -> bool,
) -> Vec<GLOBAL_POSITION_INT_DATA> {
    let mut out = Vec::new();
    while out.len() < n {
        let p = g
            .expect(WAIT, |m| match m {
                MavMessage::GLOBAL_POSITION_INT(p) if keep(p) => Some(p.clone()),
                _ => None,
            })
            .await
            .expect("GLOBAL_POSITION_INT");
        out.push(p);
    }
    out
}

/// time_boot_ms of the next `n` GLOBAL_POSITION_INT.
async fn position_times_ms(g: &Gcs, n: usize) -> Vec<u32> {
    positions(g, n, |_| true)
        .await
        .iter()
        .map(|p| p.time_boot_ms)
        .collect()
}

/// The custom mode of the next HEARTBEAT.
async fn heartbeat_mode(g: &Gcs) -> Option<u32> {
    g.expect(WAIT, |m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.custom_mode),
        _ => None,
    })
    .await
}

/// Asks for the mission list; the count the vehicle answers (home included).
async fn mission_count(g: &mut Gcs) -> Option<u16> {
    g.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        },
    ))
    .await;
    g.expect(WAIT, |m| match m {
        MavMessage::MISSION_COUNT(c) => Some(c.count),
        _ => None,
    })
    .await
}

/// The next MISSION_ITEM_REACHED within `wall`.
async fn reached(g: &Gcs, wall: Duration) -> Option<u16> {
    g.expect(wall, |m| match m {
        MavMessage::MISSION_ITEM_REACHED(r) => Some(r.seq),
        _ => None,
    })
    .await
}

async fn arm(g: &mut Gcs, on: bool) -> Option<MavResult> {
    let p1 = if on { 1.0 } else { 0.0 };
    g.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [p1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vehicles_listen_on_distinct_loopback_ports_and_stream() {
    let fleet = Fleet::start(fleet_cfg(3, 20.0)).await.unwrap();
    let vs = fleet.vehicles().to_vec();
    assert_eq!(vs.len(), 3);
    assert!(
        vs.iter()
            .all(|v| v.addr.ip().is_loopback() && v.addr.port() != 0)
    );
    assert!(vs[0].addr != vs[1].addr);
    for v in &vs {
        let mut g = Gcs::new(v.addr).await;
        g.heartbeat().await;
        let (h, hb) = g
            .expect(WAIT, |m| match m {
                MavMessage::HEARTBEAT(hb) => Some(hb.clone()),
                _ => None,
            })
            .await
            .map(|hb| (v.sysid, hb))
            .expect("heartbeat");
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert_eq!(hb.custom_mode, 0, "boots in STABILIZE");
        let _ = h;
        // The sender's system id is the vehicle's.
        let (hdr, _) = g.recv(WAIT).await.unwrap();
        assert_eq!(hdr.system_id, u32::from(v.sysid));
        assert_eq!(hdr.component_id, 1);
    }
    // After the fix (1 s sim) positions are real; at 10 Hz by default, in simulation time.
    let mut g = Gcs::new(vs[0].addr).await;
    g.heartbeat().await;
    let ps = positions(&g, 12, |p| p.lat != 0).await;
    assert!(
        ps.iter()
            .all(|p| (f64::from(p.lat) * 1e-7 - -35.363262).abs() < 1e-3)
    );
    let times: Vec<u32> = ps.iter().map(|p| p.time_boot_ms).collect();
    let gaps: Vec<u32> = times.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(
        gaps.iter().all(|&d| d == 100),
        "10 Hz in sim time: {gaps:?}"
    );
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn position_is_zero_before_the_gps_fix_and_arming_is_refused() {
    let mut cfg = fleet_cfg(1, 10.0);
    cfg.gps_fix_s = 1.5;
    let (fleet, mut g) = connect(cfg).await;
    g.heartbeat().await;
    let p = &positions(&g, 1, |_| true).await[0];
    assert!(p.time_boot_ms < 1500);
    assert_eq!((p.lat, p.lon), (0, 0));
    assert_eq!(arm(&mut g, true).await, Some(MavResult::MAV_RESULT_FAILED));
    fleet.wait_until(1.6).await;
    assert_eq!(
        arm(&mut g, true).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(fleet.truth()[0].armed);
    let r = arm(&mut g, false).await;
    assert_eq!(
        r,
        Some(MavResult::MAV_RESULT_ACCEPTED),
        "disarm on the ground"
    );
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_are_acked_with_the_right_result() {
    let (fleet, mut g) = connect(fleet_cfg(1, 20.0)).await;
    fleet.wait_until(1.1).await;
    use MavCmd::*;
    // Takeoff outside GUIDED, or disarmed, fails.
    assert_eq!(
        g.command(MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 10.])
            .await,
        Some(MavResult::MAV_RESULT_FAILED)
    );
    // Unknown mode number fails; GUIDED is accepted and shows in the heartbeat.
    assert_eq!(
        g.command(MAV_CMD_DO_SET_MODE, [1., 99., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_FAILED)
    );
    assert_eq!(
        g.command(MAV_CMD_DO_SET_MODE, [1., 4., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(heartbeat_mode(&g).await, Some(4));
    // AUTO and MISSION_START without a mission fail.
    assert_eq!(
        g.command(MAV_CMD_MISSION_START, [0.0; 7]).await,
        Some(MavResult::MAV_RESULT_FAILED)
    );
    assert_eq!(
        g.command(MAV_CMD_DO_SET_MODE, [1., 3., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_FAILED)
    );
    // Unsupported command.
    assert_eq!(
        g.command(MAV_CMD_DO_SET_SERVO, [1., 1500., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_UNSUPPORTED)
    );
    // DO_CHANGE_SPEED, REQUEST_MESSAGE (AUTOPILOT_VERSION, then the message).
    assert_eq!(
        g.command(MAV_CMD_DO_CHANGE_SPEED, [1., 7., -1., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        g.command(MAV_CMD_REQUEST_MESSAGE, [148., 0., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let v = g
        .expect(WAIT, |m| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.capabilities),
            _ => None,
        })
        .await
        .unwrap();
    assert!(v.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT));
    assert_eq!(
        g.command(MAV_CMD_REQUEST_MESSAGE, [9999., 0., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_DENIED)
    );
    // SET_MODE message is acked as DO_SET_MODE; MAVLink 1 frames are accepted too.
    g.send_v1(&MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 5,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }))
    .await;
    let r = g
        .expect(WAIT, |m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == MAV_CMD_DO_SET_MODE => Some(a.result),
            _ => None,
        })
        .await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(fleet.truth()[0].mode, mavdock_sitl::Mode::Loiter);
    // Messages for another system are ignored.
    g.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MAV_CMD_DO_SET_MODE,
        param1: 1.0,
        param2: 4.0,
        target_system: 42,
        target_component: 1,
        ..Default::default()
    }))
    .await;
    let stray = g
        .expect(Duration::from_millis(300), |m| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.command),
            _ => None,
        })
        .await;
    assert_eq!(stray, None);
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn message_interval_is_honoured_in_simulation_time() {
    let (fleet, mut g) = connect(fleet_cfg(1, 20.0)).await;
    let r = g
        .command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [33., 500_000., 0., 0., 0., 0., 0.],
        )
        .await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    // The first sample comes at once; the cadence holds from then on.
    let t = position_times_ms(&g, 5).await;
    assert!(t[1..].windows(2).all(|w| w[1] - w[0] == 500), "{t:?}");
    // Disable (-1): no more GLOBAL_POSITION_INT.
    let r = g
        .command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [33., -1., 0., 0., 0., 0., 0.],
        )
        .await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    let none = g
        .expect(Duration::from_millis(400), |m| match m {
            MavMessage::GLOBAL_POSITION_INT(p) => Some(p.time_boot_ms),
            _ => None,
        })
        .await;
    assert_eq!(none, None);
    // REQUEST_DATA_STREAM POSITION at 2 Hz brings it back at 500 ms.
    g.send(&MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: 2,
        target_system: 1,
        target_component: 1,
        req_stream_id: MavDataStream::MAV_DATA_STREAM_POSITION,
        start_stop: 1,
    }))
    .await;
    let t = position_times_ms(&g, 4).await;
    assert!(t[1..].windows(2).all(|w| w[1] - w[0] == 500), "{t:?}");
    // Unknown message id is denied.
    let r = g
        .command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [4321., 100_000., 0., 0., 0., 0., 0.],
        )
        .await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_DENIED));
    fleet.shutdown().await.unwrap();
}

/// Uploads `items` answering the vehicle's requests; returns the final ack.
async fn upload(g: &mut Gcs, items: &[MavMessage]) -> Option<MavMissionResult> {
    g.send(&count(items.len() as u16)).await;
    loop {
        let ev = g
            .expect(WAIT, |m| {
                mission_request(m)
                    .map(Ok)
                    .or_else(|| mission_ack(m).map(Err))
            })
            .await?;
        match ev {
            Ok(seq) => g.send(&items[usize::from(seq)]).await,
            Err(ack) => return Some(ack),
        }
    }
}

fn wp(seq: u16, lat: f64, lon: f64, alt: f32) -> MavMessage {
    item_int(
        seq,
        MavCmd::MAV_CMD_NAV_WAYPOINT,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [0.0; 4],
        (lat * 1e7) as i32,
        (lon * 1e7) as i32,
        alt,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mission_upload_download_and_clear() {
    let (fleet, mut g) = connect(fleet_cfg(1, 20.0)).await;
    fleet.wait_until(1.1).await;
    let items = vec![
        wp(0, 0.0, 0.0, 0.0),
        item_int(
            1,
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            MavFrame::MAV_FRAME_MISSION,
            [1., 6., -1., 0.],
            0,
            0,
            0.,
        ),
        wp(2, -35.3632, 149.1653, 20.0),
        item_int(
            3,
            MavCmd::MAV_CMD_NAV_LAND,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            [0.0; 4],
            0,
            0,
            0.,
        ),
    ];
    assert_eq!(
        upload(&mut g, &items).await,
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    let text = g
        .expect(WAIT, |m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .await;
    assert_eq!(text.as_deref(), Some("Flight plan received"));
    // Download.
    assert_eq!(mission_count(&mut g).await, Some(4));
    let mut back = Vec::new();
    for seq in 0..4 {
        g.send(&request_int(seq)).await;
        let it = g
            .expect(WAIT, |m| match m {
                MavMessage::MISSION_ITEM_INT(i) if i.seq == seq => Some(i.clone()),
                _ => None,
            })
            .await
            .unwrap();
        back.push(it);
    }
    // Item 0 is the real home (where the vehicle booted), not the uploaded zeros.
    assert!(
        (f64::from(back[0].x) * 1e-7 - -35.363262).abs() < 1e-6,
        "{:?}",
        back[0]
    );
    for (k, b) in back.iter().enumerate().skip(1) {
        let MavMessage::MISSION_ITEM_INT(sent) = &items[k] else {
            unreachable!()
        };
        assert_eq!(
            (b.command, b.x, b.y, b.z, b.param2),
            (sent.command, sent.x, sent.y, sent.z, sent.param2)
        );
    }
    // Frame 6 comes back as 3, as on a real ArduCopter.
    assert_eq!(back[2].frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT);
    // Legacy float download of the same item.
    g.send(&MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
        seq: 2,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }))
    .await;
    let f = g
        .expect(WAIT, |m| match m {
            MavMessage::MISSION_ITEM(i) => Some(i.clone()),
            _ => None,
        })
        .await
        .unwrap();
    assert!((f64::from(f.x) - -35.3632).abs() < 1e-5);
    // Clear.
    g.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }))
    .await;
    assert_eq!(
        g.expect(WAIT, mission_ack).await,
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    assert_eq!(mission_count(&mut g).await, Some(1), "only home is left");
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_retries_denies_and_flags_sequence_errors() {
    let (fleet, mut g) = connect(fleet_cfg(1, 20.0)).await;
    let mut other = Gcs::with_id(g.to, 254).await;
    g.send(&count(2)).await;
    let first = g.expect(WAIT, mission_request).await;
    assert_eq!(first, Some(0));
    // Silence: the vehicle asks again for the same item (after 1 s sim).
    let (_, again) = {
        let t0 = fleet.sim_time_s();
        let again = g.expect(WAIT, mission_request).await;
        (t0, again)
    };
    assert_eq!(again, Some(0));
    // A second ground station is denied while the upload runs.
    other.send(&count(3)).await;
    assert_eq!(
        other.expect(WAIT, mission_ack).await,
        Some(MavMissionResult::MAV_MISSION_DENIED)
    );
    // Out-of-order item: INVALID_SEQUENCE, upload continues.
    g.send(&wp(1, -35.3, 149.1, 10.0)).await;
    assert_eq!(
        g.expect(WAIT, mission_ack).await,
        Some(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
    );
    g.send(&wp(0, 0.0, 0.0, 0.0)).await;
    assert_eq!(g.expect(WAIT, mission_request).await, Some(1));
    // Then nothing: after 8 s sim without progress the vehicle cancels.
    let t0 = fleet.sim_time_s();
    let ack = g.expect(Duration::from_secs(5), mission_ack).await;
    assert_eq!(ack, Some(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED));
    let dt = fleet.sim_time_s() - t0;
    assert!((6.5..9.5).contains(&dt), "cancelled after {dt} s sim");
    // An unsupported item aborts with UNSUPPORTED.
    let bad = item_int(
        1,
        MavCmd::MAV_CMD_DO_SET_SERVO,
        MavFrame::MAV_FRAME_MISSION,
        [1., 1500., 0., 0.],
        0,
        0,
        0.,
    );
    assert_eq!(
        upload(&mut g, &[wp(0, 0.0, 0.0, 0.0), bad]).await,
        Some(MavMissionResult::MAV_MISSION_UNSUPPORTED)
    );
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn legacy_firmware_requests_with_mission_request() {
    let mut cfg = fleet_cfg(1, 20.0);
    cfg.legacy_mission_request = true;
    let (fleet, mut g) = connect(cfg).await;
    g.send(&count(1)).await;
    let r = g
        .expect(WAIT, |m| match m {
            MavMessage::MISSION_REQUEST(r) => Some(Ok(r.seq)),
            MavMessage::MISSION_REQUEST_INT(r) => Some(Err(r.seq)),
            _ => None,
        })
        .await;
    assert_eq!(r, Some(Ok(0)));
    // Answered with MISSION_ITEM_INT, as ArduPilot accepts.
    g.send(&wp(0, 0.0, 0.0, 0.0)).await;
    assert_eq!(
        g.expect(WAIT, mission_ack).await,
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mission_execution_reports_current_reached_and_complete() {
    let mut cfg = FleetConfig {
        speedup: 40.0,
        ..FleetConfig::default().simplified()
    };
    let mut v = mavdock_sitl::VehicleConfig::at_enu(1, 0.0, 0.0);
    v.start_alt_m = 10.0; // hovering, armed, LOITER
    cfg.vehicles.push(v);
    let f = mavdock_sitl::LocalFrame::new(cfg.origin);
    let (fleet, mut g) = connect(cfg).await;
    let at = |e: f64, n: f64| f.to_geo([e, n, 0.0]);
    let (a, b, c) = (at(20.0, 0.0), at(20.0, 20.0), at(0.0, 20.0));
    let items = vec![
        wp(0, 0.0, 0.0, 0.0),
        wp(1, a.lat_deg, a.lon_deg, 10.0),
        wp(2, b.lat_deg, b.lon_deg, 10.0),
        wp(3, c.lat_deg, c.lon_deg, 10.0),
    ];
    assert_eq!(
        upload(&mut g, &items).await,
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    let cur = g
        .expect(WAIT, |m| match m {
            MavMessage::MISSION_CURRENT(c) => Some(c.clone()),
            _ => None,
        })
        .await
        .unwrap();
    assert_eq!(
        (cur.total, cur.mission_state),
        (3, MissionState::MISSION_STATE_NOT_STARTED)
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        heartbeat_mode(&g).await,
        Some(3),
        "MISSION_START switches to AUTO"
    );
    assert_eq!(reached(&g, Duration::from_secs(5)).await, Some(1));
    // A repeated MISSION_START (as after a lost ACK) is accepted and, as on
    // ArduCopter, does not restart the running mission: it goes on to item 2.
    assert_eq!(
        g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        reached(&g, Duration::from_secs(5)).await,
        Some(2),
        "not restarted from item 1"
    );
    // Skip item 2.
    g.send(&MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
        seq: 3,
        target_system: 1,
        target_component: 1,
    }))
    .await;
    let cur = g
        .expect(WAIT, |m| match m {
            MavMessage::MISSION_CURRENT(c) if c.seq == 3 => Some(c.mission_state),
            _ => None,
        })
        .await;
    assert_eq!(cur, Some(MissionState::MISSION_STATE_ACTIVE));
    let mut seen = Vec::new();
    let state = g
        .expect(Duration::from_secs(5), |m| match m {
            MavMessage::MISSION_ITEM_REACHED(r) => {
                seen.push(r.seq);
                None
            }
            MavMessage::MISSION_CURRENT(c)
                if c.mission_state == MissionState::MISSION_STATE_COMPLETE =>
            {
                Some(c.seq)
            }
            _ => None,
        })
        .await;
    assert_eq!(state, Some(3));
    assert_eq!(seen, vec![3], "item 2 skipped");
    // It stays in AUTO, holding at the last item.
    let t = fleet.truth()[0].clone();
    assert_eq!(t.mode, mavdock_sitl::Mode::Auto);
    assert!(
        t.pos_enu_m[0].abs() < 0.5 && (t.pos_enu_m[1] - 20.0).abs() < 2.0,
        "{t:?}"
    );
    fleet.shutdown().await.unwrap();
}

/// NAV_DELAY's absolute form (param1 = -1, param2..4 = UTC hour, minute,
/// second), on the vehicle's simulated UTC as its SYSTEM_TIME reports it:
/// the mission holds until that second, then goes on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nav_delay_waits_for_a_utc_time_of_day() {
    let mut cfg = FleetConfig {
        speedup: 20.0,
        truth_hz: 50.0,
        ..FleetConfig::default().simplified()
    };
    let mut v = mavdock_sitl::VehicleConfig::at_enu(1, 0.0, 0.0);
    v.start_alt_m = 10.0;
    cfg.vehicles.push(v);
    let f = mavdock_sitl::LocalFrame::new(cfg.origin);
    let fleet = Fleet::start(cfg).await.unwrap();
    let mut g = Gcs::new(fleet.vehicles()[0].addr).await;
    g.heartbeat().await; // the vehicle streams to whoever it hears from
    let (unix_us, boot_ms) = g
        .expect(WAIT, |m| match m {
            MavMessage::SYSTEM_TIME(t) => Some((t.time_unix_usec, t.time_boot_ms)),
            _ => None,
        })
        .await
        .unwrap();
    // At least 4 s of vehicle time ahead, on a whole UTC second.
    let t_ms = (unix_us / 1000 + 4_000).div_ceil(1000) * 1000;
    let tod_s = t_ms / 1000 % 86_400;
    let hms = [
        (tod_s / 3600) as f32,
        (tod_s / 60 % 60) as f32,
        (tod_s % 60) as f32,
    ];
    let a = f.to_geo([20.0, 0.0, 0.0]);
    let items = vec![
        wp(0, 0.0, 0.0, 0.0),
        item_int(
            1,
            MavCmd::MAV_CMD_NAV_DELAY,
            MavFrame::MAV_FRAME_MISSION,
            [-1.0, hms[0], hms[1], hms[2]],
            0,
            0,
            0.0,
        ),
        wp(2, a.lat_deg, a.lon_deg, 10.0),
    ];
    assert_eq!(
        upload(&mut g, &items).await,
        Some(MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    assert_eq!(
        g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let reached = g
        .expect(Duration::from_secs(5), |m| match m {
            MavMessage::MISSION_ITEM_REACHED(r) => Some(r.seq),
            _ => None,
        })
        .await;
    assert_eq!(reached, Some(1));
    fleet.wait_until(fleet.sim_time_s() + 0.5).await;
    // On the truth: item 1 held (in place) until the vehicle's UTC reached
    // T, i.e. boot time boot_ms + (T - its UTC then), and item 2 from there.
    let t_boot_s = (boot_ms as f64 + (t_ms as f64 - unix_us as f64 / 1000.0)) / 1000.0;
    let h = fleet.truth_history();
    let moved_on = h.iter().find(|r| r.mission_seq == 2).unwrap().time_s;
    assert!(
        (moved_on - t_boot_s).abs() <= 0.03,
        "item 2 began at {moved_on} s, T is at {t_boot_s} s"
    );
    assert!(
        h.iter()
            .filter(|r| r.mission_seq == 1)
            .all(|r| r.pos_enu_m[0].abs() < 0.1 && r.time_s < t_boot_s + 0.03),
        "held in place until T"
    );
    fleet.shutdown().await.unwrap();
}

/// Sends COMMAND_LONG with command 31337 (outside the dialect, so encoded by
/// hand; signed with `key` if given) and returns the COMMAND_ACK frame that
/// comes back, whole.
async fn unknown_command_ack_frame(g: &Gcs, key: Option<[u8; 32]>) -> Vec<u8> {
    use mavlink::MessageData;
    let mut payload = vec![0u8; 28];
    payload.extend_from_slice(&31_337u16.to_le_bytes());
    payload.extend_from_slice(&[1, 1]); // target system, component
    let iflags = u8::from(key.is_some()); // MAVLINK_IFLAG_SIGNED
    let mut frame = vec![0xFD, payload.len() as u8, iflags, 0, 0, 255, 190, 76, 0, 0];
    frame.extend_from_slice(&payload);
    let crc = mavlink::calculate_crc(&frame[1..], COMMAND_LONG_DATA::EXTRA_CRC);
    frame.extend_from_slice(&crc.to_le_bytes());
    if let Some(k) = key {
        let signer =
            mavlink::SigningData::from_config(mavlink::SigningConfig::new(k, 7, true, false));
        let mut bytes = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        bytes[..frame.len()].copy_from_slice(&frame);
        let mut raw = mavlink::MAVLinkV2MessageRaw::from_bytes_unparsed(bytes);
        signer.sign_message(&mut raw);
        frame = raw.raw_bytes().to_vec();
    }
    g.sock.send_to(&frame, g.to).await.unwrap();
    let deadline = tokio::time::Instant::now() + WAIT;
    let mut buf = [0u8; 2048];
    loop {
        let (n, _) = tokio::time::timeout_at(deadline, g.sock.recv_from(&mut buf))
            .await
            .expect("no ack")
            .unwrap();
        // Any frame, signed or not (read without a key, the signature is
        // not checked); the caller judges the signature.
        let Ok(raw) = mavlink::MavlinkReader::new(&buf[..n]).read_any_raw_message::<MavMessage>()
        else {
            continue;
        };
        if raw.message_id() == 77 {
            break buf[..n].to_vec();
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_number_outside_the_dialect_is_acked_unsupported() {
    let (fleet, g) = connect(fleet_cfg(1, 20.0)).await;
    let frame = unknown_command_ack_frame(&g, None).await;
    let raw = mavlink::MavlinkReader::new(&frame[..])
        .read_any_raw_message::<MavMessage>()
        .unwrap();
    let ack = raw.payload();
    assert_eq!(u16::from_le_bytes([ack[0], ack[1]]), 31_337);
    assert_eq!(ack[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
    fleet.shutdown().await.unwrap();
}

/// With `signing_key` every frame is signed, the hand-encoded UNSUPPORTED
/// ack too: a ground station that accepts only signed frames would
/// otherwise never see the refusal (issue 15).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_signing_the_unsupported_ack_is_signed_with_the_key() {
    let key = [0x5au8; 32];
    let mut cfg = fleet_cfg(1, 20.0);
    cfg.signing_key = Some(key);
    let (fleet, g) = connect(cfg).await;
    let frame = unknown_command_ack_frame(&g, Some(key)).await;
    assert_eq!(frame[2] & 0x01, 0x01, "not flagged signed: {frame:02x?}");
    let verify =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new(key, 0, true, false));
    let raw = mavlink::MavlinkReader::new(&frame[..])
        .read_any_raw_message_signed::<MavMessage>(Some(&verify))
        .expect("the ack verifies with the fleet's key");
    let ack = raw.payload();
    assert_eq!(u16::from_le_bytes([ack[0], ack[1]]), 31_337);
    assert_eq!(ack[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
    // With another key it does not verify.
    let other =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new([1; 32], 0, true, false));
    assert!(
        mavlink::MavlinkReader::new(&frame[..])
            .read_any_raw_message_signed::<MavMessage>(Some(&other))
            .is_err()
    );
    fleet.shutdown().await.unwrap();
}

/// A delayed packet is released at its due time, not at the next physics
/// step: with 200 ms steps and 10 ms latency each way a command's ACK comes
/// back in about 20 ms of simulation time, not 200-400 ms.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delayed_packets_arrive_at_their_due_time_not_at_the_next_step() {
    let mut cfg = fleet_cfg(1, 1.0);
    cfg.physics_hz = 5.0;
    cfg.faults.latency_s = 0.01;
    let (fleet, mut g) = connect(cfg).await;
    let mut rtts = Vec::new();
    for _ in 0..5 {
        let t = std::time::Instant::now();
        let r = g
            .command(
                MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
                [33.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .await;
        assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
        rtts.push(t.elapsed());
        // Land between steps at varying phases.
        tokio::time::sleep(Duration::from_millis(37)).await;
    }
    rtts.sort();
    let median = rtts[2];
    assert!(
        median < Duration::from_millis(120),
        "median round trip {median:?} ({rtts:?}): released only on physics steps?"
    );
    fleet.shutdown().await.unwrap();
}

/// On the ArduCopter defaults a vehicle heard over UDP sends only HEARTBEAT
/// until the ground station asks; SET_MESSAGE_INTERVAL starts the stream.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn by_default_streams_start_only_when_requested() {
    let mut cfg = FleetConfig::grid(1, 10.0);
    cfg.speedup = 10.0;
    let (fleet, mut g) = connect(cfg).await;
    g.heartbeat().await;
    let deadline = tokio::time::Instant::now() + Duration::from_millis(500);
    let mut seen = std::collections::BTreeSet::new();
    while let Some((_, m)) = g
        .recv(deadline.saturating_duration_since(tokio::time::Instant::now()))
        .await
    {
        seen.insert(mavlink::Message::message_id(&m));
    }
    assert_eq!(seen, [0].into(), "only HEARTBEAT unasked");
    let r = g
        .command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [33.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    let p = &positions(&g, 3, |_| true).await;
    assert_eq!(p.len(), 3);
    assert_eq!((p[0].lat, p[0].lon), (0, 0), "before the fix at 10 s");
    fleet.shutdown().await.unwrap();
}

/// `pack_datagrams`: the frames due at one instant share a datagram, each
/// whole and CRC-valid, read back to back as a MAVLink byte stream; the
/// default is one frame per datagram, as ArduPilot sends.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn packed_datagrams_hold_several_whole_frames() {
    for pack in [false, true] {
        let mut cfg = fleet_cfg(1, 5.0);
        cfg.pack_datagrams = pack;
        let (fleet, mut g) = connect(cfg).await;
        g.heartbeat().await;
        let mut buf = [0u8; 2048];
        let (mut most, mut frames) = (0usize, 0usize);
        let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
        while frames < 100 {
            let (n, _) = tokio::time::timeout_at(deadline, g.sock.recv_from(&mut buf))
                .await
                .expect("telemetry")
                .unwrap();
            let mut r = mavlink::MavlinkReader::new(&buf[..n]);
            let mut k = 0;
            while let Ok(raw) = r.read_any_raw_message::<MavMessage>() {
                <MavMessage as mavlink::Message>::parse(
                    raw.version(),
                    raw.message_id(),
                    raw.payload(),
                )
                .expect("a whole frame");
                k += 1;
            }
            assert!(k >= 1, "a datagram without a frame");
            assert!(n <= mavdock_sitl::fleet::MAX_PACKED_DATAGRAM_BYTES);
            most = most.max(k);
            frames += k;
        }
        fleet.shutdown().await.unwrap();
        if pack {
            assert!(most >= 4, "at most {most} frames in a packed datagram");
        } else {
            assert_eq!(most, 1, "unpacked: one frame per datagram");
        }
    }
}
