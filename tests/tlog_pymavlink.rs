//! tlog interoperability with pymavlink (an independent implementation): a
//! tlog written by mavdock is read by pymavlink and by `mavlogdump.py`, and a
//! tlog written by pymavlink is read by mavdock, with the same message count
//! and contents (frames byte for byte, timestamps to the microsecond).
//!
//! Needs the virtualenv of the README's test command (`.venv/` at the
//! workspace root); fails with a clear message if it is missing.

use std::path::{Path, PathBuf};
use std::process::Command;

use mavdock::link::Msg;
use mavdock::link::frame::encode_with_header;
use mavdock::link::tlog::{TlogReader, TlogWriter};
use mavlink::MavHeader;
use mavlink::MavlinkVersion;
use mavlink::dialects::ardupilotmega::*;

fn venv_bin(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(".venv/bin")
        .join(name);
    assert!(
        p.exists(),
        "{} is missing: create the virtualenv with the README's test command \
         (python3 -m venv .venv && .venv/bin/pip install -q -r tests/peers/requirements.txt)",
        p.display()
    );
    p
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(dir).unwrap();
    dir.join(format!("{}-{name}", std::process::id()))
}

fn python(script: &str, args: &[&str]) -> String {
    let out = Command::new(venv_bin("python"))
        .env("MAVLINK20", "1")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// A varied, deterministic message sequence (several types, both versions).
fn messages(n: u32) -> Vec<(u64, MavHeader, MavlinkVersion, Msg)> {
    (0..n)
        .map(|i| {
            let header = MavHeader {
                system_id: 1 + i % 5,
                component_id: if i % 7 == 0 { 190 } else { 1 },
                sequence: (i % 256) as u8,
            };
            let version = if i % 6 == 0 {
                MavlinkVersion::V1
            } else {
                MavlinkVersion::V2
            };
            let msg = match i % 5 {
                0 => Msg::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: i,
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                }),
                1 => Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: i * 100,
                    lat: 473_977_000 + i as i32,
                    lon: 85_455_000 - i as i32,
                    alt: 488_000,
                    relative_alt: 20_000,
                    vx: (i % 300) as i16 - 150,
                    vy: 7,
                    vz: -3,
                    hdg: 9000,
                }),
                2 => Msg::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                    param1: 0.5,
                    param2: 2.0,
                    param3: 0.0,
                    param4: f32::NAN,
                    x: 473_977_000,
                    y: 85_455_000,
                    z: 20.0 + i as f32,
                    seq: (i % 100) as u16,
                    command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                    target_system: 1,
                    target_component: 1,
                    frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    current: 0,
                    autocontinue: 1,
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                }),
                3 => Msg::COMMAND_LONG(COMMAND_LONG_DATA {
                    param1: 1.0,
                    param2: 0.0,
                    param3: 0.0,
                    param4: 0.0,
                    param5: 0.0,
                    param6: 0.0,
                    param7: i as f32,
                    command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    target_system: 1,
                    target_component: 1,
                    confirmation: (i % 3) as u8,
                }),
                _ => Msg::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: 1_700_000_000_000_000 + u64::from(i),
                    time_boot_ms: i,
                }),
            };
            (
                1_700_000_000_000_000 + u64::from(i) * 1_000 + 1,
                header,
                version,
                msg,
            )
        })
        .collect()
}

const PY_READ: &str = r#"
import sys, json
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1], dialect='ardupilotmega')
while True:
    msg = m.recv_match()
    if msg is None:
        break
    if msg.get_type() == 'BAD_DATA':
        print(json.dumps({'bad': True}))
        continue
    print(json.dumps({
        't_us': round(msg._timestamp * 1e6),
        'id': msg.get_msgId(),
        'sys': msg.get_srcSystem(),
        'comp': msg.get_srcComponent(),
        'seq': msg.get_seq(),
        'hex': bytes(msg.get_msgbuf()).hex(),
    }))
"#;

#[test]
fn pymavlink_reads_a_mavdock_tlog_with_the_same_count_and_contents() {
    let path = tmp("mavdock-written.tlog");
    let msgs = messages(600);
    let mut w = TlogWriter::create(&path).unwrap();
    for (t, h, v, m) in &msgs {
        w.write_message(*t, *h, *v, m).unwrap();
    }
    w.flush().unwrap();
    drop(w);

    let out = python(PY_READ, &[path.to_str().unwrap()]);
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), msgs.len(), "pymavlink saw a different count");
    for (i, (line, (t, h, v, m))) in lines.iter().zip(&msgs).enumerate() {
        assert!(
            line.get("bad").is_none(),
            "record {i}: pymavlink says BAD_DATA"
        );
        let t_py = line["t_us"].as_u64().unwrap();
        // pymavlink keeps the timestamp as a float of seconds.
        assert!(t_py.abs_diff(*t) <= 2, "record {i}: time {t_py} vs {t}");
        assert_eq!(
            line["id"].as_u64().unwrap(),
            u64::from(m_id(m)),
            "record {i}"
        );
        assert_eq!(line["sys"].as_u64().unwrap(), u64::from(h.system_id));
        assert_eq!(line["comp"].as_u64().unwrap(), u64::from(h.component_id));
        assert_eq!(line["seq"].as_u64().unwrap(), u64::from(h.sequence));
        let hex: String = encode_with_header(*h, *v, m)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            line["hex"].as_str().unwrap(),
            hex,
            "record {i}: frame bytes"
        );
    }

    // mavlogdump.py (the tool MAVProxy users read logs with) prints one line
    // per message.
    let dump = Command::new(venv_bin("python"))
        .env("MAVLINK20", "1")
        .arg(venv_bin("mavlogdump.py"))
        .arg("--dialect=ardupilotmega")
        .arg(&path)
        .output()
        .expect("run mavlogdump.py");
    assert!(
        dump.status.success(),
        "{}",
        String::from_utf8_lossy(&dump.stderr)
    );
    let text = String::from_utf8_lossy(&dump.stdout);
    let n = text.lines().filter(|l| !l.trim().is_empty()).count();
    assert_eq!(n, msgs.len(), "mavlogdump.py line count");
    assert!(!text.contains("BAD_DATA"));
    let _ = std::fs::remove_file(&path);
}

fn m_id(m: &Msg) -> u32 {
    use mavlink::Message;
    m.message_id()
}

const PY_WRITE: &str = r#"
import sys, struct, json
from pymavlink.dialects.v20 import ardupilotmega as apm
path, n = sys.argv[1], int(sys.argv[2])
mav = apm.MAVLink(None, srcSystem=7, srcComponent=1)
with open(path, 'wb') as f:
    for i in range(n):
        k = i % 4
        if k == 0:
            m = apm.MAVLink_heartbeat_message(2, 3, 81, i, 4, 3)
        elif k == 1:
            m = apm.MAVLink_global_position_int_message(i * 100, 473977000 + i, 85455000, 488000, 20000, -5, 6, 0, 18000)
        elif k == 2:
            m = apm.MAVLink_statustext_message(6, ('Flight plan %d' % i).encode(), 0, 0)
        else:
            m = apm.MAVLink_mission_ack_message(255, 190, i % 16, 0)
        buf = m.pack(mav)
        t = 1700000000000000 + i * 250
        f.write(struct.pack('>Q', t))
        f.write(buf)
        print(json.dumps({'t_us': t, 'id': m.get_msgId(), 'hex': bytes(buf).hex()}))
"#;

#[test]
fn mavdock_reads_a_pymavlink_tlog_with_the_same_count_and_contents() {
    let path = tmp("pymavlink-written.tlog");
    let n = 400;
    let out = python(PY_WRITE, &[path.to_str().unwrap(), &n.to_string()]);
    let expected: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(expected.len(), n);

    let mut reader = TlogReader::open(&path).unwrap();
    let mut got = Vec::new();
    while let Some(ev) = reader.next_event().unwrap() {
        match ev {
            mavdock::link::tlog::TlogEvent::Record(r) => got.push(r),
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(got.len(), n, "mavdock saw a different count");
    assert_eq!(reader.stats().skipped_bytes, 0);
    for (i, (r, e)) in got.iter().zip(&expected).enumerate() {
        assert_eq!(r.timestamp_us, e["t_us"].as_u64().unwrap(), "record {i}");
        assert_eq!(u64::from(r.msg_id), e["id"].as_u64().unwrap(), "record {i}");
        assert_eq!(r.header.system_id, 7);
        let msg = r.message.as_ref().expect("decodes");
        // Re-encoding what mavdock decoded gives pymavlink's bytes back:
        // every field was read as pymavlink wrote it.
        let hex: String = encode_with_header(r.header, r.version, msg)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(hex, e["hex"].as_str().unwrap(), "record {i}");
    }
    match got[2].message.as_ref().unwrap() {
        Msg::STATUSTEXT(s) => assert!(s.text.to_str().unwrap().starts_with("Flight plan 2")),
        other => panic!("{other:?}"),
    }
    let _ = std::fs::remove_file(&path);
}
