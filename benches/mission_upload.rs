//! Mission upload, mavdock against MAVSDK, to the same SITL vehicles in one
//! run: 100 and 500 mission items (101 and 501 stored with the home slot)
//! to 1 vehicle and to 20 vehicles at once, over loopback UDP, no loss.
//!
//! The SITL runs on a runtime of its own (its own thread, as a separate
//! `mavdock-sitl` process would), the hub on a 2-worker runtime as the
//! CLI's. MAVSDK is driven by `benches/mavsdk_upload.py` (mavsdk-grpc's
//! `mavsdk_server`, one per vehicle, from the `.venv` of the README), which
//! times `mission_raw.upload_mission` alone; the mavdock side times
//! `Hub::upload` alone: the same statistic, the transfer from the first
//! call to the last vehicle's result, connection set-up excluded.
//!
//! Run: `cargo bench -p mavdock --bench mission_upload`. Prints criterion's
//! figures for both and, per case, the medians of 7 interleaved runs
//! (mavdock, MAVSDK, mavdock, ...) and their ratio. Without the venv the
//! mavdock side runs alone and says so. `MISSION_UPLOAD_CASE=20x100` (vehicles
//! x items) runs that case's interleaved runs alone, without criterion (for
//! profiling, e.g. under `strace -f`). `MISSION_UPLOAD_LOSS=0.3` instead
//! times 100-item transfers with the CLI's default settings to one vehicle
//! losing that share of packets each way (seeded, real-time vehicle
//! timers): upload, upload with verify, download; medians over
//! `MISSION_UPLOAD_SEEDS` seeds (5).

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use criterion::Criterion;
use mavdock::link::{Hub, LinkSettings, UploadOptions};
use mavdock::mission::{Mission, MissionItem};
use mavdock_sitl::{Fleet, FleetConfig};

/// Interleaved runs per side for the printed medians and ratios.
const RATIO_RUNS: usize = 7;

struct Setup {
    sitl_rt: tokio::runtime::Runtime,
    rt: tokio::runtime::Runtime,
    hub: Hub,
    fleet: Option<Fleet>,
    origin: (f64, f64),
    n: u8,
    mavsdk: Option<Mavsdk>,
}

/// The MAVSDK driver script, connected to every vehicle of a setup.
struct Mavsdk {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Mavsdk {
    /// `None` (and why) when the venv or the server is missing or fails.
    fn start(origin: (f64, f64), addrs: &[String]) -> Result<Self, String> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let py = root.join(".venv/bin/python");
        let server = root.join(".venv/lib/python3.11/site-packages/mavsdk_grpc/bin/mavsdk_server");
        for p in [&py, &server] {
            if !p.exists() {
                return Err(format!("{} not found", p.display()));
            }
        }
        let mut child = Command::new(py)
            .arg(root.join("benches/mavsdk_upload.py"))
            .arg(origin.0.to_string())
            .arg(origin.1.to_string())
            .args(addrs)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start the MAVSDK script: {e}"))?;
        let stdin = child.stdin.take().expect("piped");
        let mut stdout = BufReader::new(child.stdout.take().expect("piped"));
        let mut line = String::new();
        stdout.read_line(&mut line).map_err(|e| e.to_string())?;
        if line.trim() != "ready" {
            let _ = child.kill();
            return Err(format!("the MAVSDK script said {line:?} instead of ready"));
        }
        Ok(Self {
            child,
            stdin,
            stdout,
        })
    }

    /// One upload of `stored` items to every vehicle: MAVSDK's own timing.
    fn upload(&mut self, stored: usize) -> Duration {
        writeln!(self.stdin, "upload {stored}").expect("script stdin");
        let mut line = String::new();
        self.stdout.read_line(&mut line).expect("script stdout");
        let s: f64 = line
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("MAVSDK script answered {line:?}"));
        Duration::from_secs_f64(s)
    }
}

impl Drop for Mavsdk {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
    }
}

fn setup(n: usize, with_mavsdk: bool) -> (Setup, Option<String>) {
    setup_with(n, with_mavsdk, 0.0, 1)
}

fn setup_with(n: usize, with_mavsdk: bool, loss: f64, seed: u64) -> (Setup, Option<String>) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let sitl_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let hub = rt.block_on(async {
        Hub::open(LinkSettings {
            endpoints: vec!["udpin:127.0.0.1:0".into()],
            message_rates_hz: Default::default(),
            ..LinkSettings::default()
        })
        .await
        .unwrap()
    });
    let mut cfg = FleetConfig::grid(n, 5.0).simplified();
    cfg.gcs = hub.local_addr(0);
    cfg.speedup = 1.0;
    cfg.telemetry_hz = 1.0;
    cfg.physics_hz = 10.0;
    cfg.seed = seed;
    cfg.faults.loss = loss;
    let origin = (cfg.origin.lat_deg, cfg.origin.lon_deg);
    let fleet = sitl_rt.block_on(Fleet::start(cfg)).unwrap();
    let addrs: Vec<String> = fleet
        .vehicles()
        .iter()
        .map(|v| v.addr.to_string())
        .collect();
    rt.block_on(async {
        for v in 1..=n as u8 {
            hub.wait_for_vehicle(v, Duration::from_secs(10))
                .await
                .unwrap();
        }
    });
    let (mavsdk, why) = if with_mavsdk {
        match Mavsdk::start(origin, &addrs) {
            Ok(m) => (Some(m), None),
            Err(e) => (None, Some(e)),
        }
    } else {
        (None, None)
    };
    (
        Setup {
            sitl_rt,
            rt,
            hub,
            fleet: Some(fleet),
            origin,
            n: n as u8,
            mavsdk,
        },
        why,
    )
}

fn mission(origin: (f64, f64), items: usize) -> Mission {
    Mission {
        home: None,
        items: (0..items)
            .map(|i| MissionItem::waypoint(origin.0 + i as f64 * 2e-6, origin.1, 10.0))
            .collect(),
    }
}

/// One upload of `m` to every vehicle at once, timed from the first call
/// to the last result.
fn mavdock_upload(s: &Setup, m: &Mission) -> Duration {
    s.rt.block_on(async {
        let t = Instant::now();
        let mut set = tokio::task::JoinSet::new();
        for v in 1..=s.n {
            let hub = s.hub.clone();
            let m = m.clone();
            set.spawn(async move { hub.upload(v, &m, UploadOptions::default(), None).await });
        }
        while let Some(r) = set.join_next().await {
            r.unwrap().unwrap();
        }
        t.elapsed()
    })
}

fn shutdown(mut s: Setup) {
    s.mavsdk = None;
    if let Some(f) = s.fleet.take() {
        s.sitl_rt.block_on(f.shutdown()).unwrap();
    }
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// `MISSION_UPLOAD_LOSS`: upload, verified upload and download of 100
/// items at that loss, default settings; medians of 5 seeds.
fn lossy(loss: f64) {
    let mut times: [Vec<Duration>; 3] = Default::default();
    let seeds: u64 = std::env::var("MISSION_UPLOAD_SEEDS")
        .map(|v| v.parse().expect("MISSION_UPLOAD_SEEDS: a count"))
        .unwrap_or(5);
    for seed in 1..=seeds {
        let (s, _) = setup_with(1, false, loss, seed);
        let m = mission(s.origin, 100);
        s.rt.block_on(async {
            for (k, verify) in [false, true].into_iter().enumerate() {
                let t = Instant::now();
                let opts = UploadOptions {
                    verify,
                    ..UploadOptions::default()
                };
                let r = s.hub.upload(1, &m, opts, None).await;
                times[k].push(t.elapsed());
                println!(
                    "seed {seed} upload verify={verify}: {:?} in {:?}",
                    r.map(|r| r.items),
                    t.elapsed()
                );
            }
            let t = Instant::now();
            let r = s.hub.download(1, Duration::from_secs(5), None).await;
            times[2].push(t.elapsed());
            println!(
                "seed {seed} download: {:?} in {:?}",
                r.map(|m| m.items.len()),
                t.elapsed()
            );
        });
        shutdown(s);
    }
    for (name, t) in ["upload", "upload --verify", "download"].iter().zip(times) {
        println!(
            "100 items at {:.0} % loss, {name}: median {:.2} s of {seeds} (min {:.2}, max {:.2})",
            loss * 100.0,
            median(t.clone()).as_secs_f64(),
            t.iter().min().unwrap().as_secs_f64(),
            t.iter().max().unwrap().as_secs_f64()
        );
    }
}

fn main() {
    if let Ok(l) = std::env::var("MISSION_UPLOAD_LOSS") {
        lossy(l.parse().expect("MISSION_UPLOAD_LOSS: a probability"));
        return;
    }
    let mut c = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .configure_from_args();
    let mut lines = Vec::new();
    let mut missing = None;
    let only: Option<(usize, usize)> = std::env::var("MISSION_UPLOAD_CASE").ok().map(|v| {
        let (a, b) = v
            .split_once('x')
            .expect("MISSION_UPLOAD_CASE=VEHICLESxITEMS");
        (a.parse().expect("vehicles"), b.parse().expect("items"))
    });
    for vehicles in [1usize, 20] {
        if only.is_some_and(|(v, _)| v != vehicles) {
            continue;
        }
        let (mut s, why) = setup(vehicles, true);
        if let Some(why) = why {
            missing = Some(why);
        }
        for items in [100usize, 500] {
            if only.is_some_and(|(_, i)| i != items) {
                continue;
            }
            let m = mission(s.origin, items);
            // The home slot: what MAVSDK uploads is what mavdock stores.
            let stored = items + 1;
            if only.is_none() {
                let mut g =
                    c.benchmark_group(format!("mission_upload_{items}_items_{vehicles}_vehicles"));
                g.bench_function("mavdock", |b| {
                    b.iter_custom(|iters| (0..iters).map(|_| mavdock_upload(&s, &m)).sum())
                });
                if let Some(k) = s.mavsdk.as_mut() {
                    g.bench_function("mavsdk", |b| {
                        b.iter_custom(|iters| (0..iters).map(|_| k.upload(stored)).sum())
                    });
                }
                g.finish();
            }
            let (mut ours, mut theirs) = (Vec::new(), Vec::new());
            for _ in 0..RATIO_RUNS {
                ours.push(mavdock_upload(&s, &m));
                if let Some(k) = s.mavsdk.as_mut() {
                    theirs.push(k.upload(stored));
                }
            }
            let ours = median(ours).as_secs_f64();
            lines.push(if theirs.is_empty() {
                format!(
                    "mission upload, {items} items, {vehicles} vehicle(s): mavdock {ours:.4} s (median of {RATIO_RUNS})"
                )
            } else {
                let theirs = median(theirs).as_secs_f64();
                format!(
                    "mission upload, {items} items, {vehicles} vehicle(s): mavdock {ours:.4} s, MAVSDK {theirs:.4} s (medians of {RATIO_RUNS}, interleaved): MAVSDK/mavdock = {:.2}x",
                    theirs / ours
                )
            });
        }
        shutdown(s);
    }
    c.final_summary();
    if let Some(why) = missing {
        println!("MAVSDK side not run ({why}): mavdock alone");
    }
    for l in lines {
        println!("{l}");
    }
}
