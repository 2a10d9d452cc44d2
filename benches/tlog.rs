//! tlog reading throughput (messages/s) on a large generated log, against
//! pymavlink reading the same file in the same run.
//!
//! Run: `cargo bench -p mavdock --bench tlog` (needs `.venv/` from the
//! README's test command for the pymavlink baseline). Prints criterion's
//! figures for mavdock, then one line with both rates and their ratio, each
//! the median of the same number of passes timed the same way.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use criterion::{Criterion, Throughput};
use mavdock::link::Msg;
use mavdock::link::tlog::{TlogReader, TlogWriter};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkVersion};

const MESSAGES: u64 = 100_000;

/// A flight-like mix: attitude, position, HUD, heartbeat, status text.
fn generate(path: &Path) {
    let mut w = TlogWriter::create(path).unwrap();
    for i in 0..MESSAGES {
        let t = 1_700_000_000_000_000 + i * 2_000;
        let msg = match i % 5 {
            0 => Msg::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: i as u32,
                roll: 0.01 * (i % 50) as f32,
                pitch: -0.02,
                yaw: 1.5,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.001,
            }),
            1 => Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: i as u32,
                lat: 473_977_000 + (i % 1000) as i32,
                lon: 85_455_000,
                alt: 488_000,
                relative_alt: 20_000,
                vx: 300,
                vy: -20,
                vz: 0,
                hdg: 9000,
            }),
            2 => Msg::VFR_HUD(VFR_HUD_DATA {
                airspeed: 5.0,
                groundspeed: 5.9,
                alt: 508.0,
                climb: 0.1,
                heading: 90,
                throttle: 45,
            }),
            3 => Msg::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 3,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }),
            _ => Msg::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: (i % 8) as u16,
                ..Default::default()
            }),
        };
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: i as u8,
        };
        w.write_message(t, header, MavlinkVersion::V2, &msg)
            .unwrap();
    }
    w.flush().unwrap();
}

fn read_count(path: &Path) -> u64 {
    let mut n = 0;
    for r in TlogReader::open(path).unwrap().records() {
        let r = r.unwrap();
        black_box(&r.message);
        n += 1;
    }
    n
}

/// Passes per side for the printed ratio: both sides report the median of
/// this many full reads of the file, timed the same way (open to last
/// message, inside the process, no interpreter start-up).
const PASSES: usize = 5;

const PY: &str = r#"
import sys, time
from pymavlink import mavutil
for _ in range(int(sys.argv[2])):
    t0 = time.perf_counter()
    m = mavutil.mavlink_connection(sys.argv[1], dialect='ardupilotmega')
    n = 0
    while m.recv_match() is not None:
        n += 1
    m.close()
    print(n, time.perf_counter() - t0)
"#;

/// pymavlink's per-pass (messages, seconds) on the same file, or None
/// without the virtualenv.
fn pymavlink_passes(path: &Path) -> Option<Vec<(u64, f64)>> {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if !py.exists() {
        eprintln!("no {}: pymavlink baseline skipped", py.display());
        return None;
    }
    let out = Command::new(py)
        .env("MAVLINK20", "1")
        .arg("-c")
        .arg(PY)
        .arg(path)
        .arg(PASSES.to_string())
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let passes: Option<Vec<(u64, f64)>> = text
        .lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect();
    passes.filter(|p| p.len() == PASSES)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/bench-data");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tlog-bench.tlog");
    generate(&path);

    let mut c = Criterion::default().configure_from_args();
    {
        let mut g = c.benchmark_group("tlog_read");
        g.throughput(Throughput::Elements(MESSAGES));
        g.sample_size(20);
        g.bench_function("mavdock_100k_messages", |b| {
            b.iter(|| assert_eq!(read_count(&path), MESSAGES))
        });
        g.finish();
    }
    c.final_summary();

    // Same-run baseline, the same statistic on both sides: the median of
    // PASSES timed reads (mavdock's first, then pymavlink's).
    let ours_s = median(
        (0..PASSES)
            .map(|_| {
                let t = Instant::now();
                assert_eq!(read_count(&path), MESSAGES);
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    let ours = MESSAGES as f64 / ours_s;
    match pymavlink_passes(&path) {
        Some(passes) => {
            assert!(
                passes.iter().all(|&(n, _)| n == MESSAGES),
                "pymavlink read a different count: {passes:?}"
            );
            let theirs_s = median(passes.iter().map(|&(_, s)| s).collect());
            let theirs = MESSAGES as f64 / theirs_s;
            println!(
                "tlog read, median of {PASSES} passes each: mavdock {ours:.0} msg/s, \
                 pymavlink {theirs:.0} msg/s, ratio {:.1}x",
                ours / theirs
            );
        }
        None => println!("tlog read: mavdock {ours:.0} msg/s (no pymavlink baseline)"),
    }
}
