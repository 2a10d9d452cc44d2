//! Interop with independent peers from the workspace virtualenv: pymavlink
//! flies a full mission cycle, MAVProxy connects and reads parameters
//! (quickly, with no fence breach), MAVSDK (mavsdk-grpc's mavsdk_server)
//! sees the vehicle armable, uploads, flies and lands a mission, and
//! downloads every parameter.
//! Fails (never skips) when `.venv` is missing.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavdock_sitl::{Fleet, FleetConfig};

fn venv_bin(name: &str) -> PathBuf {
    venv_path(&format!("bin/{name}"))
}

fn venv_path(rel: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let p = root.join(".venv").join(rel);
    assert!(
        p.exists(),
        "{} is missing: create the venv with `python3 -m venv .venv && .venv/bin/pip install -q -r tests/peers/requirements.txt` in the workspace root",
        p.display()
    );
    p
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_uploads_downloads_arms_takes_off_and_sees_the_landing() {
    let python = venv_bin("python");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop_pymavlink.py");
    let mut cfg = FleetConfig::grid(2, 10.0).simplified();
    cfg.speedup = 20.0;
    cfg.gps_fix_s = 1.0;
    cfg.limits.land_speed_mps = 1.0;
    let fleet = Fleet::start(cfg).await.unwrap();
    let port = fleet.vehicles()[0].addr.port();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(python)
            .arg(script)
            .arg(port.to_string())
            .output()
    })
    .await
    .unwrap()
    .expect("run python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let truth = fleet.truth();
    fleet.shutdown().await.unwrap();
    assert!(
        out.status.success() && stdout.contains("OK"),
        "pymavlink script failed:\n{stdout}\n{stderr}"
    );
    assert!(truth[0].landed && !truth[0].armed, "{:?}", truth[0]);
    assert!(truth[1].landed, "the other vehicle never moved");
}

/// MAVProxy's parameter fetch from "online" to "Received N parameters",
/// at most. MAVProxy starts it 1 s after the vehicle comes online and reads
/// `@PARAM/param.pck` over MAVLink FTP in one burst: ~1.0 s here and 1.09 s
/// on the reference ArduCopter (measured with the same modules). Ignoring
/// FTP cost ~11 s (12 retries before PARAM_REQUEST_LIST), a NAK ~2.0 s (the
/// fall-back waits for MAVProxy's next 1 s check), so 1.8 s tells them
/// apart with 0.8 s to spare on a loaded machine.
const MAVPROXY_PARAM_FETCH_MAX_S: f64 = 1.8;

/// MAVProxy 1.8.75 with the modules that matter here (link, param, mode,
/// ftp, fence): it comes online, fetches every parameter over FTP within
/// [`MAVPROXY_PARAM_FETCH_MAX_S`] and, once it has seen SYS_STATUS ("fence
/// present", as on the reference binary), prints no "fence breach".
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavproxy_connects_fetches_parameters_over_ftp_quickly_without_fence_breach() {
    let mavproxy = venv_bin("mavproxy.py");
    let python = venv_bin("python");
    let mut cfg = FleetConfig::grid(1, 10.0); // the ArduCopter defaults: streams off
    cfg.speedup = 5.0;
    let fleet = Fleet::start(cfg).await.unwrap();
    let port = fleet.vehicles()[0].addr.port();
    let state = std::env::temp_dir().join(format!("mavdock-sitl-mavproxy-{}", std::process::id()));
    let received = format!(
        "Received {} parameters (ftp)",
        mavdock_sitl::params::TABLE.len()
    );
    let expect = received.clone();
    let lines = tokio::task::spawn_blocking(move || {
        let mut child = Command::new(python)
            .arg("-u") // unbuffered: the lines' arrival times are the measurement
            .arg(mavproxy)
            .arg(format!("--master=udpout:127.0.0.1:{port}"))
            .args([
                "--daemon",
                "--non-interactive",
                "--default-modules=link,param,mode,ftp,fence",
            ])
            .arg(format!("--state-basedir={}", state.display()))
            .current_dir(std::env::temp_dir())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start MAVProxy");
        let (tx, rx) = std::sync::mpsc::channel();
        let stdout = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send((Instant::now(), l)).is_err() {
                    break;
                }
            }
        });
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut seen: Vec<(Instant, String)> = Vec::new();
        let done = |seen: &[(Instant, String)]| {
            seen.iter().any(|(_, l)| l.contains(&received))
                && seen.iter().any(|(_, l)| l.contains("fence present"))
        };
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match rx.recv_timeout(left) {
                Ok(l) => {
                    seen.push(l);
                    if done(&seen) {
                        break;
                    }
                }
                Err(_) => break,
            }
        }
        // Stop the MAVProxy this test started (by its handle).
        let _ = child.kill();
        let _ = child.wait();
        let _ = std::fs::remove_dir_all(&state);
        seen
    })
    .await
    .unwrap();
    fleet.shutdown().await.unwrap();
    let all = lines
        .iter()
        .map(|(_, l)| l.as_str())
        .collect::<Vec<_>>()
        .join("\n");
    let at = |what: &str| {
        lines
            .iter()
            .find(|(_, l)| l.contains(what))
            .map(|(t, _)| *t)
            .unwrap_or_else(|| panic!("no {what:?} in MAVProxy output:\n{all}"))
    };
    let fetch_s = at(&expect)
        .duration_since(at("online system 1"))
        .as_secs_f64();
    eprintln!("MAVProxy parameter fetch: {fetch_s:.2} s after online");
    assert!(
        fetch_s <= MAVPROXY_PARAM_FETCH_MAX_S,
        "parameter fetch took {fetch_s:.2} s (bound {MAVPROXY_PARAM_FETCH_MAX_S} s):\n{all}"
    );
    at("fence present"); // SYS_STATUS was seen by the fence module
    assert!(!all.contains("fence breach"), "MAVProxy output:\n{all}");
}

/// MAVSDK (mavsdk-grpc 4.0.5): its mavsdk_server (started by the script,
/// gRPC on a port it picks, `udpout` to the vehicle) connects to the
/// ArduCopter defaults (streams off, ArduPilot's boot), sets telemetry
/// rates as a MAVSDK user with ArduPilot must, sees `is_armable` and
/// `health_all_ok`, ON_GROUND / not in air, uploads a mission with
/// mission_raw, arms and takes off (refused until the EKF uses GPS, as on
/// the reference binary, so retried), flies the mission and lands at its
/// LAND item. The same script passes against the reference ArduCopter.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_sees_armable_and_landed_state_and_flies_a_mission() {
    let python = venv_bin("python");
    let server = venv_path("lib/python3.11/site-packages/mavsdk_grpc/bin/mavsdk_server");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop_mavsdk.py");
    let mut cfg = FleetConfig::grid(1, 10.0); // the ArduCopter defaults
    // 10x: the ~35 s boot in 3.5 s; MAVSDK's command timeouts are wall
    // time, so not much faster.
    cfg.speedup = 10.0;
    cfg.truth_hz = 10.0;
    let fleet = Fleet::start(cfg).await.unwrap();
    let port = fleet.vehicles()[0].addr.port();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(python)
            .arg(script)
            .arg(server)
            .arg(port.to_string())
            .arg("50") // the script's own deadline, wall seconds
            .output()
    })
    .await
    .unwrap()
    .expect("run python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let history = fleet.truth_history();
    let now = fleet.truth();
    fleet.shutdown().await.unwrap();
    assert!(
        out.status.success() && stdout.lines().any(|l| l == "OK"),
        "MAVSDK script failed:\n{stdout}\n{stderr}"
    );
    // MAVSDK's view, step by step, in order.
    let steps = [
        "armable global=True home=True local=True",
        "health_all_ok",
        "on_ground",
        "uploaded 5",
        "armed, taking off",
        "in_air",
        "mission started",
        "landing item",
        "landing",
        "landed",
    ];
    let events: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("EVENT "))
        .collect();
    let mut at = 0;
    for s in steps {
        let i = events[at..]
            .iter()
            .position(|e| {
                // "  2.03 armable …": the wall time, then what happened.
                e.trim_start()
                    .split_once(' ')
                    .is_some_and(|(_, what)| what.starts_with(s))
            })
            .unwrap_or_else(|| panic!("no {s:?} after {:?} in\n{stdout}", events.get(at)));
        at += i + 1;
    }
    // The SITL's view: armable only after ArduCopter's boot, flew to 10 m,
    // landed 30 m N / 30 m E of the start, disarmed.
    let v = &now[0];
    assert!(v.landed && !v.armed, "{v:?}");
    assert!(
        (v.pos_enu_m[0] - 30.0).abs() < 1.0 && (v.pos_enu_m[1] - 30.0).abs() < 1.0,
        "landed at {:?}",
        v.pos_enu_m
    );
    let top_m = history
        .iter()
        .map(|t| t.pos_enu_m[2])
        .fold(f64::MIN, f64::max);
    assert!(
        (top_m - 10.0).abs() < 1.0,
        "highest {top_m} m, not the 10 m take-off"
    );
    let first_airborne_s = history
        .iter()
        .find(|t| !t.landed)
        .map(|t| t.time_s)
        .expect("never left the ground");
    assert!(
        first_airborne_s >= mavdock_sitl::boot::BootTimes::arducopter(10.0).ekf_gps_s,
        "took off at {first_airborne_s} s, before the EKF used GPS"
    );
    assert!(
        history.iter().any(|t| t.mission_seq == 4 && !t.landed),
        "the LAND item was never flown"
    );
}

/// MAVSDK's parameter download (`param.get_all_params()`): mavsdk_server
/// 4.0.5 has no MAVLink FTP parameter download (MAVProxy's path, tested
/// above), so it lists them with PARAM_REQUEST_LIST. It gets every
/// parameter the vehicle has, with the value the vehicle holds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_downloads_every_parameter() {
    let python = venv_bin("python");
    let server = venv_path("lib/python3.11/site-packages/mavsdk_grpc/bin/mavsdk_server");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop_mavsdk.py");
    let mut cfg = FleetConfig::grid(1, 10.0);
    cfg.speedup = 10.0;
    let fleet = Fleet::start(cfg).await.unwrap();
    let port = fleet.vehicles()[0].addr.port();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(python)
            .arg(script)
            .arg(server)
            .arg(port.to_string())
            .arg("40")
            .arg("params")
            .output()
    })
    .await
    .unwrap()
    .expect("run python");
    fleet.shutdown().await.unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.lines().any(|l| l == "OK"),
        "MAVSDK script failed:\n{stdout}\n{stderr}"
    );
    // "EVENT  1.23 params N SIM_SPEEDUP=V in T s"
    let line = stdout
        .lines()
        .find_map(|l| l.split_once(" params ").map(|(_, rest)| rest))
        .unwrap_or_else(|| panic!("no params line in\n{stdout}"));
    let mut words = line.split_whitespace();
    let count: usize = words.next().and_then(|w| w.parse().ok()).expect("count");
    let speedup: f64 = words
        .next()
        .and_then(|w| w.strip_prefix("SIM_SPEEDUP="))
        .and_then(|v| v.parse().ok())
        .expect("SIM_SPEEDUP");
    assert_eq!(count, mavdock_sitl::params::TABLE.len(), "{stdout}");
    assert_eq!(speedup, 10.0, "{stdout}");
}
