//! The Level 1 part of `plan`'s output: the start-state lines, the
//! splines, P1 and the limits in the print-out, and the Level 1 and start
//! fields of the JSON documents. Renders what [`crate::planner`] made.
//! Depends on config, hierarchy, planner and report::plan; no I/O but what
//! callers ask.

use crate::config::Config;
use crate::hierarchy::capability::{self, Demand, Excess};
use crate::hierarchy::discrete::DiscretePlan;
use crate::hierarchy::grid::Cell;
use crate::hierarchy::separation::PairMin;
use crate::hierarchy::spline::{FleetPlan, Piece};
use crate::hierarchy::start::StartPlan;
use crate::report::plan::{Level1Fields, PlanJson, Streamed};

/// The start-state lines of the print-out: hazards, the settle phase and
/// who settles why.
pub fn render_starts(cfg: &Config, sp: &StartPlan) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for h in &sp.hazards {
        let _ = writeln!(s, "{h}");
    }
    if sp.settle_steps > 0 {
        let _ = writeln!(
            s,
            "settle phase: {} step(s) ({:.1} s) before plan time 0, each vehicle inside its own cell; the plan takes {} steps ({:.1} s) in all",
            sp.settle_steps,
            f64::from(sp.settle_steps) * cfg.grid.step_s,
            sp.total_steps(),
            f64::from(sp.total_steps()) * cfg.grid.step_s
        );
        for st in sp.starts.iter() {
            if let Some(why) = &st.settle {
                let _ = writeln!(
                    s,
                    "  vehicle {} settles to the centre of {}: {why}",
                    st.measured.sysid, st.cell
                );
            }
        }
        if let Some(r) = &sp.p1 {
            let _ = writeln!(
                s,
                "settle phase certified: every vehicle stays in its cells, no pair comes closer than min(rho + 2 eps, its start distance) ({} check(s) passed)",
                if r.holds() { "all" } else { "NOT all" }
            );
        }
    }
    s
}

/// Per-vehicle Level 1 fields of the JSON report.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Level1VehicleJson {
    /// ∫|u|² + τ Σ|p(k) − ξ_k|² (dimensionless).
    pub objective: f64,
    pub max_speed_mps: f64,
    pub max_accel_mps2: f64,
    /// The whole path as cubic Hermite pieces, cells and steps.
    pub pieces: Vec<Piece>,
}

/// The start state as planned ([`crate::hierarchy::start`]): the plan
/// JSON's and the run report's `plan.start`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StartJson {
    /// The settle phase's length S in steps, before plan time 0 (0: nobody
    /// settles), and in seconds.
    pub settle_steps: u32,
    pub settle_s: f64,
    /// The plan's length in steps, settle phase included.
    pub total_steps: u32,
    /// Every vehicle, by sysid.
    pub vehicles: Vec<StartVehicleJson>,
    /// Pairs closer than ρ at the snapshot.
    pub hazards: Vec<HazardJson>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StartVehicleJson {
    pub sysid: u32,
    /// As measured at the snapshot: position (cells), velocity (cells per
    /// step), cell.
    pub measured_cells: [f64; 2],
    pub measured_vel_cells_per_step: [f64; 2],
    pub measured_cell: Cell,
    /// Where it comes to rest braking.
    pub rest_cells: [f64; 2],
    /// The cell Level 2 plans it from, and the point its docking plan
    /// starts from at plan time 0 (the settle phase's end point).
    pub start_cell: Cell,
    pub start_cells: [f64; 2],
    /// Whether it moves to its start point in the settle phase (otherwise
    /// it brakes to rest and waits there while others settle).
    pub settles: bool,
    /// Why (`crowded`, `past_both_axes`, `leaving`, `close`, `level2`,
    /// `level1`, `capability`), and in words.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub why: Option<String>,
    /// Its settle duration in steps (the fleet's S when it settles, else 0).
    pub settle_steps: u32,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HazardJson {
    pub sysids: [u32; 2],
    pub distance_cells: f64,
    pub distance_m: f64,
}

/// [`StartJson`] of a start plan.
pub fn start_json(cfg: &Config, sp: &StartPlan) -> StartJson {
    use crate::hierarchy::start::SettleReason as R;
    let vehicles = sp
        .starts
        .iter()
        .map(|s| StartVehicleJson {
            sysid: s.measured.sysid,
            measured_cells: s.measured.pos_cells,
            measured_vel_cells_per_step: s.measured.vel_cells_per_step,
            measured_cell: s.measured_cell,
            rest_cells: s.rest_cells,
            start_cell: s.cell,
            start_cells: s.start_cells,
            settles: s.settle.is_some(),
            reason: s.settle.as_ref().map(|r| {
                match r {
                    R::Crowded { .. } => "crowded",
                    R::PastBothAxes { .. } => "past_both_axes",
                    R::Leaving { .. } => "leaving",
                    R::Close { .. } => "close",
                    R::Level2 { .. } => "level2",
                    R::Level1 { .. } => "level1",
                    R::Capability { .. } => "capability",
                }
                .to_string()
            }),
            why: s.settle.as_ref().map(|r| r.to_string()),
            settle_steps: if s.settle.is_some() {
                sp.settle_steps
            } else {
                0
            },
        })
        .collect();
    StartJson {
        settle_steps: sp.settle_steps,
        settle_s: f64::from(sp.settle_steps) * cfg.grid.step_s,
        total_steps: sp.total_steps(),
        vehicles,
        hazards: sp
            .hazards
            .iter()
            .map(|h| HazardJson {
                sysids: h.sysids,
                distance_cells: h.distance_cells,
                distance_m: h.distance_cells * cfg.grid.cell_m,
            })
            .collect(),
    }
}

/// Fleet-level Level 1 fields.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SeparationJson {
    pub min_separation_cells: f64,
    /// Sysids of the closest pair.
    pub pair: [u32; 2],
    /// When, in steps.
    pub t_steps: f64,
    /// ρ + 2ε, cells.
    pub required_cells: f64,
    pub separation_rounds: usize,
}

/// Vehicle `i`'s fields: `demands[i]` is what its spline asks
/// ([`StartPlan::demands`]).
fn vehicle_fields(fleet: &FleetPlan, demands: &[Demand], i: usize) -> Level1VehicleJson {
    let s = &fleet.solutions[i];
    let d = &demands[i];
    Level1VehicleJson {
        objective: s.objective,
        max_speed_mps: d.speed_mps,
        max_accel_mps2: d.accel_mps2,
        pieces: s.spline.pieces.clone(),
    }
}

/// One line: the largest demands against `[limits]`.
fn render_capability(cfg: &Config, ds: &[Demand]) -> String {
    let l = cfg.limits;
    let top = |f: fn(&Demand) -> f64| {
        ds.iter()
            .max_by(|a, b| f(a).total_cmp(&f(b)))
            .map_or((0.0, 0), |d| (f(d), d.sysid))
    };
    let (v, vs) = top(|d| d.speed_mps);
    let (a, av) = top(|d| d.accel_mps2);
    let verdict = match capability::check(ds, &l) {
        Ok(()) => format!(
            "within them ({:.0} % of a limit at most)",
            100.0 * (v / l.max_speed_mps).max(a / l.max_accel_mps2)
        ),
        Err(e) => format!(
            "EXCEEDED by {} vehicle(s)",
            e.excesses
                .iter()
                .map(|x| match x {
                    Excess::Speed { sysid, .. } | Excess::Accel { sysid, .. } => *sysid,
                })
                .collect::<std::collections::BTreeSet<_>>()
                .len()
        ),
    };
    format!(
        "limits: speed <= {} m/s, accel <= {} m/s²; the plan asks up to {v:.2} m/s (vehicle {vs}) and {a:.2} m/s² (vehicle {av}): {verdict}\n",
        l.max_speed_mps, l.max_accel_mps2
    )
}

fn pair_json(m: &PairMin, plan: &DiscretePlan, required: f64, rounds: usize) -> SeparationJson {
    SeparationJson {
        min_separation_cells: m.distance,
        pair: [plan.paths[m.i].sysid, plan.paths[m.j].sysid],
        t_steps: m.t,
        required_cells: required,
        separation_rounds: rounds,
    }
}

/// Adds the Level 1 fields to a `plan --json` document; `demands` are
/// the splines' ([`StartPlan::demands`], in the plan's order).
pub fn add_to_json(
    json: &mut PlanJson,
    cfg: &Config,
    plan: &DiscretePlan,
    fleet: &FleetPlan,
    demands: &[Demand],
) {
    for (i, path) in plan.paths.iter().enumerate() {
        // The document lists the plan's vehicles in the plan's order.
        let at_i = json.vehicles.get(i).is_some_and(|v| v.sysid == path.sysid);
        let v = if at_i {
            json.vehicles.get_mut(i)
        } else {
            json.vehicles.iter_mut().find(|v| v.sysid == path.sysid)
        };
        if let Some(v) = v {
            v.level1 = Some(vehicle_fields(fleet, demands, i));
        }
    }
    json.separation = separation_json(cfg, plan, fleet);
}

fn separation_json(cfg: &Config, plan: &DiscretePlan, fleet: &FleetPlan) -> Option<SeparationJson> {
    let required = cfg.safety.rho_cells + 2.0 * cfg.safety.epsilon_cells;
    fleet
        .p1
        .min_separation
        .map(|m| pair_json(&m, plan, required, fleet.separation_rounds))
}

/// Writes the `plan --json` document of `plan` (with its Level 1 fields
/// when `level1` (the fleet plan and its [`StartPlan::demands`]) is given,
/// and `start`) to `w` vehicle by vehicle: the bytes
/// of `serde_json::to_string` of [`PlanJson::new`] completed by
/// [`add_to_json`] and `start`, without building that document.
pub fn write_plan_json(
    w: &mut impl std::io::Write,
    cfg: &Config,
    plan: &DiscretePlan,
    p2: &crate::hierarchy::discrete::P2Report,
    level1: Option<(&FleetPlan, &[Demand])>,
    start: StartJson,
) -> serde_json::Result<()> {
    let (cell_m, step_s) = (cfg.grid.cell_m, cfg.grid.step_s);
    let mut head = PlanJson::without_vehicles(plan, p2, cell_m, step_s);
    head.separation = level1.and_then(|(f, _)| separation_json(cfg, plan, f));
    head.start = Some(start);
    let level1 = |i: usize| {
        level1.map(|(f, ds)| {
            let s = &f.solutions[i];
            let d = &ds[i];
            Level1Fields {
                objective: s.objective,
                max_speed_mps: d.speed_mps,
                max_accel_mps2: d.accel_mps2,
                pieces: &s.spline.pieces,
            }
        })
    };
    Streamed {
        head: &head,
        paths: &plan.paths,
        level1,
    }
    .write_to(w)
}

/// The Level 1 lines of the `plan` print-out; `demands` are the splines'
/// ([`StartPlan::demands`], in the plan's order).
pub fn render(cfg: &Config, plan: &DiscretePlan, fleet: &FleetPlan, demands: &[Demand]) -> String {
    use std::fmt::Write;
    let mut s = String::from("level 1 (monotone smoothing splines):\n");
    for (i, path) in plan.paths.iter().enumerate() {
        // The line needs the piece count only: no copy of the pieces.
        let sol = &fleet.solutions[i];
        let d = &demands[i];
        let _ = writeln!(
            s,
            "  vehicle {} objective {:.4}, max speed {:.2} m/s, max accel {:.2} m/s², {} pieces",
            path.sysid,
            sol.objective,
            d.speed_mps,
            d.accel_mps2,
            sol.spline.pieces.len()
        );
    }
    let required = cfg.safety.rho_cells + 2.0 * cfg.safety.epsilon_cells;
    match fleet.p1.min_separation {
        Some(m) => {
            let _ = writeln!(
                s,
                "P1 holds: certified min separation {:.4} cells (vehicles {} and {} at t = {:.3} steps) >= rho + 2 eps = {:.3}; {} separation round(s), {} cut(s)",
                m.distance,
                plan.paths[m.i].sysid,
                plan.paths[m.j].sysid,
                m.t,
                required,
                fleet.separation_rounds,
                fleet.cuts
            );
        }
        None => {
            let _ = writeln!(
                s,
                "P1 holds: no two vehicles come within {:.3} cells while outside the terminal cell",
                required.max(1.0) + 1.0
            );
        }
    }
    s.push_str(&render_capability(cfg, demands));
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SCENARIOS;
    use crate::hierarchy::discrete::{self, Policy, fleets};
    use crate::hierarchy::spline::solve_fleet;
    use crate::hierarchy::spline::{Method, solve};
    use crate::planner::{StartState, measured, params, problems, start_params, starts_at_rest};
    use rand::{RngExt, SeedableRng};
    use std::collections::HashMap;

    /// Vehicles, how many of them the certified fast path takes when solved
    /// alone (no separation cuts, which always go to clarabel), how many
    /// clarabel must decide, and how many certify in the fleet plan.
    fn certified(
        cfg: &Config,
        fleet: &[discrete::Vehicle],
        starts: &HashMap<u32, StartState>,
    ) -> [usize; 4] {
        let plan = discrete::plan(fleet, Policy::Hold).unwrap();
        let problems = problems(&plan, starts);
        let params = params(cfg);
        let methods: Vec<Method> = problems
            .iter()
            .enumerate()
            .map(|(i, p)| solve(i, p, &params).unwrap().method)
            .collect();
        let alone = methods.iter().filter(|&&m| m == Method::Certified).count();
        let fleet = solve_fleet(&problems, &params, cfg.safety.rho_cells).unwrap();
        let in_fleet = fleet
            .solutions
            .iter()
            .filter(|s| s.method == Method::Certified)
            .count();
        [problems.len(), alone, methods.len() - alone, in_fleet]
    }

    /// Random starts inside each vehicle's first cell (up to `offset` cells
    /// off its centre) moving toward the terminal at up to `speed`
    /// cells/step on each axis, as telemetry would give them.
    fn moving_starts(
        fleet: &[discrete::Vehicle],
        seed: u64,
        offset: f64,
        speed: f64,
    ) -> HashMap<u32, StartState> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        fleet
            .iter()
            .map(|v| {
                let c = v.cell.centre();
                let mut pos = c;
                let mut vel = [0.0; 2];
                for a in 0..2 {
                    pos[a] += rng.random_range(-offset..=offset);
                    vel[a] = -c[a].signum() * rng.random_range(0.0..=speed);
                }
                let state = StartState {
                    pos_cells: pos,
                    vel_cells_per_step: vel,
                };
                (v.sysid, state)
            })
            .collect()
    }

    /// The streamed `plan --json` is byte for byte the document built in
    /// memory, for the default fleet, every scenario and fleets with holds
    /// (with and without Level 1, which `plan` leaves out on a P2 failure).
    #[test]
    fn streamed_plan_json_equals_the_built_document() {
        let default = Config::load(None, None).unwrap();
        let at_rest = starts_at_rest(&default);
        let mut cases = vec![(default.clone(), default.fleet().unwrap(), at_rest)];
        for (name, _) in SCENARIOS {
            let cfg = Config::load(None, Some(name)).unwrap();
            let fleet = cfg.fleet().unwrap();
            let starts = starts_at_rest(&cfg);
            cases.push((cfg, fleet, starts));
        }
        let mut holding = default.clone();
        holding.plan.policy = Policy::Hold;
        cases.push((holding, fleets::random_fleet(3, 40, 6), HashMap::new()));
        let mut written = 0;
        for (cfg, fleet, starts) in &cases {
            let policy = cfg.plan.policy;
            let measured = measured(fleet, starts);
            // A fleet `plan` rejects outright writes no document.
            let Ok(sp) =
                crate::hierarchy::start::plan_from_states(&measured, &start_params(cfg, policy))
            else {
                continue;
            };
            written += 1;
            let p2 = discrete::p2_for_fleet(&sp.plan, &sp.fleet);
            let l1 = sp.level1.as_ref().map(|(_, f)| (f, sp.demands.as_slice()));
            for with_level1 in [false, true] {
                let fleet_plan = l1.filter(|_| with_level1);
                let mut json = PlanJson::new(&sp.plan, &p2, cfg.grid.cell_m, cfg.grid.step_s);
                if let Some((f, ds)) = fleet_plan {
                    add_to_json(&mut json, cfg, &sp.plan, f, ds);
                }
                json.start = Some(start_json(cfg, &sp));
                let built = serde_json::to_string(&json).unwrap();
                let mut streamed = Vec::new();
                write_plan_json(
                    &mut streamed,
                    cfg,
                    &sp.plan,
                    &p2,
                    fleet_plan,
                    start_json(cfg, &sp),
                )
                .unwrap();
                assert_eq!(String::from_utf8(streamed).unwrap(), built);
            }
        }
        assert!(written > cases.len() / 2, "{written} of {}", cases.len());
    }

    #[test]
    fn the_fast_path_certifies_every_vehicle_at_rest_or_moving() {
        // The configured fleets start at rest on their cell centres; the
        // random fleets also from random states inside the first cell, where
        // both axes move and a knot disc can be active.
        let default = Config::load(None, None).unwrap();
        let mut cases = Vec::new();
        let at_rest = starts_at_rest(&default);
        cases.push((
            "default".to_string(),
            default.clone(),
            default.fleet().unwrap(),
            at_rest,
        ));
        for (name, _) in SCENARIOS {
            let cfg = Config::load(None, Some(name)).unwrap();
            let fleet = cfg.fleet().unwrap();
            let starts = starts_at_rest(&cfg);
            cases.push((format!("scenario {name}"), cfg, fleet, starts));
        }
        let mut moving = Vec::new();
        for seed in 1..=4 {
            let fleet = fleets::random_fleet(seed, 60, 10);
            let name = format!("random seed {seed} at rest");
            cases.push((name, default.clone(), fleet.clone(), HashMap::new()));
            let starts = moving_starts(&fleet, seed, 0.15, 0.3);
            moving.push((
                format!("random seed {seed} moving"),
                default.clone(),
                fleet,
                starts,
            ));
        }
        // Every vehicle certifies, from rest on its cell centre and from the
        // moving starts (14 of those 240 used to fall back: a small offset
        // across an axis whose waypoints are all 0, and one corner the
        // fast path stepped off too coarsely).
        let mut missed = Vec::new();
        for (name, cfg, fleet, starts) in cases.iter().chain(&moving) {
            let [n, alone, conic, in_fleet] = certified(cfg, fleet, starts);
            eprintln!(
                "{name}: {n} vehicles: alone {alone} certified, {conic} clarabel; \
                 {in_fleet} certified in the fleet plan"
            );
            if alone < n {
                missed.push(format!("{name}: {alone} of {n}"));
            }
        }
        assert!(missed.is_empty(), "fell back to clarabel: {missed:?}");
    }
}
