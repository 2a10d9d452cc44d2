//! The bridge from snapshot to every MISSION_ACK (issue 6: "snapshot to all
//! missions acknowledged for 20 and 100 vehicles over loopback; target: 100
//! vehicles under 1 s").
//!
//! The SITL runs in-process in real time (speed-up 1, default telemetry),
//! landed at the cells of the seeded `feasible-100` scenario (the 20-vehicle
//! fleet is its sysids 1..=20); the link hub listens on `udpin:127.0.0.1:0`.
//! One iteration is `bridge::run::plan_and_upload`, the code `mavdock run`
//! runs: snapshot from telemetry, Level 2 + P2, Level 1 + P1 certificate,
//! Level 0 missions, concurrent upload until every vehicle has acknowledged.
//! The mission altitude alternates between iterations, so every vehicle
//! stores a new mission each time; after the runs every vehicle's mission is
//! downloaded and checked against the last upload.
//!
//! Baselines in the same run, on the same fleet: planning alone (`mavdock
//! plan`'s path: Level 2 + Level 1 + P1 on the configured cells, no link)
//! and the upload alone (the same missions through `Hub::upload_fleet`, the
//! call the bridge's upload makes). Printed at the end: mean times from
//! criterion's own samples and the ratios.
//!
//!     cargo bench -p mavdock --bench bridge

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode};
use mavdock::bridge::demo::{DemoOptions, sitl_config};
use mavdock::bridge::monitor::Clocks;
use mavdock::bridge::run::{Planned, RunOptions, plan_and_upload};
use mavdock::config::Config;
use mavdock::geo::LocalFrame;
use mavdock::hierarchy::discrete;
use mavdock::link::{Hub, LinkSettings, UploadOptions};
use mavdock::mission::Mission;
use mavdock::planner::plan_level1;
use mavdock_sitl::Fleet;

/// Mission altitudes, alternated so each upload replaces what is stored.
const ALTS_M: [f64; 2] = [20.0, 20.5];

struct Setup {
    rt: tokio::runtime::Runtime,
    hub: Hub,
    /// The vehicles' telemetry clocks (the shared start T is chosen on them).
    clocks: Clocks,
    fleet: Option<Fleet>,
    cfg: Config,
    frame: LocalFrame,
    sysids: Vec<u8>,
    /// Uploads so far (picks the altitude).
    uploads: Cell<usize>,
    /// The missions of the last upload.
    last: RefCell<Vec<(u8, Mission)>>,
}

/// `feasible-100`'s first `n` vehicles, with the hub on loopback.
fn config(n: usize) -> Config {
    let mut cfg = Config::load(None, Some("feasible-100")).unwrap();
    cfg.vehicles.retain(|v| v.sysid as usize <= n);
    assert_eq!(cfg.vehicles.len(), n);
    cfg.link = LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        ..cfg.link.clone()
    };
    // Snapshot to acknowledged missions: the vehicles stay on the ground.
    cfg.mission.takeoff = false;
    cfg
}

fn setup(n: usize) -> Setup {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let cfg = config(n);
    let sysids: Vec<u8> = cfg.mavlink_sysids("the bridge bench").unwrap();
    let (hub, clocks, fleet) = rt.block_on(async {
        let hub = Hub::open(cfg.link.clone()).await.unwrap();
        let clocks = Clocks::spawn(&hub);
        // Real time: the fleet's telemetry load is what a real one sends.
        let opts = DemoOptions {
            speedup: 1.0,
            ..DemoOptions::default()
        };
        let mut fc = sitl_config(&cfg, &opts).unwrap();
        fc.gcs = hub.local_addr(0);
        let fleet = Fleet::start(fc).await.unwrap();
        // Ready as for `run`: a HEARTBEAT and a GPS position (not 0, 0).
        let deadline = Instant::now() + Duration::from_secs(30);
        for &s in &sysids {
            while !hub.vehicle(s).is_some_and(|v| {
                v.heartbeat.is_some() && v.global.is_some_and(|g| g.lat_deg != 0.0)
            }) {
                assert!(Instant::now() < deadline, "vehicle {s} not ready");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        (hub, clocks, fleet)
    });
    let frame = LocalFrame::new(cfg.terminal.geo()).unwrap();
    Setup {
        rt,
        hub,
        clocks,
        fleet: Some(fleet),
        cfg,
        frame,
        sysids,
        uploads: Cell::new(0),
        last: RefCell::new(Vec::new()),
    }
}

/// The config of the next upload (the other altitude).
fn next_cfg(s: &Setup) -> Config {
    let k = s.uploads.get();
    s.uploads.set(k + 1);
    let mut cfg = s.cfg.clone();
    cfg.mission.alt_m = ALTS_M[k % 2];
    cfg
}

/// One iteration: snapshot → plan → missions → every MISSION_ACK.
fn snapshot_to_acks(s: &Setup) {
    let cfg = next_cfg(s);
    let planned =
        s.rt.block_on(plan_and_upload(
            &cfg,
            &s.hub,
            &s.clocks,
            &s.sysids,
            &s.frame,
            &RunOptions::default(),
        ))
        .unwrap_or_else(|e| panic!("plan_and_upload: {e}"));
    match planned {
        Planned::Uploaded(up) => {
            assert_eq!(up.jobs.len(), s.sysids.len(), "every vehicle has a mission");
            *s.last.borrow_mut() = up.jobs;
        }
        Planned::Stopped(o) => panic!("nothing uploaded: {:?}", o.report.stopped),
    }
}

/// Baseline: Level 2 + Level 1 + P1 on the configured cells, no link.
fn plan_only(s: &Setup) {
    let plan = discrete::plan(&s.cfg.fleet().unwrap(), s.cfg.plan.policy).unwrap();
    assert!(plan.unplanned.is_empty());
    // Vehicles at rest in their cell centres, as `mavdock plan` assumes.
    let at_rest = std::collections::HashMap::new();
    let (_, level1) = plan_level1(&s.cfg, &plan, &at_rest).unwrap().unwrap();
    assert!(level1.p1.holds());
    std::hint::black_box(level1);
}

/// Baseline: the upload alone, with the bridge's upload options.
fn upload_only(s: &Setup, jobs: &[Vec<(u8, Mission)>; 2]) {
    let cfg = next_cfg(s);
    let jobs = jobs[(s.uploads.get() - 1) % 2].clone();
    let options = UploadOptions {
        verify: cfg.mission.verify_upload,
        wait_vehicle_s: cfg.mission.wait_fleet_s,
        ..UploadOptions::default()
    };
    // upload_fleet spawns its tasks: call it inside the runtime.
    let results =
        s.rt.block_on(async { s.hub.upload_fleet(jobs.clone(), options).finish().await });
    assert_eq!(results.len(), s.sysids.len());
    for (sysid, r) in results {
        r.unwrap_or_else(|e| panic!("upload to {sysid}: {e}"));
    }
    *s.last.borrow_mut() = jobs;
}

/// Every vehicle holds the mission of the last upload (so each iteration
/// really replaced it).
fn check_stored(s: &Setup) {
    let last = s.last.borrow();
    s.rt.block_on(async {
        for (sysid, sent) in last.iter() {
            let got = s
                .hub
                .download(*sysid, Duration::from_secs(5), None)
                .await
                .unwrap_or_else(|e| panic!("download from {sysid}: {e}"));
            let shape = |m: &Mission| -> Vec<(u16, f32)> {
                m.items.iter().map(|i| (i.command, i.z)).collect()
            };
            assert_eq!(shape(&got), shape(sent), "vehicle {sysid}'s stored mission");
        }
    });
}

fn shutdown(mut s: Setup) {
    if let Some(f) = s.fleet.take() {
        s.rt.block_on(f.shutdown()).unwrap();
    }
}

/// Mean time per iteration over every iteration criterion ran.
#[derive(Default)]
struct Mean {
    total: Duration,
    iters: u64,
}

impl Mean {
    /// None if criterion's filter skipped it.
    fn s(&self) -> Option<f64> {
        (self.iters > 0).then(|| self.total.as_secs_f64() / self.iters as f64)
    }
}

fn timed(acc: &RefCell<Mean>, iters: u64, f: impl Fn()) -> Duration {
    let t = Instant::now();
    for _ in 0..iters {
        f();
    }
    let d = t.elapsed();
    let mut m = acc.borrow_mut();
    m.total += d;
    m.iters += iters;
    d
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let mut rows = Vec::new();
    for n in [20usize, 100] {
        let s = setup(n);
        // Two mission sets (one per altitude) for the upload baseline.
        snapshot_to_acks(&s);
        let a = s.last.borrow().clone();
        snapshot_to_acks(&s);
        let b = s.last.borrow().clone();
        // Uploads 0 and 1 went at ALTS_M[0] and ALTS_M[1].
        let jobs = [a, b];
        let items: usize = jobs[0].iter().map(|(_, m)| m.items.len()).sum();
        let (full, plan, upload) = (
            RefCell::new(Mean::default()),
            RefCell::new(Mean::default()),
            RefCell::new(Mean::default()),
        );
        {
            let mut g = c.benchmark_group(format!("bridge_{n}_vehicles"));
            g.sample_size(10).sampling_mode(SamplingMode::Flat);
            g.bench_function("snapshot_to_acks", |bch| {
                bch.iter_custom(|k| timed(&full, k, || snapshot_to_acks(&s)))
            });
            g.bench_function("plan_only", |bch| {
                bch.iter_custom(|k| timed(&plan, k, || plan_only(&s)))
            });
            g.bench_function("upload_only", |bch| {
                bch.iter_custom(|k| timed(&upload, k, || upload_only(&s, &jobs)))
            });
            g.finish();
        }
        check_stored(&s);
        // Ratios only from a complete set (a filter may skip some).
        if let (Some(f), Some(p), Some(u)) =
            (full.borrow().s(), plan.borrow().s(), upload.borrow().s())
        {
            rows.push((n, items, f, p, u));
        }
        shutdown(s);
    }
    c.final_summary();
    for &(n, items, full, plan, upload) in &rows {
        println!(
            "bridge, {n} vehicles ({items} mission items): snapshot to all acks {full:.3} s; \
             planning alone {plan:.3} s (full/plan {:.2}x); upload alone {upload:.3} s \
             (full/upload {:.2}x); plan + upload {:.3} s",
            full / plan,
            full / upload,
            plan + upload
        );
    }
    if let [(20, _, t20, _, _), (100, _, t100, _, _)] = rows[..] {
        println!(
            "bridge, 100 vs 20 vehicles: {:.2}x; target 100 vehicles under 1 s: {}",
            t100 / t20,
            if t100 < 1.0 { "met" } else { "missed" }
        );
    }
}
