//! The link subcommands as a user runs them: exit codes and messages for a
//! bad file, an absent vehicle, and a short telemetry session with a tlog.

mod cli_common;

use cli_common::{TempDir, mavdock};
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
    assert!(
        err.contains("WPL line 3") && err.contains("12 fields"),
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

/// `mavdock upload --verify` then `mavdock download` against a SITL vehicle
/// over `udpout` (the SITL answers every address that writes to it).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_and_download_a_plan_file_against_the_sitl() {
    let dir = TempDir::new("sitl");
    use mavdock::mission::{FileFormat, Mission, MissionItem};
    let mut cfg = mavdock_sitl::FleetConfig::grid(1, 5.0).simplified();
    cfg.speedup = 20.0;
    cfg.telemetry_hz = 1.0;
    let origin = cfg.origin;
    let fleet = mavdock_sitl::Fleet::start(cfg).await.unwrap();
    let url = format!("udpout:{}", fleet.vehicles()[0].addr);

    let mission = Mission {
        home: None,
        items: (0..12)
            .map(|i| {
                MissionItem::waypoint(origin.lat_deg + f64::from(i) * 1e-5, origin.lon_deg, 15.0)
            })
            .collect(),
    };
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
    assert_eq!(
        up.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&up.stderr)
    );
    assert!(String::from_utf8_lossy(&up.stdout).contains("uploaded 12 items to vehicle 1"));
    assert_eq!(
        down.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&down.stderr)
    );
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
