//! Level 2 planner benchmarks on seeded fleets (issue 2's performance targets):
//! (a) 10,000 vehicles satisfying Assumption 3.1, levels up to 5,000, refuse;
//! (b) 10,000 vehicles in random distinct cells within radius 200 (most
//!     levels blocked), refuse;
//! (c) 1,000 vehicles within radius 60, hold.
//! Baselines in the same run: `validate_fleet` alone (the input checks every
//! plan starts with: one hash-set pass), so results can be read as ratios;
//! and (d) the constructive rule against the exact max-flow solver on one
//! fleet of 500 vehicles up to level 250. P2 (`p2_for_fleet`, which `plan`
//! runs on every plan) on the plans of (a), (b) and (c), against planning
//! them in the same run.
//!
//! With `HOLD_10K=1`, also (e) the 10,000-vehicle random fleet within
//! radius 200 under `hold` (issue 17; ~11 M hold steps, last dock step
//! 2,505): planning it (which runs P2) and P2 alone, 10 samples each.
//!
//! Run: cargo bench -p mavdock --bench level2
//!      HOLD_10K=1 cargo bench -p mavdock --bench level2 -- '_e_|e_10k'
//! (the filter skips the 1,000 fleet's longer groups)

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use mavdock::hierarchy::discrete::{
    PlanOptions, Policy, Solver, fleets, p2, p2_for_fleet, plan, plan_with, validate_fleet,
};

fn level2(c: &mut Criterion) {
    let a = fleets::assumption_fleet(1, 10_000, 5_000);
    let b = fleets::random_fleet(2, 10_000, 200);
    let h = fleets::random_fleet(3, 1_000, 60);

    // Sanity outside the timed loops: the plans are what the targets mean.
    let pa = plan(&a, Policy::Refuse).unwrap();
    assert!(pa.feasible() && pa.paths.len() == 10_000 && p2(&pa).ok());
    let pb = plan(&b, Policy::Refuse).unwrap();
    assert!(!pb.blocked.is_empty() && p2(&pb).violations.is_empty());
    let ph = plan(&h, Policy::Hold).unwrap();
    let rh = p2(&ph);
    assert!(rh.ok());
    eprintln!(
        "fleet (b): {} of 10000 vehicles on blocked levels; fleet (c): {} hold steps \
         (lower bound {}), last dock step {}",
        pb.unplanned.len(),
        rh.total_holds,
        mavdock::hierarchy::discrete::hold::holds_lower_bound(&h),
        ph.horizon()
    );

    let mut g = c.benchmark_group("level2");
    g.measurement_time(Duration::from_secs(3));
    g.bench_function("baseline_validate_10k", |bch| {
        bch.iter(|| validate_fleet(black_box(&a)).unwrap())
    });
    g.bench_function("a_10k_assumption_levels_5000_refuse", |bch| {
        bch.iter(|| plan(black_box(&a), Policy::Refuse).unwrap())
    });
    g.bench_function("b_10k_random_radius_200_refuse", |bch| {
        bch.iter(|| plan(black_box(&b), Policy::Refuse).unwrap())
    });
    g.bench_function("p2_a_10k_assumption_levels_5000", |bch| {
        bch.iter(|| assert!(p2_for_fleet(black_box(&pa), &a).ok()))
    });
    g.bench_function("p2_b_10k_random_radius_200_refuse", |bch| {
        bch.iter(|| p2_for_fleet(black_box(&pb), &b))
    });
    g.bench_function("p2_c_1k_random_radius_60_hold", |bch| {
        bch.iter(|| assert!(p2_for_fleet(black_box(&ph), &h).ok()))
    });
    let d = fleets::assumption_fleet(4, 500, 250);
    let exact = PlanOptions {
        solver: Solver::Exact,
        ..PlanOptions::default()
    };
    assert_eq!(plan(&d, Policy::Refuse).unwrap().paths.len(), 500);
    g.bench_function("d_500_levels_250_rule", |bch| {
        bch.iter(|| plan(black_box(&d), Policy::Refuse).unwrap())
    });
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(8));
    g.bench_function("d_500_levels_250_exact_maxflow", |bch| {
        bch.iter(|| plan_with(black_box(&d), &exact).unwrap())
    });
    g.bench_function("c_1k_random_radius_60_hold", |bch| {
        bch.iter(|| plan(black_box(&h), Policy::Hold).unwrap())
    });
    if std::env::var_os("HOLD_10K").is_some() {
        let e = fleets::random_fleet(7, 10_000, 200);
        let pe = plan(&e, Policy::Hold).unwrap();
        let re = p2_for_fleet(&pe, &e);
        assert!(re.ok() && pe.paths.len() == 10_000);
        eprintln!(
            "fleet (e): {} hold steps (lower bound {}), last dock step {}",
            re.total_holds,
            mavdock::hierarchy::discrete::hold::holds_lower_bound(&e),
            pe.horizon()
        );
        g.measurement_time(Duration::from_secs(30));
        g.bench_function("p2_e_10k_random_radius_200_hold", |bch| {
            bch.iter(|| assert!(p2_for_fleet(black_box(&pe), &e).ok()))
        });
        g.bench_function("e_10k_random_radius_200_hold", |bch| {
            bch.iter(|| plan(black_box(&e), Policy::Hold).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, level2);
criterion_main!(benches);
