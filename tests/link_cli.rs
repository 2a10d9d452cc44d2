//! The link subcommands as a user runs them: exit codes and messages for a
//! bad file, an absent vehicle, and a short telemetry session with a tlog;
//! upload --verify and download against the SITL, also at 30 % loss.

mod cli_common;

use cli_common::{TempDir, mavdock, text};
use mavdock::link::tlog::TlogReader;

#[test]
fn upload_of_a_malformed_file_is_bad_input_naming_the_line() {
    let dir = TempDir::new("malformed");
    let f = dir.join("bad.waypoints");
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
    // The line, and the item in the numbering every message uses.
    assert!(
        err.contains("WPL line 3, mission item 1 (counted from 1, home not counted)")
            && err.contains("12 fields"),
        "{err}"
    );
}

#[test]
fn upload_to_an_absent_vehicle_is_a_link_failure() {
    let dir = TempDir::new("absent");
    let f = dir.join("ok.waypoints");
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
    assert_eq!(out.status.code(), Some(5), "{}", text(&out));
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
    let dir = TempDir::new("telemetry");
    let log = dir.join("telemetry.tlog");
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
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains("sysid"));
    // Our own heartbeats are recorded as sent frames.
    let n = TlogReader::open(&log).unwrap().records().count();
    assert!(n >= 1, "tlog has {n} records");
}

/// `mavdock upload --verify` then `mavdock download` against a SITL vehicle
/// over `udpout` (the SITL answers every address that writes to it).
/// `n` waypoints 1.1 m apart, due north of `origin`, at 15 m.
fn northward_line(origin: mavdock_sitl::geo::Geo, n: u32) -> mavdock::mission::Mission {
    use mavdock::mission::{Mission, MissionItem};
    Mission {
        home: None,
        items: (0..n)
            .map(|i| {
                MissionItem::waypoint(origin.lat_deg + f64::from(i) * 1e-5, origin.lon_deg, 15.0)
            })
            .collect(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_and_download_a_plan_file_against_the_sitl() {
    let dir = TempDir::new("sitl");
    use mavdock::mission::{FileFormat, Mission};
    let mut cfg = mavdock_sitl::FleetConfig::grid(1, 5.0).simplified();
    cfg.speedup = 20.0;
    cfg.telemetry_hz = 1.0;
    let origin = cfg.origin;
    let fleet = mavdock_sitl::Fleet::start(cfg).await.unwrap();
    let url = format!("udpout:{}", fleet.vehicles()[0].addr);

    let mission = northward_line(origin, 12);
    let plan = dir.join("cli.plan");
    std::fs::write(&plan, mission.to_text(FileFormat::Plan)).unwrap();
    let out_path = dir.join("cli-back.waypoints");
    let (plan2, out2, url2) = (plan.clone(), out_path.clone(), url.clone());
    let (up, down) = tokio::task::spawn_blocking(move || {
        let up = mavdock()
            .args(["upload", "--url", &url2, "--sysid", "1", "--verify"])
            .arg(&plan2)
            .output()
            .unwrap();
        let down = mavdock()
            .args(["download", "--url", &url2, "--sysid", "1"])
            .arg(&out2)
            .output()
            .unwrap();
        (up, down)
    })
    .await
    .unwrap();
    assert_eq!(up.status.code(), Some(0), "{}", text(&up));
    let up_text = String::from_utf8_lossy(&up.stdout);
    assert!(
        up_text.contains("uploaded 12 items to vehicle 1 in ")
            && up_text.contains(" re-sends")
            && up_text.contains("verified by download in "),
        "{up_text}"
    );
    let down_text = String::from_utf8_lossy(&down.stdout);
    assert!(
        down_text.contains("downloaded 12 items from vehicle 1 to ")
            && down_text.contains(" re-requests"),
        "{down_text}"
    );
    assert_eq!(down.status.code(), Some(0), "{}", text(&down));
    let back = Mission::read(&out_path).unwrap();
    assert_eq!(back.items.len(), 12);
    assert!(
        back.home.is_some(),
        "ArduPilot's item 0 comes back as the home"
    );
    for (a, b) in mission.items.iter().zip(&back.items) {
        assert!(a.same_on_vehicle(b), "{a:?} vs {b:?}");
    }
    fleet.shutdown().await.unwrap();
}

/// `telemetry --wait-s`: no vehicle heard within it is exit 5, at once
/// rather than at the end of `--duration`.
#[test]
fn telemetry_without_a_vehicle_gives_up_after_wait_s() {
    let t0 = std::time::Instant::now();
    let out = mavdock()
        .args([
            "telemetry",
            "--url",
            "udpin:127.0.0.1:0",
            "--wait-s",
            "0.3",
            "--duration",
            "30",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "{err}");
    assert!(
        err.contains("no vehicle heard within 0.3 s (--wait-s) on udpin:127.0.0.1:0"),
        "{err}"
    );
    assert!(t0.elapsed().as_secs_f64() < 20.0, "{:?}", t0.elapsed());
}

/// `telemetry --wait-s` with a vehicle: it is shown and the session runs
/// its `--duration`, exit 0.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn telemetry_with_a_vehicle_runs_past_wait_s() {
    let mut cfg = mavdock_sitl::FleetConfig::grid(1, 5.0).simplified();
    cfg.speedup = 5.0;
    cfg.telemetry_hz = 2.0;
    let fleet = mavdock_sitl::Fleet::start(cfg).await.unwrap();
    let url = format!("udpout:{}", fleet.vehicles()[0].addr);
    let out = tokio::task::spawn_blocking(move || {
        mavdock()
            .args([
                "telemetry",
                "--url",
                &url,
                "--wait-s",
                "0.5",
                "--duration",
                "1.5",
            ])
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let shown = String::from_utf8_lossy(&out.stdout);
    assert!(
        shown.lines().any(|l| l.trim_start().starts_with("1 ")),
        "{shown}"
    );
    fleet.shutdown().await.unwrap();
}

/// Issue 15 item 7: `upload --verify` and `download` of 100 items to an
/// ArduPilot-like vehicle (real-time re-request and abort timers) losing
/// 30 % of the packets each way (seeded) succeed and verify; the JSON
/// reports show the loss was met with re-sends.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_verify_and_download_100_items_at_30_percent_loss() {
    use mavdock::mission::{FileFormat, Mission};
    let dir = TempDir::new("lossy");
    let mut cfg = mavdock_sitl::FleetConfig::grid(1, 5.0).simplified();
    cfg.speedup = 1.0;
    cfg.telemetry_hz = 2.0;
    cfg.physics_hz = 10.0;
    cfg.seed = 30;
    cfg.faults = mavdock_sitl::LinkFaults {
        loss: 0.3,
        ..Default::default()
    };
    let origin = cfg.origin;
    let fleet = mavdock_sitl::Fleet::start(cfg).await.unwrap();
    let url = format!("udpout:{}", fleet.vehicles()[0].addr);
    let mission = northward_line(origin, 100);
    let plan = dir.join("lossy.plan");
    std::fs::write(&plan, mission.to_text(FileFormat::Plan)).unwrap();
    let out_path = dir.join("lossy-back.plan");
    let (plan2, out2) = (plan.clone(), out_path.clone());
    let (up, down) = tokio::task::spawn_blocking(move || {
        let up = mavdock()
            .args([
                "upload", "--url", &url, "--sysid", "1", "--verify", "--json",
            ])
            .arg(&plan2)
            .output()
            .unwrap();
        let down = mavdock()
            .args(["download", "--url", &url, "--sysid", "1", "--json"])
            .arg(&out2)
            .output()
            .unwrap();
        (up, down)
    })
    .await
    .unwrap();
    assert_eq!(up.status.code(), Some(0), "{}", text(&up));
    let r: serde_json::Value = serde_json::from_slice(&up.stdout).expect("upload --json");
    assert_eq!(r["items"], 100, "{r}");
    assert_eq!(r["stored"], 101, "{r}");
    assert_eq!(r["verified"], true, "{r}");
    assert!(
        r["resends"].as_u64().unwrap() > 0,
        "30 % loss, no re-send: {r}"
    );
    assert!(r["transfer_s"].as_f64().unwrap() > 0.0, "{r}");
    assert_eq!(down.status.code(), Some(0), "{}", text(&down));
    let d: serde_json::Value = serde_json::from_slice(&down.stdout).expect("download --json");
    assert_eq!(d["items"], 100, "{d}");
    assert!(d["resends"].as_u64().unwrap() > 0, "{d}");
    let back = Mission::read(&out_path).unwrap();
    assert_eq!(back.items.len(), 100);
    for (a, b) in mission.items.iter().zip(&back.items) {
        assert!(a.same_on_vehicle(b), "{a:?} vs {b:?}");
    }
    fleet.shutdown().await.unwrap();
}
