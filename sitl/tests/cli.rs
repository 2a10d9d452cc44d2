//! The `mavdock-sitl` binary: prints one line per vehicle once listening,
//! answers on those ports, shuts down cleanly on SIGTERM and writes the truth file.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

mod common;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn quick_fleet_prints_ports_serves_and_stops_on_sigterm() {
    let truth = std::env::temp_dir().join(format!("mavdock-sitl-truth-{}.csv", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_mavdock-sitl"))
        .args([
            "--vehicles",
            "3",
            "--home",
            "47.0,8.0,400",
            "--spacing-m",
            "7",
            "--base-port",
            "0",
            "--speedup",
            "10",
            "--seed",
            "3",
        ])
        .arg("--truth")
        .arg(&truth)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut addrs = Vec::new();
    for k in 1..=3 {
        let l = lines.next().unwrap().unwrap();
        let parts: Vec<&str> = l.split(' ').collect();
        assert_eq!(parts[..3], ["sysid", &k.to_string(), "udp"], "{l}");
        let addr: std::net::SocketAddr = parts[3].parse().unwrap();
        assert!(addr.ip().is_loopback());
        addrs.push(addr);
    }
    let mut g = common::Gcs::new(addrs[2]).await;
    g.heartbeat().await;
    let (h, _) = g
        .recv(Duration::from_secs(3))
        .await
        .expect("vehicle 3 answers");
    assert_eq!(h.system_id, 3);
    tokio::time::sleep(Duration::from_millis(300)).await;
    // SIGTERM to the child this test started, by its pid.
    let st = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(st.success());
    let status = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success(), "exit status {status:?}");
    let csv = std::fs::read_to_string(&truth).unwrap();
    let _ = std::fs::remove_file(&truth);
    let mut rows = csv.lines();
    assert_eq!(rows.next(), Some(mavdock_sitl::truth::CSV_HEADER));
    let first: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(first[1], "1");
    assert!((first[8].parse::<f64>().unwrap() - 47.0).abs() < 1e-6);
    assert!(rows.count() >= 3 * 5, "truth rows at 10 Hz");
}

#[test]
fn bad_input_is_exit_code_2_with_a_message() {
    let out = Command::new(env!("CARGO_BIN_EXE_mavdock-sitl"))
        .args(["--vehicles", "3", "--speedup=-1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("'-1' for '--speedup") && err.contains("[0.01, 10000]"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_mavdock-sitl"))
        .args(["--config", "/nonexistent/fleet.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/fleet.toml"));
}

/// Nonsense numbers are clap usage errors: exit code 2, a message naming the
/// flag, nothing bound (issue 15: `--vehicles 0`, `--spacing-m NaN`).
#[test]
fn nonsense_numbers_are_exit_code_2_naming_the_flag() {
    let cases: &[(&[&str], &str)] = &[
        (&["--vehicles", "0"], "--vehicles"),
        (&["--vehicles", "256"], "--vehicles"),
        (&["--vehicles=-3"], "--vehicles"),
        (&["--vehicles", "2", "--spacing-m", "NaN"], "--spacing-m"),
        (&["--vehicles", "2", "--spacing-m", "inf"], "--spacing-m"),
        (&["--vehicles", "2", "--spacing-m", "0"], "--spacing-m"),
        (&["--vehicles", "2", "--spacing-m=-5"], "--spacing-m"),
        (&["--vehicles", "2", "--spacing-m", "1e300"], "--spacing-m"),
        (&["--vehicles", "2", "--speedup", "NaN"], "--speedup"),
        (&["--vehicles", "2", "--speedup", "inf"], "--speedup"),
        (&["--vehicles", "2", "--speedup", "0"], "--speedup"),
    ];
    for (args, flag) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_mavdock-sitl"))
            .args(*args)
            .args(["--base-port", "0"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?} does not name {flag}: {err}");
        assert!(out.stdout.is_empty(), "{args:?} started a fleet");
    }
    // Neither a fleet file nor a quick fleet: also bad input.
    let out = Command::new(env!("CARGO_BIN_EXE_mavdock-sitl"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--vehicles"));
}
