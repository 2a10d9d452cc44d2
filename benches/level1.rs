//! Level 1 benchmarks: one vehicle (the exact monotone solve — the default
//! certified fast path, and clarabel alone — vs the unconstrained banded
//! smoothing spline of the same data, measured in the same run) and whole
//! fleets end to end (Level 2 + Level 1 + P1).
//!
//! Fleets: n distinct random cells within radius r of the terminal
//! (`fleets::random_fleet`, seeded), Level 2 under `hold`: 100 vehicles in
//! radius 20 and 1,000 in radius 60 (as Level 2's bench (c)). Docking 1,000
//! vehicles at four per step takes ≥ 250 steps, so long held paths are
//! inherent, not an artefact of the generator.
//!
//! Where the 1,000 fleet's time goes (see docs/performance.md, Fleets, and
//! `examples/fleet_phases.rs`, idle machine): Level 2 about 30 ms, the
//! per-vehicle solves about 115 ms and the shared separation (close pairs
//! and P1) about 100-140 ms: separation is now as large as the solves.
//!
//!     cargo bench -p mavdock --bench level1

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use mavdock::hierarchy::discrete::{self, Policy, Vehicle, fleets};
use mavdock::hierarchy::spline::{
    Constraints, EndCondition, Method, Params, Problem, solve, solve_conic, solve_fleet,
    solve_unconstrained,
};

/// A staircase geodesic of `n` waypoints toward the terminal with a few
/// holds (`fleets::staircase`).
fn path(n: usize, seed: u64) -> Problem {
    Problem::at_rest(
        fleets::staircase(n, seed)
            .iter()
            .map(|c| c.centre())
            .collect(),
    )
}

fn params() -> Params {
    Params {
        tau: 100.0,
        epsilon: 0.1,
        end: EndCondition::Dock,
        ramp_steps: 0.0,
    }
}

/// `params()` with acceleration ramps of a quarter step (`[spline] ramp_s`).
fn ramped() -> Params {
    Params {
        ramp_steps: 0.25,
        ..params()
    }
}

fn one_vehicle(c: &mut Criterion) {
    let mut g = c.benchmark_group("one_vehicle");
    g.sample_size(20);
    // 1,000 and 5,000 waypoints: the long held paths of the 10,000-vehicle
    // fleets (the cost per waypoint must not grow); clarabel and the ramped
    // program only up to 100.
    for n in [10usize, 25, 50, 100, 1000, 5000] {
        let problem = path(n, n as u64);
        let fast = solve(0, &problem, &params()).unwrap();
        eprintln!(
            "{n} waypoints: default path {:?}, objective {:.9}",
            fast.method, fast.objective
        );
        assert_eq!(fast.method, Method::Certified);
        g.bench_with_input(BenchmarkId::new("exact_monotone", n), &problem, |b, p| {
            b.iter(|| solve(0, p, &params()).unwrap())
        });
        g.bench_with_input(
            BenchmarkId::new("unconstrained_banded", n),
            &problem,
            |b, p| b.iter(|| solve_unconstrained(p, &params()).unwrap()),
        );
        if n > 100 {
            continue;
        }
        let conic = solve_conic(0, &problem, &params(), &Constraints::default()).unwrap();
        eprintln!(
            "{n} waypoints: clarabel alone {:.9} ({} refinements)",
            conic.objective, conic.refinements
        );
        g.bench_with_input(BenchmarkId::new("exact_conic", n), &problem, |b, p| {
            b.iter(|| solve_conic(0, p, &params(), &Constraints::default()).unwrap())
        });
        // The ramped program: the fast path where its ramps certify, else
        // clarabel (which of the two it was is printed).
        let with_ramps = solve(0, &problem, &ramped()).unwrap();
        eprintln!(
            "{n} waypoints with ramps: {:?}, objective {:.9} ({:+.2} % over the plain one)",
            with_ramps.method,
            with_ramps.objective,
            100.0 * (with_ramps.objective / fast.objective - 1.0)
        );
        g.bench_with_input(BenchmarkId::new("exact_ramped", n), &problem, |b, p| {
            b.iter(|| solve(0, p, &ramped()).unwrap())
        });
    }
    g.finish();
}

fn fleet_end_to_end(c: &mut Criterion) {
    let mut g = c.benchmark_group("fleet_end_to_end");
    g.sample_size(10);
    for (n, radius, ramps) in [(100usize, 20, false), (100, 20, true), (1000, 60, false)] {
        let vehicles: Vec<Vehicle> = fleets::random_fleet(7, n, radius);
        let params = || if ramps { ramped() } else { params() };
        let run = |vs: &[Vehicle]| {
            let plan = discrete::plan(vs, Policy::Hold).unwrap();
            let problems: Vec<Problem> = plan
                .paths
                .iter()
                .map(|p| Problem::at_rest(p.cells().map(|c| c.centre()).collect()))
                .collect();
            solve_fleet(&problems, &params(), 0.2).unwrap()
        };
        let name = if ramps {
            format!("{n}_ramped")
        } else {
            n.to_string()
        };
        let once = run(&vehicles);
        let certified = once
            .solutions
            .iter()
            .filter(|s| s.method == Method::Certified)
            .count();
        let steps: usize = once
            .solutions
            .iter()
            .map(|s| s.knot_states().len() - 1)
            .sum();
        eprintln!(
            "fleet {name} (radius {radius}, hold): {steps} steps in all, {certified} of {n} certified fast, \
             {} separation rounds, {} cuts, min separation {:?}",
            once.separation_rounds, once.cuts, once.p1.min_separation
        );
        g.bench_with_input(BenchmarkId::from_parameter(name), &vehicles, |b, vs| {
            b.iter(|| run(vs))
        });
    }
    g.finish();
}

/// `mavdock plan --json` end to end through the library (identities beyond
/// 255): the start planner, Level 2, P2, Level 1 with P1, the print-out (to
/// a sink) and the JSON document (streamed to /dev/null: serialisation, not
/// the disk). Fleets as Level 2's bench (a): `assumption_fleet(1, n, n / 2)`,
/// every level feasible, paths up to n / 2 steps. n = 2,500 by default;
/// with `PLAN_10K=1` also n = 10,000 (25 million steps in all; one run
/// takes tens of seconds: docs/performance.md, Fleets, has the figures).
/// Also the random fleet under `hold` (`random_fleet(7, n, radius)`):
/// 2,500 within radius 100, with `HOLD_10K=1` also 10,000 within 200.
fn plan_e2e(c: &mut Criterion) {
    use mavdock::cli::plan::{Outputs, plan_fleet_to};
    let cfg = mavdock::config::Config::load(None, None).unwrap();
    let starts = std::collections::HashMap::new();
    let out = Outputs {
        json: Some(std::path::Path::new("/dev/null")),
        svg: None,
    };
    let mut sizes = vec![2_500usize];
    if std::env::var_os("PLAN_10K").is_some() {
        sizes.push(10_000);
    }
    let mut g = c.benchmark_group("plan_e2e");
    g.sample_size(10);
    g.measurement_time(std::time::Duration::from_secs(20));
    for n in sizes {
        let fleet = fleets::assumption_fleet(1, n, n as u32 / 2);
        let run = || {
            let mut text = std::io::sink();
            plan_fleet_to(&mut text, &cfg, Policy::Refuse, &fleet, &starts, out).unwrap()
        };
        assert_eq!(run(), mavdock::exit::OK);
        g.bench_function(BenchmarkId::new("assumption_refuse", n), |b| b.iter(&run));
    }
    // The random fleet under `hold` at the density of issue 17's 10,000
    // vehicles within radius 200 (about 12 % of the cells): 2,500 within
    // radius 100 by default, with `HOLD_10K=1` also the 10,000 themselves.
    let mut holds = vec![(2_500usize, 100u32)];
    if std::env::var_os("HOLD_10K").is_some() {
        holds.push((10_000, 200));
    }
    for (n, radius) in holds {
        let fleet = fleets::random_fleet(7, n, radius);
        let run = || {
            let mut text = std::io::sink();
            plan_fleet_to(&mut text, &cfg, Policy::Hold, &fleet, &starts, out).unwrap()
        };
        assert_eq!(run(), mavdock::exit::OK);
        g.bench_function(BenchmarkId::new("random_hold", n), |b| b.iter(&run));
    }
    g.finish();
}

criterion_group!(benches, one_vehicle, fleet_end_to_end, plan_e2e);
criterion_main!(benches);
