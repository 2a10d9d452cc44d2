//! The link subcommands as a user runs them: exit codes and messages for a
//! bad file, an absent vehicle, and a short telemetry session with a tlog.

use std::path::{Path, PathBuf};
use std::process::Command;

use mavdock::link::tlog::TlogReader;

fn mavdock() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavdock"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(dir).unwrap();
    dir.join(format!("{}-{name}", std::process::id()))
}

#[test]
fn upload_of_a_malformed_file_is_bad_input_naming_the_line() {
    let f = tmp("bad.waypoints");
    std::fs::write(
        &f,
        "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t3\t16\t0\n",
    )
    .unwrap();
    let out = mavdock()
        .args(["upload", "--url", "udpin:127.0.0.1:0", "--sysid", "1"])
        .arg(&f)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("WPL line 3") && err.contains("12 fields"),
        "{err}"
    );
}

#[test]
fn upload_to_an_absent_vehicle_is_a_link_failure() {
    let f = tmp("ok.waypoints");
    std::fs::write(&f, "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t400\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.001\t8.001\t20\t1\n").unwrap();
    let out = mavdock()
        .args([
            "upload",
            "--url",
            "udpin:127.0.0.1:0",
            "--sysid",
            "7",
            "--wait-s",
            "0.3",
        ])
        .arg(&f)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(5),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("vehicle 7 is not known"));
}

#[test]
fn bad_url_is_bad_input() {
    let out = mavdock()
        .args(["telemetry", "--url", "udp:1.2.3.4:5", "--duration", "0.1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no known scheme"));
}

#[test]
fn telemetry_runs_for_its_duration_and_records_a_tlog() {
    let log = tmp("telemetry.tlog");
    let out = mavdock()
        .args([
            "telemetry",
            "--url",
            "udpin:127.0.0.1:0",
            "--duration",
            "1.2",
            "--tlog",
        ])
        .arg(&log)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("sysid"));
    // Our own heartbeats are recorded as sent frames.
    let n = TlogReader::open(&log).unwrap().records().count();
    assert!(n >= 1, "tlog has {n} records");
}
