//! Calibration against the real ArduCopter 4.8 SITL: the recordings in
//! tests/data/ardupilot/ (see its README) are replayed into the SITL's
//! vehicle (same start, same ground-station frames at the same vehicle
//! times) and the SITL's trajectory is compared with the recorded one.
//!
//!     cargo test -p mavdock-sitl --test calibration -- --nocapture
//!
//! prints the figures (CALIB_TRACE=1 also prints the GUIDED flights' error
//! traces, recorded and SITL, against the setpoint in force).

mod replay;

use mavdock_sitl::fleet::build_vehicles;
use mavdock_sitl::{FleetConfig, Geo, LocalFrame, Mode, VehicleConfig};
use mavlink::dialects::ardupilotmega::MavMessage;
use replay::*;

/// Physics step of the replay: the fleet's default (50 Hz).
const DT_S: f64 = 0.02;

struct Fit {
    rms_m: f64,
    max_m: f64,
    /// The recorded vehicle's own tracking error against its setpoints (RMS, max).
    rec_track: (f64, f64),
    /// The SITL's tracking error against the same setpoints (RMS, max).
    sitl_track: (f64, f64),
}

fn rms_max(e: &[f64]) -> (f64, f64) {
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt();
    (rms, e.iter().copied().fold(0.0, f64::max))
}

fn hdist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Replays a GUIDED setpoint flight of sysid 1.
fn guided(file: &str) -> Fit {
    guided_in(file, mavdock_sitl::Wind::default())
}

/// Replays a GUIDED setpoint flight of sysid 1 in `wind`.
fn guided_in(file: &str, wind: mavdock_sitl::Wind) -> Fit {
    let recs = read_tlog(&data_dir().join(file));
    let off = boot_offset_ms(&recs, 1);
    let lpn = local_positions(&recs, 1);
    let up = uplink(&recs, 1, off);
    let home = recs
        .iter()
        .find_map(|r| match &r.msg {
            MavMessage::HOME_POSITION(h) if r.header.system_id == 1 => Some(h.clone()),
            _ => None,
        })
        .expect("a HOME_POSITION");
    // The EKF origin: home less home's offset from it.
    let home_geo = Geo {
        lat_deg: f64::from(home.latitude) * 1e-7,
        lon_deg: f64::from(home.longitude) * 1e-7,
        alt_m: f64::from(home.altitude) * 1e-3,
    };
    let frame = LocalFrame::new(home_geo);
    let origin_enu = [-f64::from(home.y), -f64::from(home.x), f64::from(home.z)];
    let (t0, p0) = lpn[0];
    let mut cfg = FleetConfig {
        origin: frame.origin(),
        fast_boot: true,
        gps_fix_s: 0.0,
        wind,
        seed: 3,
        ..FleetConfig::default()
    };
    let mut vc = VehicleConfig::at_enu(1, origin_enu[0] + p0[1], origin_enu[1] + p0[0]);
    vc.start_alt_m = origin_enu[2] - p0[2];
    cfg.vehicles.push(vc);
    let mut v = build_vehicles(&cfg).remove(0);
    v.set_ekf_origin_enu(origin_enu);
    v.set_initial_mode(Mode::Guided);

    // Setpoints (vehicle ms, NED position) for the tracking errors.
    let sp: Vec<(f64, [f64; 3])> = up
        .iter()
        .filter_map(|(t, _, m)| match m {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
                Some((*t, [f64::from(s.x), f64::from(s.y), f64::from(s.z)]))
            }
            _ => None,
        })
        .collect();
    let (first, last) = (sp[0].0, sp[sp.len() - 1].0);
    let mut sitl = Vec::new();
    drive(&mut v, &up, t0, last + 3000.0, DT_S, |t, v| {
        let p = v.truth(0).pos_enu_m;
        sitl.push((
            t,
            [
                p[1] - origin_enu[1],
                p[0] - origin_enu[0],
                -(p[2] - origin_enu[2]),
            ],
        ));
    });
    let mut diff = Vec::new();
    let (mut rec_tr, mut sitl_tr) = (Vec::new(), Vec::new());
    for &(t, rec) in lpn
        .iter()
        .filter(|(t, _)| *t >= first && *t <= last + 3000.0)
    {
        let Some(s) = interp(&sitl, t) else { continue };
        diff.push(hdist(rec, s));
        if std::env::var_os("CALIB_TRACE").is_some() {
            let i = sp.partition_point(|(ts, _)| *ts <= t);
            let q = if i > 0 { sp[i - 1].1 } else { [0.0; 3] };
            println!(
                "{:7.2} rec-sp ({:6.2},{:6.2}) sitl-sp ({:6.2},{:6.2}) d {:.2}",
                (t - first) / 1000.0,
                rec[0] - q[0],
                rec[1] - q[1],
                s[0] - q[0],
                s[1] - q[1],
                hdist(rec, s)
            );
        }
        // The setpoint in force at t (the last one sent before it).
        let i = sp.partition_point(|(ts, _)| *ts <= t);
        if i > 0 && t <= last {
            rec_tr.push(hdist(rec, sp[i - 1].1));
            sitl_tr.push(hdist(s, sp[i - 1].1));
        }
    }
    let (rms_m, max_m) = rms_max(&diff);
    Fit {
        rms_m,
        max_m,
        rec_track: rms_max(&rec_tr),
        sitl_track: rms_max(&sitl_tr),
    }
}

fn check_guided(file: &str) {
    let f = guided(file);
    println!(
        "{file}: SITL vs recording RMS {:.2} m, max {:.2} m; distance to the setpoint in force: \
         recorded RMS {:.2} / max {:.2} m, SITL RMS {:.2} / max {:.2} m",
        f.rms_m, f.max_m, f.rec_track.0, f.rec_track.1, f.sitl_track.0, f.sitl_track.1
    );
    assert!(
        f.rms_m <= 0.5 && f.max_m <= 1.0,
        "{file}: the SITL is off the recorded trajectory by RMS {:.2} m, max {:.2} m \
         (bounds 0.5 / 1.0 m)",
        f.rms_m,
        f.max_m
    );
}

#[test]
fn guided_position_velocity_acceleration_at_3_75_mps_flies_as_recorded() {
    check_guided("guided_pva_3.7mps.tlog");
}

#[test]
fn guided_position_velocity_acceleration_at_7_5_mps_flies_as_recorded() {
    check_guided("guided_pva_7.5mps.tlog");
}

#[test]
fn guided_position_only_at_7_5_mps_lags_as_recorded() {
    check_guided("guided_pos_only_7.5mps.tlog");
}

/// The planned spline of one vehicle from the run's report, ENU metres
/// from the terminal at plan time `t_s` (seconds from the shared start).
struct Spline {
    pieces: Vec<[f64; 10]>,
    cell_m: f64,
    step_s: f64,
}

impl Spline {
    fn at(&self, t_s: f64) -> [f64; 2] {
        let t = t_s / self.step_s;
        let p = self
            .pieces
            .iter()
            .find(|p| t <= p[1])
            .unwrap_or(self.pieces.last().unwrap());
        let [t0, t1, p0x, p0y, v0x, v0y, p1x, p1y, v1x, v1y] = *p;
        let h = t1 - t0;
        let s = ((t - t0) / h).clamp(0.0, 1.0);
        let (h00, h10, h01, h11) = (
            2.0 * s.powi(3) - 3.0 * s * s + 1.0,
            s.powi(3) - 2.0 * s * s + s,
            -2.0 * s.powi(3) + 3.0 * s * s,
            s.powi(3) - s * s,
        );
        [
            (h00 * p0x + h10 * h * v0x + h01 * p1x + h11 * h * v1x) * self.cell_m,
            (h00 * p0y + h10 * h * v0y + h01 * p1y + h11 * h * v1y) * self.cell_m,
        ]
    }
}

/// Seconds after the shared start at which the lags are compared. The
/// recording ends 2.6-3.0 s after the start (the vehicles were held there),
/// so 4 s and 6 s cannot be compared; these are the latest common times.
const LAG_TIMES_S: [f64; 3] = [1.5, 2.0, 2.5];

/// Recorded and SITL lag behind the spline at [`LAG_TIMES_S`] after the start.
fn mission_lags(sysid: u8) -> [(f64, f64); 3] {
    let dir = data_dir();
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("mission_run_4copters.report.json")).unwrap(),
    )
    .unwrap();
    let c = &report["config"];
    let terminal = Geo {
        lat_deg: c["terminal"][0].as_f64().unwrap(),
        lon_deg: c["terminal"][1].as_f64().unwrap(),
        alt_m: c["terminal"][2].as_f64().unwrap(),
    };
    let plan = report["plan"]["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["sysid"] == sysid)
        .unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let spline = Spline {
        pieces: plan["pieces"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                [
                    f(&p["t0"]),
                    f(&p["t1"]),
                    f(&p["p0"][0]),
                    f(&p["p0"][1]),
                    f(&p["v0"][0]),
                    f(&p["v0"][1]),
                    f(&p["p1"][0]),
                    f(&p["p1"][1]),
                    f(&p["v1"][0]),
                    f(&p["v1"][1]),
                ]
            })
            .collect(),
        cell_m: f(&c["cell_m"]),
        step_s: f(&c["step_s"]),
    };
    let start_ms = report["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["sysid"] == sysid)
        .map(|v| f(&v["mission_start_time_boot_ms"]))
        .unwrap();

    let recs = read_tlog(&dir.join("mission_run_4copters.tlog"));
    let off = boot_offset_ms(&recs, sysid);
    let up = uplink(&recs, sysid, off);
    let lpn = local_positions(&recs, sysid);
    let mine = |r: &&Record| r.header.system_id == u32::from(sysid);
    let origin = recs
        .iter()
        .filter(mine)
        .find_map(|r| match &r.msg {
            MavMessage::GPS_GLOBAL_ORIGIN(o) => Some(Geo {
                lat_deg: f64::from(o.latitude) * 1e-7,
                lon_deg: f64::from(o.longitude) * 1e-7,
                alt_m: terminal.alt_m,
            }),
            _ => None,
        })
        .expect("GPS_GLOBAL_ORIGIN");
    let utc_at_boot_us = recs
        .iter()
        .filter(mine)
        .find_map(|r| match &r.msg {
            MavMessage::SYSTEM_TIME(s) => Some(s.time_unix_usec - u64::from(s.time_boot_ms) * 1000),
            _ => None,
        })
        .expect("SYSTEM_TIME");
    let frame = LocalFrame::new(terminal);
    let o = frame.to_enu(origin);
    let mut cfg = FleetConfig {
        origin: terminal,
        fast_boot: true,
        gps_fix_s: 0.0,
        ..FleetConfig::default()
    };
    cfg.vehicles.push(VehicleConfig::at_enu(sysid, o[0], o[1]));
    let mut v = build_vehicles(&cfg).remove(0);
    let t0 = lpn[0].0;
    v.set_utc_epoch_us(utc_at_boot_us + (t0 * 1000.0) as u64);
    let mut sitl = Vec::new();
    drive(&mut v, &up, t0, start_ms + 3000.0, DT_S, |t, v| {
        sitl.push((t, v.truth(0).pos_enu_m));
    });
    let rec: Vec<(f64, [f64; 3])> = lpn
        .iter()
        .map(|(t, p)| (*t, [o[0] + p[1], o[1] + p[0], -p[2]]))
        .collect();
    LAG_TIMES_S.map(|dt| {
        let t = start_ms + dt * 1000.0;
        let s = spline.at(dt);
        let lag = |p: [f64; 3]| ((p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2)).sqrt();
        (
            lag(interp(&rec, t).expect("recorded position")),
            lag(interp(&sitl, t).expect("SITL position")),
        )
    })
}

#[test]
fn the_mission_flight_lags_its_spline_as_recorded() {
    let mut worst: f64 = 0.0;
    for sysid in 1..=4u8 {
        let lags = mission_lags(sysid);
        let line: Vec<String> = LAG_TIMES_S
            .iter()
            .zip(lags)
            .map(|(t, (r, s))| format!("t+{t} s recorded {r:.2} m SITL {s:.2} m"))
            .collect();
        println!("mission sysid {sysid}: {}", line.join("; "));
        for (r, s) in lags {
            worst = worst.max((s - r).abs() / r);
        }
    }
    println!(
        "mission: worst relative lag difference {:.0} %",
        worst * 100.0
    );
    assert!(
        worst <= 0.30,
        "the SITL's lag differs from the recorded one by up to {:.0} % (bound 30 %)",
        worst * 100.0
    );
}

/// Not recorded, but measured the same way on the reference binary (data
/// README): in SIM_WIND_SPD 4 m/s from 240° with SIM_WIND_TURB 1.2 the
/// 3.75 m/s path tracks to 0.41 m max (0.23 m RMS), the 7.5 m/s one to
/// 1.7 m max. The SITL in the same mean wind must track within 1.5 times
/// that. Turbulence is left out: the SITL's Gauss-Markov gusts are not
/// calibrated against SIM_WIND_TURB (1.2 m/s of them costs the 3.75 m/s
/// path 1.1 m max, the reference's turbulence far less).
#[test]
fn guided_in_a_mean_wind_tracks_about_as_the_reference_does() {
    let wind = mavdock_sitl::Wind {
        speed_mps: 4.0,
        from_deg: 240.0,
        ..mavdock_sitl::Wind::default()
    };
    for (file, ref_rms, ref_max) in [
        ("guided_pva_3.7mps.tlog", Some(0.23), 0.41),
        ("guided_pva_7.5mps.tlog", None, 1.7),
    ] {
        let f = guided_in(file, wind);
        println!(
            "{file} in 4 m/s wind: SITL distance to the setpoint RMS {:.2} / max {:.2} m \
             (reference RMS {ref_rms:?} / max {ref_max} m)",
            f.sitl_track.0, f.sitl_track.1
        );
        assert!(
            f.sitl_track.1 <= 1.5 * ref_max,
            "{file}: max {:.2}",
            f.sitl_track.1
        );
        if let Some(r) = ref_rms {
            assert!(
                f.sitl_track.0 <= 1.5 * r,
                "{file}: RMS {:.2}",
                f.sitl_track.0
            );
        }
    }
}
