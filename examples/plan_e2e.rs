//! `mavdock plan` end to end on a large seeded fleet, through the library
//! (identities beyond 255, which a config file's sysids cannot hold): the
//! start planner, Level 2, P2, Level 1 with P1, the print-out and the JSON,
//! as `plan --json OUT` does them. A profiling aid; the speed claim is the
//! `plan_e2e` group of benches/level1.rs.
//!
//!     cargo run --release --example plan_e2e -- assumption 10000 OUT.json
//!     cargo run --release --example plan_e2e -- random 10000 OUT.json 200
//!
//! `assumption N`: `fleets::assumption_fleet(1, N, N / 2)` (Level 2's bench
//! (a): every level feasible, paths up to N / 2 steps), policy refuse;
//! `random N R`: `fleets::random_fleet(7, N, R)` under `hold`. The
//! print-out goes to a sink, the time to stderr.
//!
//! With `PLAN_E2E_BUILT=1` the JSON is instead built in memory as one
//! document and written at once (as `plan` did before it streamed), the
//! same bytes: for comparing peak memory in one run.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use mavdock::cli::plan::{Outputs, plan_fleet_to};
use mavdock::config::Config;
use mavdock::hierarchy::discrete::{Policy, fleets};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let kind = args.first().map_or("assumption", String::as_str);
    let n: usize = args.get(1).map_or(10_000, |a| a.parse().unwrap());
    let out = args.get(2).map(Path::new);
    let (fleet, policy) = match kind {
        "assumption" => (
            fleets::assumption_fleet(1, n, (n / 2).max(1) as u32),
            Policy::Refuse,
        ),
        "random" => {
            let r: u32 = args.get(3).map_or(200, |a| a.parse().unwrap());
            (fleets::random_fleet(7, n, r), Policy::Hold)
        }
        k => panic!("unknown fleet kind {k}: assumption or random"),
    };
    let cfg = Config::load(None, None).unwrap();
    let t = Instant::now();
    let built = std::env::var_os("PLAN_E2E_BUILT").is_some();
    let code = plan_fleet_to(
        &mut std::io::sink(),
        &cfg,
        policy,
        &fleet,
        &HashMap::new(),
        Outputs {
            json: out.filter(|_| !built),
            svg: None,
        },
    )
    .unwrap();
    if let (true, Some(out)) = (built, out) {
        write_built(&cfg, policy, &fleet, out);
    }
    eprintln!(
        "{kind} {n}: exit {code}, {:.3} s wall{}",
        t.elapsed().as_secs_f64(),
        out.and_then(|p| std::fs::metadata(p).ok())
            .map_or(String::new(), |m| format!(", JSON {} bytes", m.len()))
    );
}

/// The plan JSON as one in-memory document (`PlanJson`), as `plan` wrote
/// it before streaming; planning is repeated, its time is not what this
/// compares.
fn write_built(
    cfg: &Config,
    policy: Policy,
    fleet: &[mavdock::hierarchy::discrete::Vehicle],
    out: &Path,
) {
    use mavdock::planner;
    use mavdock::report::level1 as l1;
    let measured = planner::measured(fleet, &HashMap::new());
    let sp =
        mavdock::hierarchy::start::plan_from_states(&measured, &planner::start_params(cfg, policy))
            .unwrap();
    let report = mavdock::hierarchy::discrete::p2_for_fleet(&sp.plan, &sp.fleet);
    let mut json =
        mavdock::report::plan::PlanJson::new(&sp.plan, &report, cfg.grid.cell_m, cfg.grid.step_s);
    if let Some((_, f)) = sp.level1.as_ref().filter(|_| report.violations.is_empty()) {
        l1::add_to_json(&mut json, cfg, &sp.plan, f, &sp.demands);
    }
    json.start = Some(l1::start_json(cfg, &sp));
    let text = serde_json::to_string(&json).unwrap();
    std::fs::write(out, text + "\n").unwrap();
}
