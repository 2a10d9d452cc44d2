//! Simulation throughput: vehicles flying missions at 50 Hz physics with the
//! default telemetry (10 Hz position streams) encoded to MAVLink 2 frames, as
//! the fleet does before the socket send. One simulated second per iteration,
//! single-threaded, so `1 s / time` is the speed-up one core sustains.
//!
//! Baseline in the same run: the same vehicles with physics and autopilot only
//! (no telemetry encoding), to show what the encoding costs.
//!
//!     cargo bench -p mavdock-sitl --bench fleet

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use mavdock_sitl::fleet::{build_vehicles, encode};
use mavdock_sitl::vehicle::Vehicle;
use mavdock_sitl::{FleetConfig, LocalFrame, MissionItem, VehicleConfig};

/// `n` vehicles hovering at 20 m on a 10 m grid, each flying a 4-leg mission.
fn fleet(n: usize) -> (FleetConfig, Vec<Vehicle>) {
    let mut cfg = FleetConfig::default();
    let f = LocalFrame::new(cfg.origin);
    let side = (n as f64).sqrt().ceil() as usize;
    for i in 0..n {
        let (e, no) = ((i % side) as f64 * 10.0, (i / side) as f64 * 10.0);
        let mut v = VehicleConfig::at_enu((i + 1) as u8, e, no);
        v.start_alt_m = 20.0;
        let wp = |de: f64, dn: f64| {
            let g = f.to_geo([e + de, no + dn, 0.0]);
            MissionItem::waypoint(g.lat_deg, g.lon_deg, 20.0)
        };
        v.mission = vec![
            wp(0.0, 0.0),
            MissionItem::change_speed(8.0),
            wp(200.0, 0.0),
            wp(200.0, 200.0),
            wp(0.0, 200.0),
            wp(0.0, 0.0),
        ];
        v.start_mission = true;
        cfg.vehicles.push(v);
    }
    let vs = build_vehicles(&cfg);
    (cfg, vs)
}

const STEP_US: u64 = 20_000; // 50 Hz
const START_US: u64 = 5_000_000; // past boot transients

fn sim_one_second(
    vs: &mut [Vehicle],
    encode_telemetry: bool,
    buf: &mut Vec<u8>,
    seq: &mut u8,
) -> usize {
    let mut bytes = 0;
    for k in 1..=50 {
        let now = START_US + k * STEP_US;
        for v in vs.iter_mut() {
            v.step(now, STEP_US as f64 * 1e-6);
            let sysid = v.sysid();
            if encode_telemetry {
                for m in v.drain_outbox() {
                    buf.clear();
                    encode(sysid, seq, &m, buf);
                    bytes += buf.len();
                }
            } else {
                v.drain_outbox().for_each(drop);
            }
        }
    }
    bytes
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("sim_1s");
    g.sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for n in [10usize, 100] {
        for (name, encode_telemetry) in [("physics_only", false), ("physics_telemetry", true)] {
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, &n| {
                b.iter_batched(
                    || fleet(n).1,
                    |mut vs| {
                        let (mut buf, mut seq) = (Vec::with_capacity(300), 0u8);
                        black_box(sim_one_second(
                            &mut vs,
                            encode_telemetry,
                            &mut buf,
                            &mut seq,
                        ))
                    },
                    BatchSize::LargeInput,
                )
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
