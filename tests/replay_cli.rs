//! `mavdock replay` without a flight: `--to` re-sends a tlog's frames byte
//! for byte, in order, with their timing scaled by `--rate`, to a UDP socket
//! on loopback, skipping (and saying so) a damaged region; corrupt,
//! unreadable and vehicle-less logs are bad input (exit 2), never a panic.

mod cli_common;

use std::net::UdpSocket;
use std::path::Path;
use std::time::{Duration, Instant};

use cli_common::{TempDir, mavdock, text};

use mavdock::link::Msg;
use mavdock::link::frame::encode_with_header;
use mavdock::link::tlog::TlogWriter;
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkVersion};

fn heartbeat(mavtype: MavType) -> Msg {
    Msg::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

fn position(i: u32) -> Msg {
    Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: 1000 + 20 * i,
        lat: 473_977_000 + i as i32 * 10,
        lon: 85_456_000,
        alt: 500_000,
        relative_alt: 10_000,
        vx: 50,
        vy: 0,
        vz: 0,
        hdg: 0,
    })
}

/// `n` frames 20 ms apart from three systems, MAVLink 1 and 2, with 7
/// garbage bytes after frame `garbage_after`; returns the frames.
fn small_log(path: &Path, n: u32, garbage_after: Option<u32>) -> Vec<Vec<u8>> {
    let mut file = Vec::new();
    let mut frames = Vec::new();
    for i in 0..n {
        let header = MavHeader {
            system_id: 1 + i % 3,
            component_id: 1,
            sequence: i as u8,
        };
        let version = if i % 5 == 0 {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        };
        let msg = if i % 4 == 0 {
            heartbeat(MavType::MAV_TYPE_QUADROTOR)
        } else {
            position(i)
        };
        let frame = encode_with_header(header, version, &msg);
        let mut w = TlogWriter::new(Vec::new());
        w.write_frame(1_700_000_000_000_000 + u64::from(i) * 20_000, &frame)
            .unwrap();
        file.extend(w.into_inner().unwrap());
        if garbage_after == Some(i) {
            file.extend_from_slice(&[0xFE, 0x00, 0x13, 0xFD, 0x42, 0x42, 0x42]);
        }
        frames.push(frame);
    }
    std::fs::write(path, file).unwrap();
    frames
}

#[test]
fn to_resends_every_frame_byte_for_byte_in_order_with_scaled_timing() {
    let dir = TempDir::new("resend");
    let log = dir.join("small.tlog");
    // 60 frames over 1.18 s of log time.
    let frames = small_log(&log, 60, Some(29));
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let port = sock.local_addr().unwrap().port();
    let rate = 4.0;
    let child = mavdock()
        .arg("replay")
        .arg(&log)
        .args(["--to", &format!("udpout:127.0.0.1:{port}"), "--rate"])
        .arg(rate.to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut got = Vec::new();
    let mut first = None;
    let mut buf = [0u8; 600];
    while got.len() < frames.len() {
        // A socket with SO_RCVTIMEO returns EINTR, never restarted, after
        // the process is stopped and resumed (signal(7)), as on a shared
        // CI machine: try again.
        let n = match sock.recv(&mut buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            r => r.expect("a frame within 10 s"),
        };
        first.get_or_insert_with(Instant::now);
        got.push(buf[..n].to_vec());
    }
    let span = first.unwrap().elapsed();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert_eq!(got, frames, "every frame, byte for byte, in order");
    // 1.18 s of log at 4x: at least 0.295 s between the first and the last.
    let min = Duration::from_secs_f64(1.18 / rate * 0.95);
    assert!(span >= min, "played in {span:?}, expected >= {min:?}");
    let t = text(&out);
    assert!(t.contains("sent 60 frames"), "{t}");
    assert!(t.contains("warning:") && t.contains("skipped bytes"), "{t}");
}

#[test]
fn corrupt_unreadable_and_vehicle_less_logs_are_bad_input() {
    // Seeded garbage with frame markers sprinkled in.
    let dir = TempDir::new("bad-logs");
    let junk = dir.join("junk.tlog");
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let bytes: Vec<u8> = (0..20_000)
        .map(|i| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            if i % 97 == 0 { 0xFD } else { x as u8 }
        })
        .collect();
    std::fs::write(&junk, bytes).unwrap();
    let missing = dir.join("does-not-exist.tlog");
    // Only a ground station talks in this one.
    let gcs = dir.join("gcs.tlog");
    {
        let mut w = TlogWriter::create(&gcs).unwrap();
        for i in 0..10u64 {
            let h = MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: i as u8,
            };
            w.write_message(
                i * 1000,
                h,
                MavlinkVersion::V2,
                &heartbeat(MavType::MAV_TYPE_GCS),
            )
            .unwrap();
        }
        w.flush().unwrap();
    }
    for (log, says) in [
        (&junk, "no valid MAVLink record"),
        (&missing, "cannot open"),
        (&gcs, "no vehicle"),
    ] {
        for args in [&["--verify"][..], &[][..]] {
            let o = mavdock()
                .arg("replay")
                .arg(log)
                .args(args)
                .output()
                .unwrap();
            let t = text(&o);
            assert_eq!(o.status.code(), Some(2), "{log:?} {args:?}: {t}");
            assert!(t.contains(says), "{log:?}: {t}");
            assert!(!t.contains("panicked"), "{t}");
        }
    }
    let o = mavdock()
        .arg("replay")
        .arg(&gcs)
        .args(["--to", "udpout:127.0.0.1:9", "--rate", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

/// Three copters hovering at 20 m east, 30 m north and (−20, −10) m of
/// the default terminal, at rest, for 2 s (GLOBAL_POSITION_INT at 10 Hz).
fn three_copters(path: &Path) {
    const LAT0: i32 = 473_977_420;
    const LON0: i32 = 85_455_940;
    // Degrees × 1e7 per metre at the terminal.
    let per_m_lat = 1e7 / 111_132.0;
    let per_m_lon = 1e7 / (111_320.0 * 47.397742_f64.to_radians().cos());
    let at = [[20.0, 0.0], [0.0, 30.0], [-20.0, -10.0]];
    let mut w = TlogWriter::new(Vec::new());
    for i in 0..20u32 {
        for (k, [e, n]) in at.iter().enumerate() {
            let header = MavHeader {
                system_id: 1 + k as u32,
                component_id: 1,
                sequence: i as u8,
            };
            let msg = if i % 5 == 0 {
                heartbeat(MavType::MAV_TYPE_QUADROTOR)
            } else {
                Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: 1000 + 100 * i,
                    lat: LAT0 + (n * per_m_lat) as i32,
                    lon: LON0 + (e * per_m_lon) as i32,
                    alt: 508_000,
                    relative_alt: 20_000,
                    vx: 0,
                    vy: 0,
                    vz: 0,
                    hdg: 0,
                })
            };
            let frame = encode_with_header(header, MavlinkVersion::V2, &msg);
            let t_us = 1_700_000_000_000_000 + u64::from(i) * 100_000 + k as u64 * 1000;
            w.write_frame(t_us, &frame).unwrap();
        }
    }
    std::fs::write(path, w.into_inner().unwrap()).unwrap();
}

/// `replay --config` takes the terminal, grid and safety from a config
/// without `[[vehicle]]`: the log supplies the fleet (it was refused as
/// "vehicle list is empty", exit 2).
#[test]
fn replay_at_plans_the_logs_fleet_with_a_config_without_vehicles() {
    let dir = TempDir::new("replay-nofleet");
    let log = dir.join("three.tlog");
    three_copters(&log);
    let default =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap();
    let settings = default.split("[[vehicle]]").next().unwrap();
    let cfg = dir.join("nofleet.toml");
    std::fs::write(&cfg, settings).unwrap();
    let out = mavdock()
        .args(["replay", log.to_str().unwrap(), "--at", "1.5", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(0), "{t}");
    for sysid in 1..=3 {
        assert!(t.contains(&format!("  vehicle {sysid} ")), "{t}");
    }
    assert!(t.contains("P1 holds"), "{t}");
}
