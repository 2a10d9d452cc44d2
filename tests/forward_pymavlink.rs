//! Forwarding to a second ground station (`--forward`, as MAVProxy's
//! `--out`), with pymavlink as that station (an independent MAVLink
//! implementation): it sees every vehicle, and a mode command it sends
//! reaches the vehicle it targets and only that one; and `mavdock demo
//! --forward` streams the whole fleet to it.
//!
//! Needs the virtualenv of the README's test command (`.venv/` at the
//! workspace root); fails with a clear message if it is missing.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use mavdock::link::{Hub, LinkSettings, forward};
use mavdock_sitl::{Fleet, FleetConfig, Mode};

fn venv_python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: create the virtualenv with the README's test command \
         (python3 -m venv .venv && .venv/bin/pip install -q -r tests/peers/requirements.txt)",
        p.display()
    );
    p
}

/// A ground station on `udpout:127.0.0.1:PORT` (argv 1), sysid 250: collects
/// the vehicles it hears, then sets mode GUIDED on vehicle argv 2 once it
/// has heard argv 3 vehicles, and waits for that vehicle's COMMAND_ACK.
const STATION: &str = r#"
import json, sys, time
from pymavlink import mavutil
port, target, n = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
m = mavutil.mavlink_connection('udpout:127.0.0.1:%d' % port, source_system=250,
                               source_component=190, dialect='ardupilotmega')
hb, pos, ack, sent, last = set(), set(), None, False, 0.0
deadline = time.time() + 40
while time.time() < deadline:
    if time.time() - last > 0.2:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        last = time.time()
    msg = m.recv_match(blocking=True, timeout=0.1)
    if msg is None:
        continue
    t, s = msg.get_type(), msg.get_srcSystem()
    if t == 'HEARTBEAT' and msg.type != mavutil.mavlink.MAV_TYPE_GCS:
        hb.add(s)
    elif t == 'GLOBAL_POSITION_INT':
        pos.add(s)
    elif t == 'COMMAND_ACK' and sent and msg.target_system == 250 \
            and msg.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
        ack = {'from': s, 'result': msg.result}
        break
    if not sent and len(hb) >= n and len(pos) >= n:
        m.mav.command_long_send(target, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0, 0, 0, 0, 0)
        sent = True
print(json.dumps({'heartbeats': sorted(hb), 'positions': sorted(pos), 'ack': ack}))
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_station_sees_every_vehicle_and_commands_one() {
    let hub = Hub::open(LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        heartbeat_period_s: 0.2,
        message_rates_hz: [("GLOBAL_POSITION_INT".to_string(), 4.0)]
            .into_iter()
            .collect(),
        ..LinkSettings::default()
    })
    .await
    .unwrap();
    // The bridge asks for the streams (the vehicles send only HEARTBEAT
    // until asked, as ArduPilot does): the station gets what is asked.
    let _streams = hub.keep_streams();
    let fwd = forward::start(&hub, &["udpin:127.0.0.1:0".to_string()])
        .await
        .unwrap();
    let port = fwd.local_addrs[0].unwrap().port();
    let mut cfg = FleetConfig::grid(3, 5.0);
    // ArduCopter refuses GUIDED until its EKF has a position: boot at once.
    cfg.fast_boot = true;
    cfg.gps_fix_s = 0.5;
    cfg.gcs = hub.local_addr(0);
    cfg.speedup = 5.0;
    cfg.physics_hz = 10.0;
    let fleet = Fleet::start(cfg).await.unwrap();
    assert!(
        fleet.truth().iter().all(|t| t.mode != Mode::Guided),
        "nobody starts in GUIDED"
    );

    let out = tokio::task::spawn_blocking(move || {
        Command::new(venv_python())
            .env("MAVLINK20", "1")
            .arg("-c")
            .arg(STATION)
            .args([port.to_string(), "2".into(), "3".into()])
            .output()
            .expect("run python")
    })
    .await
    .unwrap();
    assert!(
        out.status.success(),
        "station failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["heartbeats"], serde_json::json!([1, 2, 3]), "{r}");
    assert_eq!(r["positions"], serde_json::json!([1, 2, 3]), "{r}");
    assert_eq!(r["ack"]["from"], 2, "the ACK comes from the target: {r}");
    assert_eq!(r["ack"]["result"], 0, "accepted: {r}");
    let modes: Vec<(u8, Mode)> = fleet.truth().iter().map(|t| (t.sysid, t.mode)).collect();
    for (sysid, mode) in &modes {
        assert_eq!(
            *mode == Mode::Guided,
            *sysid == 2,
            "only vehicle 2 is in GUIDED: {modes:?}"
        );
    }
    let s = &fwd.stats;
    assert!(s.to_stations.load(std::sync::atomic::Ordering::Relaxed) > 0);
    assert!(s.to_vehicles.load(std::sync::atomic::Ordering::Relaxed) > 0);
    let _ = fleet.shutdown().await;
}

/// A station on `udpin:127.0.0.1:0`: prints its port, then the vehicles it
/// hears until it has heard argv 1 of them (HEARTBEAT and position).
const LISTENER: &str = r#"
import json, sys, time
from pymavlink import mavutil
n = int(sys.argv[1])
m = mavutil.mavlink_connection('udpin:127.0.0.1:0', dialect='ardupilotmega')
print(m.port.getsockname()[1], flush=True)
hb, pos = set(), set()
deadline = time.time() + 120
while time.time() < deadline and (len(hb) < n or len(pos) < n):
    msg = m.recv_match(blocking=True, timeout=0.5)
    if msg is None:
        continue
    if msg.get_type() == 'HEARTBEAT' and msg.type != mavutil.mavlink.MAV_TYPE_GCS:
        hb.add(msg.get_srcSystem())
    elif msg.get_type() == 'GLOBAL_POSITION_INT':
        pos.add(msg.get_srcSystem())
print(json.dumps({'heartbeats': sorted(hb), 'positions': sorted(pos)}), flush=True)
"#;

#[test]
fn demo_forwards_the_whole_fleet() {
    let mut station = Command::new(venv_python())
        .env("MAVLINK20", "1")
        .arg("-c")
        .arg(LISTENER)
        .arg("16")
        .stdout(Stdio::piped())
        .spawn()
        .expect("run python");
    let mut lines = BufReader::new(station.stdout.take().unwrap()).lines();
    let port: u16 = lines.next().unwrap().unwrap().trim().parse().unwrap();
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("forward-demo-{}", std::process::id()));
    let demo = Command::new(env!("CARGO_BIN_EXE_mavdock"))
        .args(["demo", "--quiet", "--forward"])
        .arg(format!("udpout:127.0.0.1:{port}"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let result = lines.next().unwrap().unwrap();
    let _ = station.wait();
    assert!(
        demo.status.code().is_some(),
        "{}",
        String::from_utf8_lossy(&demo.stderr)
    );
    let r: serde_json::Value = serde_json::from_str(&result).unwrap();
    let all: Vec<u32> = (1..=16).collect();
    assert_eq!(r["heartbeats"], serde_json::json!(all), "{r}");
    assert_eq!(r["positions"], serde_json::json!(all), "{r}");
}
