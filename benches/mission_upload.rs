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
//! timers): upload, upload with verify, download, and MAVSDK's upload to
//! the same vehicle; medians over `MISSION_UPLOAD_SEEDS` seeds (3) of
//! `MISSION_UPLOAD_ITEMS` items (100), each transfer given up (a failure)
//! after `MISSION_UPLOAD_ATTEMPT_S` seconds (120).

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
        match self.answer() {
            Ok(d) => d,
            Err((_, why)) => panic!("MAVSDK upload failed: {why}"),
        }
    }

    /// One upload given up after `limit`: the time, or the time and why.
    fn upload_within(
        &mut self,
        stored: usize,
        limit: Duration,
    ) -> Result<Duration, (Duration, String)> {
        writeln!(self.stdin, "upload {stored} {}", limit.as_secs_f64()).expect("script stdin");
        self.answer()
    }

    fn answer(&mut self) -> Result<Duration, (Duration, String)> {
        let mut line = String::new();
        self.stdout.read_line(&mut line).expect("script stdout");
        let secs = |w: Option<&str>| -> Duration {
            let s: f64 = w
                .and_then(|w| w.parse().ok())
                .unwrap_or_else(|| panic!("MAVSDK script answered {line:?}"));
            Duration::from_secs_f64(s)
        };
        let mut words = line.split_whitespace();
        match words.next() {
            Some("fail") => {
                let d = secs(words.next());
                Err((d, words.collect::<Vec<_>>().join(" ")))
            }
            w => Ok(secs(w)),
        }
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

/// One timed transfer of the lossy mode: its time, or a failure (an
/// error, or no result within the attempt limit).
struct Attempt {
    secs: f64,
    ok: bool,
}

fn summary(name: &str, loss: f64, items: usize, runs: &[Attempt]) -> String {
    let mut ok: Vec<f64> = runs.iter().filter(|a| a.ok).map(|a| a.secs).collect();
    ok.sort_by(f64::total_cmp);
    let failed = runs.len() - ok.len();
    if ok.is_empty() {
        return format!(
            "{items} items at {:.0} % loss, {name}: every one of {} failed",
            loss * 100.0,
            runs.len()
        );
    }
    format!(
        "{items} items at {:.0} % loss, {name}: median {:.2} s of {} done (min {:.2}, max {:.2}), {failed} failed",
        loss * 100.0,
        ok[ok.len() / 2],
        ok.len(),
        ok[0],
        ok[ok.len() - 1],
    )
}

/// `MISSION_UPLOAD_LOSS`: upload, verified upload and download of
/// `MISSION_UPLOAD_ITEMS` (100) items at that loss, default settings, and
/// MAVSDK's upload to the same vehicle (venv present); medians over
/// `MISSION_UPLOAD_SEEDS` (3) seeds. Each transfer is given up after
/// `MISSION_UPLOAD_ATTEMPT_S` (120) seconds, counted as a failure.
fn lossy(loss: f64) {
    let env = |name: &str, default: f64| -> f64 {
        std::env::var(name)
            .map(|v| v.parse().unwrap_or_else(|_| panic!("{name}: a number")))
            .unwrap_or(default)
    };
    let seeds = env("MISSION_UPLOAD_SEEDS", 3.0) as u64;
    let items = env("MISSION_UPLOAD_ITEMS", 100.0) as usize;
    let limit = Duration::from_secs_f64(env("MISSION_UPLOAD_ATTEMPT_S", 120.0));
    let names = [
        "mavdock upload",
        "mavdock upload --verify",
        "mavdock download",
        "MAVSDK upload",
    ];
    let mut runs: [Vec<Attempt>; 4] = Default::default();
    let mut missing = None;
    for seed in 1..=seeds {
        let (mut s, why) = setup_with(1, true, loss, seed);
        if why.is_some() {
            missing = why;
        }
        let m = mission(s.origin, items);
        s.rt.block_on(async {
            for (k, verify) in [false, true].into_iter().enumerate() {
                let t = Instant::now();
                let opts = UploadOptions {
                    verify,
                    ..UploadOptions::default()
                };
                let r = tokio::time::timeout(limit, s.hub.upload(1, &m, opts, None)).await;
                let secs = t.elapsed().as_secs_f64();
                // Where the time goes: re-sends, attempts, the round trip,
                // the transfer and the read-back apart.
                let detail = match &r {
                    Ok(Ok(r)) => format!(
                        "{} items, {} item sends, {} re-sends, {} attempt(s), srtt {:?}, transfer {:.2} s, read-back {}",
                        r.items,
                        r.item_sends,
                        r.resends,
                        r.attempts,
                        r.srtt,
                        r.transfer.as_secs_f64(),
                        r.readback.map_or("none".into(), |b| format!(
                            "{:.2} s ({} re-requests, {} attempt(s))",
                            b.elapsed.as_secs_f64(),
                            b.resends,
                            b.attempts
                        )),
                    ),
                    Ok(Err(e)) => format!("failed: {e}"),
                    Err(_) => format!("no result within {limit:?}"),
                };
                println!("seed {seed} {}: {secs:.2} s, {detail}", names[k]);
                runs[k].push(Attempt {
                    secs,
                    ok: matches!(r, Ok(Ok(_))),
                });
            }
            let t = Instant::now();
            let r = tokio::time::timeout(
                limit,
                s.hub.download_reported(1, Duration::from_secs(5), None),
            )
            .await;
            let secs = t.elapsed().as_secs_f64();
            let detail = match &r {
                Ok(Ok((m, st))) => format!(
                    "{} items, {} re-requests, {} attempt(s), srtt {:?}",
                    m.items.len(),
                    st.resends,
                    st.attempts,
                    st.srtt
                ),
                Ok(Err(e)) => format!("failed: {e}"),
                Err(_) => format!("no result within {limit:?}"),
            };
            println!("seed {seed} {}: {secs:.2} s, {detail}", names[2]);
            runs[2].push(Attempt {
                secs,
                ok: matches!(r, Ok(Ok(_))),
            });
        });
        if let Some(k) = s.mavsdk.as_mut() {
            // The home slot: what MAVSDK uploads is what mavdock stores.
            let (secs, ok, detail) = match k.upload_within(items + 1, limit) {
                Ok(d) => (d.as_secs_f64(), true, String::new()),
                Err((d, why)) => (d.as_secs_f64(), false, format!(", failed: {why}")),
            };
            println!("seed {seed} {}: {secs:.2} s{detail}", names[3]);
            runs[3].push(Attempt { secs, ok });
        }
        shutdown(s);
    }
    for (name, r) in names.iter().zip(&runs) {
        if !r.is_empty() {
            println!("{}", summary(name, loss, items, r));
        }
    }
    let med = |r: &[Attempt]| {
        let mut ok: Vec<f64> = r.iter().filter(|a| a.ok).map(|a| a.secs).collect();
        ok.sort_by(f64::total_cmp);
        ok.get(ok.len() / 2).copied()
    };
    if let (Some(ours), Some(theirs)) = (med(&runs[0]), med(&runs[3])) {
        println!(
            "upload at {:.0} % loss: MAVSDK/mavdock = {:.2}x (medians, same vehicles)",
            loss * 100.0,
            theirs / ours
        );
    }
    if let Some(why) = missing {
        println!("MAVSDK side not run ({why}): mavdock alone");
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
