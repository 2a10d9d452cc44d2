//! Mission upload time for 100 items to 1 and to 20 vehicles in parallel
//! through one `udpin` socket, against the SITL over loopback UDP (no loss).
//!
//! Two link models: bare loopback (microsecond round trips, so the transfer
//! is CPU-bound and 20 vehicles cost about 20x the work on a 2-core box),
//! and a radio-like link with 5 ms one-way latency (the SITL's own link
//! model, speed-up 1), where the transfer is latency-bound and parallel
//! uploads should overlap (target: 20 vehicles within 2x of one).
//!
//! Run: `cargo bench -p mavdock --bench mission_upload`. Prints criterion's
//! figures and, per link model, the ratio of the 20-vehicle time to the
//! 1-vehicle time measured in the same run.

use std::time::{Duration, Instant};

use criterion::Criterion;
use mavdock::link::settings::MissionTransferSettings;
use mavdock::link::{Hub, LinkSettings, UploadOptions};
use mavdock::mission::{Mission, MissionItem};
use mavdock_sitl::{Fleet, FleetConfig, LinkFaults};

const ITEMS: usize = 100;

struct Setup {
    rt: tokio::runtime::Runtime,
    hub: Hub,
    fleet: Option<Fleet>,
    mission: Mission,
    n: u8,
}

fn setup(n: usize, latency_s: f64) -> Setup {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (hub, fleet, mission) = rt.block_on(async {
        let hub = Hub::open(LinkSettings {
            endpoints: vec!["udpin:127.0.0.1:0".into()],
            message_rates_hz: Default::default(),
            mission: MissionTransferSettings {
                ack_timeout_s: 0.1,
                item_timeout_s: 0.05,
                retries: 40,
                upload_attempts: 3,
            },
            ..LinkSettings::default()
        })
        .await
        .unwrap();
        let mut cfg = FleetConfig::grid(n, 5.0).simplified();
        cfg.gcs = hub.local_addr(0);
        // Latency is in simulation time: run the radio model in real time.
        cfg.speedup = if latency_s > 0.0 { 1.0 } else { 20.0 };
        cfg.telemetry_hz = 1.0;
        cfg.faults = LinkFaults {
            latency_s,
            ..LinkFaults::default()
        };
        let origin = cfg.origin;
        let fleet = Fleet::start(cfg).await.unwrap();
        for v in 1..=n as u8 {
            hub.wait_for_vehicle(v, Duration::from_secs(10))
                .await
                .unwrap();
        }
        let mission = Mission {
            home: None,
            items: (0..ITEMS)
                .map(|i| {
                    MissionItem::waypoint(origin.lat_deg + i as f64 * 2e-6, origin.lon_deg, 10.0)
                })
                .collect(),
        };
        (hub, fleet, mission)
    });
    Setup {
        rt,
        hub,
        fleet: Some(fleet),
        mission,
        n: n as u8,
    }
}

fn upload_all(s: &Setup) {
    s.rt.block_on(async {
        let mut set = tokio::task::JoinSet::new();
        for v in 1..=s.n {
            let hub = s.hub.clone();
            let m = s.mission.clone();
            set.spawn(async move { hub.upload(v, &m, UploadOptions::default(), None).await });
        }
        while let Some(r) = set.join_next().await {
            r.unwrap().unwrap();
        }
    });
}

fn shutdown(mut s: Setup) {
    if let Some(f) = s.fleet.take() {
        s.rt.block_on(f.shutdown()).unwrap();
    }
}

fn mean_s(s: &Setup, runs: u32) -> f64 {
    let t = Instant::now();
    for _ in 0..runs {
        upload_all(s);
    }
    t.elapsed().as_secs_f64() / f64::from(runs)
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let mut ratios = Vec::new();
    for (name, latency_s) in [("loopback", 0.0), ("latency_5ms", 0.005)] {
        let one = setup(1, latency_s);
        let twenty = setup(20, latency_s);
        {
            let mut g = c.benchmark_group(format!("mission_upload_100_items_{name}"));
            g.sample_size(10);
            g.bench_function("1_vehicle", |b| b.iter(|| upload_all(&one)));
            g.bench_function("20_vehicles_parallel", |b| b.iter(|| upload_all(&twenty)));
            g.finish();
        }
        let runs = if latency_s > 0.0 { 2 } else { 10 };
        let t1 = mean_s(&one, runs);
        let t20 = mean_s(&twenty, runs);
        ratios.push((name, t1, t20));
        shutdown(one);
        shutdown(twenty);
    }
    c.final_summary();
    for (name, t1, t20) in ratios {
        println!(
            "mission upload, 100 items, {name}: 1 vehicle {:.4} s, 20 vehicles in parallel {:.4} s, ratio {:.2}x",
            t1,
            t20,
            t20 / t1
        );
    }
}
