//! Unit tests of replay: recordings, clocks, audits, the start fleet.

use std::collections::BTreeSet;

use super::*;
use crate::geo::Geo;
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::Vehicle;
use crate::hierarchy::flight::P0Violation;
use crate::link::Msg;
use crate::link::tlog::TlogWriter;
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkVersion};

const ORIGIN: Geo = Geo {
    lat_deg: 47.3977,
    lon_deg: 8.5456,
    alt_m: 488.0,
};

fn hdr(sys: u8) -> MavHeader {
    MavHeader {
        system_id: u32::from(sys),
        component_id: 1,
        sequence: 0,
    }
}

fn hb(mavtype: MavType) -> Msg {
    Msg::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 4,
        mavtype,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// GLOBAL_POSITION_INT at ENU (east, north) metres, velocity m/s.
fn gpi(frame: &LocalFrame, boot_ms: u32, enu: [f64; 2], vel: [f64; 2]) -> Msg {
    let g = frame.to_geo(crate::geo::Enu {
        east_m: enu[0],
        north_m: enu[1],
        up_m: 0.0,
    });
    Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: boot_ms,
        lat: (g.lat_deg * 1e7).round() as i32,
        lon: (g.lon_deg * 1e7).round() as i32,
        alt: 500_000,
        relative_alt: 10_000,
        vx: (vel[1] * 100.0) as i16,
        vy: (vel[0] * 100.0) as i16,
        vz: 0,
        hdg: 0,
    })
}

const T0_US: u64 = 1_700_000_000_000_000;

/// Vehicle 1 boots at log time -10 s and runs at real time; vehicle 2
/// boots at log time +1 s and its clock runs twice as fast as the log's.
/// Both fly east at 2 m/s (log time) from x = 0 and x = 100. A ground
/// station (255, and a GCS-type 200) and an antenna tracker (201) also
/// send positions; vehicle 1's first samples have no fix.
fn synthetic() -> (Vec<u8>, LocalFrame) {
    let frame = LocalFrame::new(ORIGIN).unwrap();
    let mut w = TlogWriter::new(Vec::new());
    let mut put = |t_s: f64, sys: u8, m: &Msg| {
        w.write_message(T0_US + (t_s * 1e6) as u64, hdr(sys), MavlinkVersion::V2, m)
            .unwrap();
    };
    put(0.0, 255, &hb(MavType::MAV_TYPE_GCS));
    put(0.0, 200, &hb(MavType::MAV_TYPE_GCS));
    put(0.0, 201, &hb(MavType::MAV_TYPE_ANTENNA_TRACKER));
    put(0.01, 1, &hb(MavType::MAV_TYPE_QUADROTOR));
    put(0.02, 2, &hb(MavType::MAV_TYPE_QUADROTOR));
    for k in 0..=40 {
        let t = 0.5 * f64::from(k) / 2.0; // every 0.25 s of log time
        let x = 2.0 * t;
        let m1 = if k < 4 {
            Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: ((t + 10.0) * 1000.0) as u32,
                ..GLOBAL_POSITION_INT_DATA::default()
            })
        } else {
            gpi(
                &frame,
                ((t + 10.0) * 1000.0).round() as u32,
                [x, 0.0],
                [2.0, 0.0],
            )
        };
        put(t + 0.003, 1, &m1);
        if t >= 1.0 {
            let boot = ((t - 1.0) * 2000.0).round() as u32;
            put(
                t + 0.004,
                2,
                &gpi(&frame, boot, [100.0 + x, 5.0], [2.0, 0.0]),
            );
        }
        put(t + 0.005, 200, &gpi(&frame, 0, [1.0, 1.0], [0.0, 0.0]));
        put(t + 0.006, 255, &gpi(&frame, 0, [1.0, 1.0], [0.0, 0.0]));
        put(t + 0.007, 201, &gpi(&frame, 0, [2.0, 1.0], [0.0, 0.0]));
    }
    (w.into_inner().unwrap(), frame)
}

#[test]
fn a_recording_keeps_vehicles_only_and_fixes_only() {
    let (bytes, frame) = synthetic();
    let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
    let ids: Vec<u8> = rec.vehicles.iter().map(|v| v.sysid).collect();
    assert_eq!(ids, vec![1, 2]);
    assert_eq!(rec.not_vehicles, BTreeSet::from([200, 201, 255]));
    assert_eq!(rec.unfixed, 4);
    assert_eq!(rec.vehicles[0].samples.len(), 37);
    assert!(rec.skipped.is_empty());
}

#[test]
fn clocks_map_onto_the_log_and_the_state_is_interpolated_at_one_moment() {
    let (bytes, frame) = synthetic();
    let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
    let (v1, v2) = (&rec.vehicles[0], &rec.vehicles[1]);
    // Vehicle clock -> log: 1 s boot = 1 s log for 1, 0.5 s for 2.
    assert!((v1.clock.rate - 1.0).abs() < 1e-3, "{:?}", v1.clock);
    assert!((v2.clock.rate - 0.5).abs() < 1e-3, "{:?}", v2.clock);
    // Receive times sit 3-4 ms after the vehicle's clock, steadily.
    assert!(v1.clock.rms_residual_s < 1e-3, "{:?}", v1.clock);
    assert!((v1.clock.to_log(10.0) - 0.003).abs() < 2e-3);
    assert!((v2.clock.to_log(0.0) - 1.004).abs() < 2e-3);
    // Vehicle 1's first fix is at 1 s, vehicle 2's at 1 s too.
    assert!((rec.all_positioned_s() - 1.0).abs() < 0.01);
    // Between samples: at log 3.1 s both are 6.2 m past their start.
    let st = rec.state_at(3.1 + 0.0035);
    assert_eq!(st.len(), 2);
    for (s, x0) in st.iter().zip([0.0, 100.0]) {
        assert!((s.enu_m[0] - (x0 + 6.2)).abs() < 0.05, "{s:?}");
        assert!((s.vel_enu_mps[0] - 2.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.age_s, 0.0);
    }
    assert!((st[1].boot_s - 4.2).abs() < 0.01, "{:?}", st[1]);
    // Before vehicle 2's first fix only vehicle 1 has a position (none
    // yet before 1 s); after the end the last sample holds, with its age.
    assert!(rec.state_at(0.5).is_empty());
    assert_eq!(rec.state_at(1.0 + 0.0035).len(), 1);
    let late = rec.state_at(12.0);
    assert!(late.iter().all(|s| s.age_s > 1.9), "{late:?}");
}

/// Vehicle 1 flies east at 2 m/s for 20 s of log time at real time,
/// and reboots (time_boot_ms back to 0.5 s) at log time 10 s after
/// 30 s of uptime: the samples after the reboot are kept, the earlier
/// ones carried onto the new boot's clock, one line fits the whole
/// log, and the state at any moment is where the vehicle was.
#[test]
fn a_reboot_mid_log_keeps_every_sample_on_one_clock() {
    let frame = LocalFrame::new(ORIGIN).unwrap();
    let mut w = TlogWriter::new(Vec::new());
    let mut put = |t_s: f64, m: &Msg| {
        w.write_message(T0_US + (t_s * 1e6) as u64, hdr(1), MavlinkVersion::V2, m)
            .unwrap();
    };
    put(0.0, &hb(MavType::MAV_TYPE_QUADROTOR));
    for k in 0..80 {
        let t = 0.25 * f64::from(k);
        let boot_s = if t < 10.0 { 30.0 + t } else { 0.5 + (t - 10.0) };
        put(
            t + 0.003,
            &gpi(
                &frame,
                (boot_s * 1000.0).round() as u32,
                [2.0 * t, 0.0],
                [2.0, 0.0],
            ),
        );
    }
    let bytes = w.into_inner().unwrap();
    let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
    let v = &rec.vehicles[0];
    assert_eq!((v.reboots, v.samples.len(), v.dropped), (1, 80, 0));
    assert!(v.samples.windows(2).all(|p| p[0].boot_s < p[1].boot_s));
    assert!((v.clock.rate - 1.0).abs() < 1e-3, "{:?}", v.clock);
    assert!(v.clock.rms_residual_s < 1e-3, "{:?}", v.clock);
    // The last boot's clock: log 10 s is its 0.5 s.
    assert!(
        (v.clock.to_vehicle(10.003) - 0.5).abs() < 2e-3,
        "{:?}",
        v.clock
    );
    for t in [2.0, 9.9, 10.1, 15.0] {
        let st = rec.state_at(t + 0.003);
        assert!((st[0].enu_m[0] - 2.0 * t).abs() < 0.05, "at {t}: {st:?}");
    }
}

/// Three vehicles end in the terminal cell: 1 landed and disarmed, 2
/// still armed on the ground, 3 disarmed 10 m up (its last position).
#[test]
fn docking_from_the_grid_alone_needs_landed_and_disarmed() {
    let frame = LocalFrame::new(ORIGIN).unwrap();
    let mut w = TlogWriter::new(Vec::new());
    let mut put = |t_s: f64, sys: u8, m: &Msg| {
        w.write_message(T0_US + (t_s * 1e6) as u64, hdr(sys), MavlinkVersion::V2, m)
            .unwrap();
    };
    let armed = |on: bool| {
        let Msg::HEARTBEAT(mut h) = hb(MavType::MAV_TYPE_QUADROTOR) else {
            unreachable!()
        };
        if on {
            h.base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        Msg::HEARTBEAT(h)
    };
    for (sys, end_armed, end_alt_mm) in [(1, false, 50), (2, true, 0), (3, false, 10_000)] {
        put(0.0, sys, &armed(true));
        for k in 0..10u32 {
            let Msg::GLOBAL_POSITION_INT(mut p) = gpi(&frame, 1000 * k, [1.0, 1.0], [0.0, 0.0])
            else {
                unreachable!()
            };
            p.relative_alt = if k == 9 { end_alt_mm } else { 10_000 };
            put(f64::from(k), sys, &Msg::GLOBAL_POSITION_INT(p));
        }
        put(9.5, sys, &armed(end_armed));
    }
    let bytes = w.into_inner().unwrap();
    let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
    let bad = not_landed(&rec);
    let ids: Vec<u8> = bad.iter().map(|b| b.0).collect();
    assert_eq!(ids, [2, 3], "{bad:?}");
    assert!(
        bad[0].1.contains("armed") && bad[1].1.contains("10.0 m"),
        "{bad:?}"
    );
}

#[test]
fn start_fleet_scales_velocity_and_keeps_docked_vehicles_apart() {
    let st = [
        VehicleState {
            sysid: 4,
            boot_s: 0.0,
            enu_m: [21.0, -3.0],
            vel_enu_mps: [-5.0, 1.0],
            age_s: 0.0,
        },
        VehicleState {
            sysid: 5,
            boot_s: 0.0,
            enu_m: [1.0, 2.0],
            vel_enu_mps: [0.0, 0.0],
            age_s: 0.0,
        },
    ];
    let safety = crate::config::Safety {
        epsilon_cells: 0.1,
        rho_cells: 0.2,
        max_range_m: 2000.0,
    };
    let f = start_fleet(&st, 10.0, 2.0, &safety).unwrap();
    // Beyond the operating radius: refused with the distance.
    let far = [VehicleState {
        enu_m: [42_000.0, 0.0],
        ..st[0]
    }];
    let e = start_fleet(&far, 10.0, 2.0, &safety)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("vehicle 4") && e.contains("42000 m") && e.contains("max_range_m = 2000"),
        "{e}"
    );
    assert_eq!(f.docked, vec![5]);
    assert_eq!(
        f.fleet,
        vec![Vehicle {
            sysid: 4,
            cell: crate::hierarchy::grid::Cell::new(2, 0)
        }]
    );
    let s = f.starts[&4];
    assert_eq!(s.pos_cells, [2.1, -0.3]);
    assert_eq!(s.vel_cells_per_step, [-1.0, 0.2]);
}

#[test]
fn a_close_pass_is_timed_on_the_common_clock() {
    // Two vehicles whose own clocks differ by 1000 s meet at one moment of
    // the log: the grid-alone audit names them and that moment.
    let frame = LocalFrame::new(ORIGIN).unwrap();
    let mut w = TlogWriter::new(Vec::new());
    let mut put = |t_s: f64, sys: u8, m: &Msg| {
        w.write_message(T0_US + (t_s * 1e6) as u64, hdr(sys), MavlinkVersion::V2, m)
            .unwrap();
    };
    put(0.0, 1, &hb(MavType::MAV_TYPE_QUADROTOR));
    put(0.0, 2, &hb(MavType::MAV_TYPE_QUADROTOR));
    for k in 0..=20 {
        let t = f64::from(k) * 0.2;
        // Vehicle 1 flies north up x = 30 m, vehicle 2 west along y = 20 m;
        // both pass (30, 20) at t = 2 s, then fly home.
        let boot = (t * 1000.0).round() as u32;
        put(t, 1, &gpi(&frame, boot, [30.0, 10.0 * t], [0.0, 10.0]));
        put(
            t,
            2,
            &gpi(
                &frame,
                boot + 1_000_000,
                [50.0 - 10.0 * t, 20.0],
                [-10.0, 0.0],
            ),
        );
    }
    let bytes = w.into_inner().unwrap();
    let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
    let g = AuditGrid {
        cell_m: 10.0,
        step_s: 2.0,
        rho_cells: 0.2,
    };
    let r = audit(&rec, None, g);
    let sep: Vec<_> = r
        .violations
        .iter()
        .filter(|v| matches!(v, P0Violation::Separation { .. }))
        .collect();
    assert_eq!(sep.len(), 1, "{:?}", r.violations);
    let text = describe(sep[0], &rec, None, g);
    assert!(text.contains("vehicles 1 and 2"), "{text}");
    assert!(text.contains("at 2.000 s since log start"), "{text}");
    assert!(text.contains("vehicle 2 clock 1002.000 s"), "{text}");
    assert!(text.contains("(0.000 m)"), "{text}");
}
