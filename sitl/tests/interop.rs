//! Interop with independent peers from the workspace virtualenv: pymavlink
//! flies a full mission cycle, MAVProxy connects and reads parameters.
//! Fails (never skips) when `.venv` is missing.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavdock_sitl::{Fleet, FleetConfig};

fn venv_bin(name: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let p = root.join(".venv/bin").join(name);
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavproxy_connects_and_reads_parameters() {
    let mavproxy = venv_bin("mavproxy.py");
    let python = venv_bin("python");
    let mut cfg = FleetConfig::grid(1, 10.0); // the ArduCopter defaults: streams off, FTP NAKed
    cfg.speedup = 5.0;
    let fleet = Fleet::start(cfg).await.unwrap();
    let port = fleet.vehicles()[0].addr.port();
    let state = std::env::temp_dir().join(format!("mavdock-sitl-mavproxy-{}", std::process::id()));
    let received = format!("Received {} parameters", mavdock_sitl::params::TABLE.len());
    let expect = received.clone();
    let lines = tokio::task::spawn_blocking(move || {
        let mut child = Command::new(python)
            .arg(mavproxy)
            .arg(format!("--master=udpout:127.0.0.1:{port}"))
            .args([
                "--daemon",
                "--non-interactive",
                "--default-modules=link,param,mode",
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
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut seen = Vec::new();
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match rx.recv_timeout(left) {
                Ok(l) => {
                    let done = l.contains(&received);
                    seen.push(l);
                    if done {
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
    let all = lines.join("\n");
    assert!(all.contains("online system 1"), "MAVProxy output:\n{all}");
    assert!(all.contains(&expect), "MAVProxy output:\n{all}");
}
