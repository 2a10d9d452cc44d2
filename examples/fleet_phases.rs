//! Where a fleet's end-to-end time goes, phase by phase (a profiling aid,
//! not a benchmark: speed claims live in benches/level1.rs). The fleet is
//! the bench's: `fleets::random_fleet(7, N, R)` under `hold`, or with
//! `assumption N` plan_e2e's `fleets::assumption_fleet(1, N, N / 2)` under
//! `refuse`. It also checks that the shared separation gives what the
//! stand-alone checks give.
//!
//!     cargo run --release --example fleet_phases -- 1000 60
//!     cargo run --release --example fleet_phases -- assumption 2500
//!     SEPARATION_ONLY=1 cargo run --release --example fleet_phases -- 1000 60
//!
//! (the last repeats only the separation and P1, for a profiler).
//!
//! The 10,000-vehicle `hold` fleet (issue 17), one repetition, without the
//! stand-alone separation checks (they triple that phase):
//!
//!     REPS=1 NO_COMPARE=1 cargo run --release --example fleet_phases -- 10000 200
//!
//! Each phase prints wall and CPU seconds (CPU: all threads; the solves and
//! the separation run on rayon).

use std::time::Instant;

use mavdock::hierarchy::discrete::{self, Policy, fleets, p2_for_fleet};
use mavdock::hierarchy::separation::{Separation, check_p1, check_p1_with, close_pairs, p1_radius};
use mavdock::hierarchy::spline::{Constraints, EndCondition, Params, Problem, solve_with};
use rayon::prelude::*;

/// CPU seconds used by this process so far (all threads): steadier than the
/// wall clock on a shared machine.
fn cpu_s() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage only writes the struct it is given.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    // `assumption N`: plan_e2e's fleet (Level 2's bench (a), refuse).
    let assumption = args.first().is_some_and(|a| a == "assumption");
    if assumption {
        args.remove(0);
    }
    let args: Vec<usize> = args.iter().map(|a| a.parse().unwrap()).collect();
    let (n, radius) = (
        args.first().copied().unwrap_or(1000),
        args.get(1).copied().unwrap_or(60),
    );
    let params = Params {
        tau: 100.0,
        epsilon: 0.1,
        end: EndCondition::Dock,
        ramp_steps: 0.0,
    };
    let (vehicles, policy) = if assumption {
        (
            fleets::assumption_fleet(1, n, (n / 2).max(1) as u32),
            Policy::Refuse,
        )
    } else {
        (fleets::random_fleet(7, n, radius as u32), Policy::Hold)
    };
    let reps: usize = std::env::var("REPS").map_or(3, |r| r.parse().unwrap());
    let compare = std::env::var_os("NO_COMPARE").is_none();
    for rep in 0..reps {
        let (t, c) = (Instant::now(), cpu_s());
        let plan = discrete::plan(&vehicles, policy).unwrap();
        let (t_l2, c_l2) = (t.elapsed(), cpu_s() - c);
        // P2 alone (`plan` above already ran it once, inside Level 2).
        let (t, c) = (Instant::now(), cpu_s());
        let r2 = p2_for_fleet(&plan, &vehicles);
        let (t_p2, c_p2) = (t.elapsed(), cpu_s() - c);
        assert!(r2.ok());
        let (t, c) = (Instant::now(), cpu_s());
        let problems: Vec<Problem> = plan
            .paths
            .iter()
            .map(|p| Problem::at_rest(p.cells().map(|c| c.centre()).collect()))
            .collect();
        let (t_prob, c_prob) = (t.elapsed(), cpu_s() - c);
        let (t, c) = (Instant::now(), cpu_s());
        let sols: Vec<_> = problems
            .par_iter()
            .enumerate()
            .map(|(i, p)| solve_with(i, p, &params, &Constraints::default()).unwrap())
            .collect();
        let (t_solve, c_solve) = (t.elapsed(), cpu_s() - c);
        eprintln!(
            "rep {rep}: level2 (incl. P2) {t_l2:?} wall {c_l2:.2} s CPU; P2 alone {t_p2:?} wall \
             {c_p2:.2} s CPU ({} holds, last dock step {}); waypoints {t_prob:?} wall \
             {c_prob:.2} s CPU; solves {t_solve:?} wall {c_solve:.2} s CPU",
            r2.total_holds,
            plan.horizon()
        );
        let (compressed, fell_back) = sols.iter().fold((0usize, 0usize), |(c, f), s| {
            let h = s.hold_compression;
            (c + usize::from(h.axes), f + usize::from(h.fell_back))
        });
        eprintln!(
            "rep {rep}: {} pieces; fast path: {compressed} axes with long holds compressed, \
             {fell_back} of them fell back",
            sols.iter().map(|s| s.spline.pieces.len()).sum::<usize>()
        );
        let splines: Vec<_> = sols.iter().map(|s| &s.spline).collect();
        let waypoints0: Vec<&[[f64; 2]]> =
            problems.iter().map(|p| p.waypoints.as_slice()).collect();
        if std::env::var_os("SEPARATION_ONLY").is_some() {
            let (t, c) = (Instant::now(), cpu_s());
            for _ in 0..10 {
                std::hint::black_box(Separation::new(&splines, 0.4, p1_radius(0.1, 0.2)));
            }
            eprintln!(
                "10 x Separation::new: {:?} wall, {:.3} s CPU",
                t.elapsed(),
                cpu_s() - c
            );
            let (t, c) = (Instant::now(), cpu_s());
            for _ in 0..10 {
                std::hint::black_box(close_pairs(&splines, 0.4));
                std::hint::black_box(check_p1(&waypoints0, &splines, 0.1, 0.2));
            }
            eprintln!(
                "10 x close_pairs + check_p1, each alone: {:?} wall, {:.3} s CPU",
                t.elapsed(),
                cpu_s() - c
            );
            let waypoints: Vec<&[[f64; 2]]> =
                problems.iter().map(|p| p.waypoints.as_slice()).collect();
            let sep = Separation::new(&splines, 0.4, p1_radius(0.1, 0.2));
            let (t, c) = (Instant::now(), cpu_s());
            for _ in 0..10 {
                std::hint::black_box(check_p1_with(&waypoints, &splines, 0.1, 0.2, &sep));
            }
            eprintln!(
                "10 x check_p1_with: {:?} wall, {:.3} s CPU",
                t.elapsed(),
                cpu_s() - c
            );
            return;
        }
        let waypoints: Vec<&[[f64; 2]]> = problems.iter().map(|p| p.waypoints.as_slice()).collect();
        // Separation as solve_fleet does it: once, shared by the close pairs and P1.
        let (t, c) = (Instant::now(), cpu_s());
        let sep = Separation::new(&splines, 0.4, p1_radius(0.1, 0.2));
        let close = sep.close_pairs().to_vec();
        let p1 = check_p1_with(&waypoints, &splines, 0.1, 0.2, &sep);
        let (t_shared, c_shared) = (t.elapsed(), cpu_s() - c);
        let steps: usize = problems.iter().map(|p| p.waypoints.len() - 1).sum();
        if !compare {
            eprintln!(
                "rep {rep}: n {n} r {radius} steps {steps}: separation shared {t_shared:?} wall \
                 {c_shared:.2} s CPU ({} close, P1 holds {})",
                close.len(),
                p1.holds()
            );
            continue;
        }
        // The two stand-alone checks, each computing its own.
        let t = Instant::now();
        let close2 = close_pairs(&splines, 0.4);
        let t_close = t.elapsed();
        let t = Instant::now();
        let p1b = check_p1(&waypoints, &splines, 0.1, 0.2);
        let t_p1 = t.elapsed();
        let t = Instant::now();
        let s2 = Separation::new(&splines, 0.0, p1_radius(0.1, 0.2));
        let t_sep2 = t.elapsed();
        let t = Instant::now();
        let s04 = Separation::new(&splines, 0.4, 0.4);
        let t_sep04 = t.elapsed();
        eprintln!(
            "  Separation::new: within 2 {t_sep2:?} min {:?}, within 0.4 {t_sep04:?} min {:?}",
            s2.min(),
            s04.min()
        );
        assert_eq!(close, close2);
        assert_eq!(p1, p1b);
        eprintln!(
            "rep {rep}: n {n} r {radius} steps {steps}: level2 {t_l2:?} solves {t_solve:?} separation shared {t_shared:?} (alone: close_pairs {t_close:?} ({} close), check_p1 {t_p1:?}; P1 holds {})",
            close.len(),
            p1.holds()
        );
    }
}
