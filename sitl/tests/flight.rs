//! Flight behaviour from ground truth: waypoint following (cross-track, speed,
//! timing), landing, determinism for a seed, identical trajectories at 1x and
//! 20x, and link faults at run time.

mod common;

use std::time::Duration;

use common::*;
use mavdock_sitl::{
    Fleet, FleetConfig, GpsNoise, LinkFaults, LocalFrame, MissionItem, Mode, VehicleConfig,
    VehicleTruth, Wind,
};
use mavlink::dialects::ardupilotmega::*;

/// Home, 6 m/s, east 100 m, north 100 m, land there: an L at 20 m.
fn l_mission(cfg: &FleetConfig, start: [f64; 2]) -> Vec<MissionItem> {
    let f = LocalFrame::new(cfg.origin);
    let at = |e: f64, n: f64| f.to_geo([start[0] + e, start[1] + n, 0.0]);
    let (a, b) = (at(100.0, 0.0), at(100.0, 100.0));
    vec![
        MissionItem::waypoint(0.0, 0.0, 0.0),
        MissionItem::change_speed(6.0),
        MissionItem::waypoint(a.lat_deg, a.lon_deg, 20.0),
        MissionItem::waypoint(b.lat_deg, b.lon_deg, 20.0),
        MissionItem::land(0.0, 0.0),
    ]
}

fn hovering_with_mission(cfg: &mut FleetConfig, sysid: u8, start: [f64; 2]) {
    let mut v = VehicleConfig::at_enu(sysid, start[0], start[1]);
    v.start_alt_m = 20.0;
    v.mission = l_mission(cfg, start);
    v.start_mission = true;
    cfg.vehicles.push(v);
}

fn track(h: &[VehicleTruth], sysid: u8) -> Vec<VehicleTruth> {
    h.iter().filter(|t| t.sysid == sysid).cloned().collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn follows_waypoints_at_the_set_speed_and_lands_at_the_last_item() {
    let mut cfg = FleetConfig {
        speedup: 60.0,
        truth_hz: 50.0,
        ..FleetConfig::default().simplified()
    };
    hovering_with_mission(&mut cfg, 1, [0.0, 0.0]);
    let fleet = Fleet::start(cfg).await.unwrap();
    // ~35 s of cruise, ~27 s of landing from 20 m.
    let mut landed_at = None;
    for t in (10..=120).step_by(5) {
        fleet.wait_until(f64::from(t)).await;
        let now = &fleet.truth()[0];
        if now.landed && !now.armed {
            landed_at = Some(now.time_s);
            break;
        }
    }
    let h = track(&fleet.truth_history(), 1);
    fleet.shutdown().await.unwrap();
    let landed_at = landed_at.expect("landed and disarmed within 120 s");
    let last = h.last().unwrap();
    assert_eq!(last.mode, Mode::Auto);
    assert!(
        (last.pos_enu_m[0] - 100.0).abs() < 0.5 && (last.pos_enu_m[1] - 100.0).abs() < 0.5,
        "{last:?}"
    );
    assert_eq!(last.pos_enu_m[2], 0.0);

    // Leg 1 (along y = 0): cross-track and altitude while cruising.
    let leg1: Vec<_> = h
        .iter()
        .filter(|t| t.pos_enu_m[0] > 5.0 && t.pos_enu_m[0] < 95.0 && t.pos_enu_m[1] < 5.0)
        .collect();
    assert!(leg1.len() > 500, "{} samples", leg1.len());
    let xt1 = leg1
        .iter()
        .map(|t| t.pos_enu_m[1].abs())
        .fold(0.0, f64::max);
    assert!(xt1 < 0.05, "leg 1 cross-track {xt1} m");
    assert!(leg1.iter().all(|t| (t.pos_enu_m[2] - 20.0).abs() < 0.1));
    // Cruise speed: within 2 % of 6 m/s once accelerated.
    for t in leg1
        .iter()
        .filter(|t| t.pos_enu_m[0] > 20.0 && t.pos_enu_m[0] < 85.0)
    {
        let s = t.vel_enu_mps[0].hypot(t.vel_enu_mps[1]);
        assert!((s - 6.0).abs() < 0.12, "speed {s} at {:?}", t.pos_enu_m);
    }
    // Timing: 90 m at 6 m/s from rest, plus the acceleration and velocity lag.
    let t90 = leg1.iter().find(|t| t.pos_enu_m[0] >= 90.0).unwrap().time_s;
    let ideal = 90.0 / 6.0;
    assert!(
        t90 > ideal && t90 - ideal < 1.5,
        "reached 90 m at {t90} s, ideal {ideal}"
    );

    // Leg 2 (along x = 100) after the corner: cross-track settles within 0.3 m.
    let leg2: Vec<_> = h
        .iter()
        .filter(|t| t.pos_enu_m[1] > 30.0 && t.pos_enu_m[1] < 99.0 && t.pos_enu_m[2] > 19.0)
        .collect();
    assert!(!leg2.is_empty());
    let xt2 = leg2
        .iter()
        .map(|t| (t.pos_enu_m[0] - 100.0).abs())
        .fold(0.0, f64::max);
    assert!(xt2 < 0.3, "leg 2 cross-track {xt2} m");
    // The corner is flown through: no stop at (100, 0).
    let corner_min_speed = h
        .iter()
        .filter(|t| (t.pos_enu_m[0] - 100.0).hypot(t.pos_enu_m[1]) < 3.0)
        .map(|t| t.vel_enu_mps[0].hypot(t.vel_enu_mps[1]))
        .fold(f64::INFINITY, f64::min);
    assert!(
        corner_min_speed > 2.0,
        "slowed to {corner_min_speed} at the corner"
    );
    // Landing: descends no faster than the limits; lands within a minute.
    assert!(h.iter().all(|t| t.vel_enu_mps[2] > -1.5 - 1e-6));
    assert!(landed_at < 80.0, "landed at {landed_at}");
    eprintln!(
        "cross-track leg1 {xt1:.4} m, leg2 {xt2:.4} m; 90 m at {t90:.2} s (ideal {ideal:.2}); corner {corner_min_speed:.2} m/s; landed at {landed_at:.1} s"
    );
}

fn windy(speedup: f64, seed: u64) -> FleetConfig {
    let mut cfg = FleetConfig {
        speedup,
        seed,
        truth_hz: 10.0,
        wind: Wind {
            speed_mps: 4.0,
            from_deg: 30.0,
            gust_mps: 1.5,
            gust_tau_s: 2.0,
        },
        gps_noise: GpsNoise {
            sigma_m: 0.5,
            tau_s: 3.0,
        },
        ..FleetConfig::default().simplified()
    };
    hovering_with_mission(&mut cfg, 1, [0.0, 0.0]);
    hovering_with_mission(&mut cfg, 2, [-40.0, 10.0]);
    cfg
}

async fn history_until(cfg: FleetConfig, t_s: f64) -> Vec<VehicleTruth> {
    let fleet = Fleet::start(cfg).await.unwrap();
    fleet.wait_until(t_s).await;
    let h = fleet.truth_history();
    fleet.shutdown().await.unwrap();
    h.into_iter().filter(|t| t.time_s <= t_s + 1e-9).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trajectories_are_identical_at_1x_and_20x_and_depend_on_the_seed() {
    // 3 s of simulated flight in wind, gusts and GPS noise.
    let (slow, fast, other) = tokio::join!(
        history_until(windy(1.0, 7), 3.0),
        history_until(windy(20.0, 7), 3.0),
        history_until(windy(20.0, 8), 3.0),
    );
    assert_eq!(slow.len(), 2 * 30, "10 Hz for 3 s, two vehicles");
    assert_eq!(slow, fast, "bit-identical at 1x and 20x");
    assert_ne!(slow, other, "another seed, another flight");
    // The wind really moved them off the straight line.
    assert!(
        slow.iter()
            .any(|t| t.pos_enu_m[1].abs() > 0.01 && t.sysid == 1)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn faults_are_injected_at_run_time() {
    let mut cfg = FleetConfig::grid(2, 10.0).simplified();
    cfg.speedup = 20.0;
    cfg.vehicles[1].silent_at_s = Some(1.0);
    let fleet = Fleet::start(cfg).await.unwrap();
    let (a, b) = (fleet.vehicles()[0].addr, fleet.vehicles()[1].addr);
    let mut g = Gcs::new(a).await;
    g.heartbeat().await;
    assert!(g.recv(Duration::from_secs(2)).await.is_some());

    // Total loss: nothing arrives.
    fleet
        .set_faults(
            1,
            LinkFaults {
                loss: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    while g.recv(Duration::from_millis(10)).await.is_some() {}
    assert!(g.recv(Duration::from_millis(300)).await.is_none());

    // Duplication: every frame twice.
    fleet
        .set_faults(
            1,
            LinkFaults {
                duplicate: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
    let mut seqs = Vec::new();
    while seqs.len() < 40 {
        let (h, _) = g.recv(Duration::from_secs(2)).await.unwrap();
        seqs.push(h.sequence);
    }
    let start = seqs.windows(2).position(|w| w[0] == w[1]).unwrap();
    let pairs: Vec<_> = seqs[start..].chunks_exact(2).collect();
    assert!(pairs.iter().all(|p| p[0] == p[1]), "{seqs:?}");

    // Latency 0.5 s each way: a command's ack takes >= 1 s of simulation time.
    fleet
        .set_faults(
            1,
            LinkFaults {
                latency_s: 0.5,
                ..Default::default()
            },
        )
        .unwrap();
    let t0 = fleet.sim_time_s();
    let r = g
        .command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [148., 0., 0., 0., 0., 0., 0.],
        )
        .await;
    let dt = fleet.sim_time_s() - t0;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(dt >= 1.0 - 1e-9, "round trip {dt} s sim");
    fleet.set_faults(1, LinkFaults::default()).unwrap();

    // Vehicle 2 goes silent at 1 s by configuration; vehicle 1 on command.
    fleet.wait_until(1.2).await;
    let mut g2 = Gcs::new(b).await;
    g2.heartbeat().await;
    assert!(
        g2.recv(Duration::from_millis(300)).await.is_none(),
        "sysid 2 silent"
    );
    fleet.set_silent(1, true).unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    while g.recv(Duration::from_millis(10)).await.is_some() {}
    assert!(
        g.recv(Duration::from_millis(300)).await.is_none(),
        "sysid 1 silenced"
    );
    fleet.set_silent(1, false).unwrap();
    assert!(
        g.recv(Duration::from_secs(1)).await.is_some(),
        "sysid 1 back"
    );
    assert!(matches!(
        fleet.set_faults(9, LinkFaults::default()),
        Err(mavdock_sitl::FleetError::UnknownSysid(9))
    ));
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn system_time_is_simulation_time_from_the_wall_clock_at_start() {
    let mut cfg = FleetConfig::grid(1, 10.0).simplified();
    cfg.speedup = 20.0;
    let wall0 = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    let fleet = Fleet::start(cfg).await.unwrap();
    let mut g = Gcs::new(fleet.vehicles()[0].addr).await;
    g.heartbeat().await;
    fleet.wait_until(2.0).await;
    let t = g
        .expect(Duration::from_secs(2), |m| match m {
            MavMessage::SYSTEM_TIME(t) if t.time_boot_ms >= 2000 => Some(t.clone()),
            _ => None,
        })
        .await
        .unwrap();
    let unix_from_start = t.time_unix_usec - wall0;
    // Unix time advances with simulation time (20x), not wall time.
    let boot_us = u64::from(t.time_boot_ms) * 1000;
    assert!(
        unix_from_start.abs_diff(boot_us) < 200_000,
        "unix {unix_from_start} us vs boot {boot_us} us"
    );
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn straight_legs_keep_cross_track_and_timing_bounds_at_several_speeds() {
    // Three vehicles, 200 m diagonal legs at 3, 6 and 10 m/s, stopping at the end.
    let speeds = [3.0f32, 6.0, 10.0];
    let mut cfg = FleetConfig {
        speedup: 60.0,
        truth_hz: 50.0,
        ..FleetConfig::default().simplified()
    };
    let f = LocalFrame::new(cfg.origin);
    for (k, s) in speeds.iter().enumerate() {
        let start = [0.0, k as f64 * 50.0];
        let mut v = VehicleConfig::at_enu(k as u8 + 1, start[0], start[1]);
        v.start_alt_m = 15.0;
        let end = f.to_geo([start[0] + 160.0, start[1] + 120.0, 0.0]);
        v.mission = vec![
            MissionItem::waypoint(0.0, 0.0, 0.0),
            MissionItem::change_speed(*s),
            MissionItem::waypoint(end.lat_deg, end.lon_deg, 15.0),
        ];
        v.start_mission = true;
        cfg.vehicles.push(v);
    }
    let fleet = Fleet::start(cfg).await.unwrap();
    fleet.wait_until(200.0 / 3.0 + 10.0).await;
    let h = fleet.truth_history();
    fleet.shutdown().await.unwrap();
    for (k, s) in speeds.iter().enumerate() {
        let s = f64::from(*s);
        let tr = track(&h, k as u8 + 1);
        let o = [0.0, k as f64 * 50.0];
        let u = [0.8, 0.6]; // unit vector of the leg
        let along =
            |t: &VehicleTruth| (t.pos_enu_m[0] - o[0]) * u[0] + (t.pos_enu_m[1] - o[1]) * u[1];
        let cross = |t: &VehicleTruth| {
            ((t.pos_enu_m[0] - o[0]) * u[1] - (t.pos_enu_m[1] - o[1]) * u[0]).abs()
        };
        let xt = tr.iter().map(cross).fold(0.0, f64::max);
        assert!(xt < 0.05, "{s} m/s: cross-track {xt} m");
        // Timing against the ideal constant-speed flight: the lag is the
        // acceleration time s/(2a) plus the velocity time constant (0.3 s).
        let t150 = tr.iter().find(|t| along(t) >= 150.0).unwrap().time_s;
        let lag = t150 - 150.0 / s;
        let bound = s / (2.0 * 4.0) + 0.3 + 0.1;
        assert!(
            lag > 0.0 && lag < bound,
            "{s} m/s: {lag:.3} s behind, bound {bound:.3}"
        );
        // It stops at the end within 0.3 m and does not overshoot by more than 0.3 m.
        let last = tr.last().unwrap();
        assert!(
            (along(last) - 200.0).abs() < 0.3,
            "{s} m/s: stopped at {}",
            along(last)
        );
        let max_along = tr.iter().map(along).fold(0.0, f64::max);
        assert!(max_along < 200.3, "{s} m/s: overshoot to {max_along}");
        eprintln!(
            "{s} m/s: cross-track {xt:.4} m, lag {lag:.3} s (bound {bound:.3}), overshoot {:.3} m",
            max_along - 200.0
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn guided_follows_position_and_velocity_setpoints_then_rtl_lands_home() {
    let mut cfg = FleetConfig::grid(1, 10.0).simplified();
    cfg.speedup = 40.0;
    cfg.gps_fix_s = 0.5;
    let fleet = Fleet::start(cfg).await.unwrap();
    fleet.wait_until(0.6).await;
    let mut g = Gcs::new(fleet.vehicles()[0].addr).await;
    use MavCmd::*;
    assert_eq!(
        g.command(MAV_CMD_DO_SET_MODE, [1., 4., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        g.command(MAV_CMD_COMPONENT_ARM_DISARM, [1., 0., 0., 0., 0., 0., 0.])
            .await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        g.command(MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 12.])
            .await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let t0 = fleet.sim_time_s();
    fleet.wait_until(t0 + 8.0).await;
    let up = fleet.truth()[0].pos_enu_m[2];
    assert!((up - 12.0).abs() < 0.5, "took off to {up}");
    // Position setpoint, local NED: 20 m north, 10 m east, 15 m up of home.
    let ignore_vel_acc_yaw = PositionTargetTypemask::from_bits_truncate(0b1111_1111_1000);
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 20.0,
            y: 10.0,
            z: -15.0,
            type_mask: ignore_vel_acc_yaw,
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        },
    ))
    .await;
    let t1 = fleet.sim_time_s();
    fleet.wait_until(t1 + 15.0).await;
    let p = fleet.truth()[0].pos_enu_m;
    assert!(
        (p[0] - 10.0).abs() < 0.3 && (p[1] - 20.0).abs() < 0.3 && (p[2] - 15.0).abs() < 0.3,
        "{p:?}"
    );
    // Velocity setpoint: 2 m/s east for its 3 s lifetime, then it holds.
    let ignore_pos_acc_yaw = PositionTargetTypemask::from_bits_truncate(0b1111_1100_0111);
    g.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vy: 2.0,
            type_mask: ignore_pos_acc_yaw,
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        },
    ))
    .await;
    let t2 = fleet.sim_time_s();
    fleet.wait_until(t2 + 6.0).await;
    let q = fleet.truth()[0].pos_enu_m;
    let moved = q[0] - p[0];
    assert!(moved > 4.0 && moved < 7.0, "moved {moved} m east");
    // RTL: back home and down, disarmed.
    assert_eq!(
        g.command(MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let mut done = false;
    for _ in 0..30 {
        let t = fleet.sim_time_s();
        fleet.wait_until(t + 5.0).await;
        let now = &fleet.truth()[0];
        if now.landed && !now.armed {
            assert!(now.pos_enu_m[0].hypot(now.pos_enu_m[1]) < 0.5, "{now:?}");
            done = true;
            break;
        }
    }
    assert!(done, "RTL landed and disarmed");
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crosswind_and_gusts_keep_cross_track_under_half_a_metre() {
    // 6 m/s east along y = 0 with a 5 m/s wind from the north and 1 m/s gusts.
    let mut cfg = FleetConfig {
        speedup: 60.0,
        truth_hz: 50.0,
        seed: 11,
        wind: Wind {
            speed_mps: 5.0,
            from_deg: 0.0,
            gust_mps: 1.0,
            gust_tau_s: 2.0,
        },
        ..FleetConfig::default().simplified()
    };
    let f = LocalFrame::new(cfg.origin);
    let mut v = VehicleConfig::at_enu(1, 0.0, 0.0);
    v.start_alt_m = 15.0;
    let end = f.to_geo([200.0, 0.0, 0.0]);
    v.mission = vec![
        MissionItem::waypoint(0.0, 0.0, 0.0),
        MissionItem::change_speed(6.0),
        MissionItem::waypoint(end.lat_deg, end.lon_deg, 15.0),
    ];
    v.start_mission = true;
    cfg.vehicles.push(v);
    let fleet = Fleet::start(cfg).await.unwrap();
    fleet.wait_until(45.0).await;
    let h = fleet.truth_history();
    fleet.shutdown().await.unwrap();
    let cruise: Vec<_> = h
        .iter()
        .filter(|t| t.pos_enu_m[0] > 10.0 && t.pos_enu_m[0] < 190.0)
        .collect();
    let xt = cruise
        .iter()
        .map(|t| t.pos_enu_m[1].abs())
        .fold(0.0, f64::max);
    eprintln!("crosswind cross-track {xt:.3} m");
    assert!(xt < 0.5, "cross-track {xt} m in wind");
    let last = h.last().unwrap();
    assert!(
        (last.pos_enu_m[0] - 200.0).hypot(last.pos_enu_m[1]) < 0.5,
        "{last:?}"
    );
}
