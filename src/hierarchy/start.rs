//! Planning from where the vehicles really are: any position in a cell, any
//! velocity, several vehicles in one cell.
//!
//! [`plan_from_states`] takes the measured fleet (per vehicle: sysid,
//! position in cells, velocity in cells/step; ENU, terminal at the origin)
//! and returns the discrete plan, the per-vehicle Level 1 problems and the
//! certified splines. It is pure like the rest of [`super`].
//!
//! # What the start state changes
//! - **Rest point.** Each vehicle's *rest point* is where it comes to rest
//!   braking at [`BRAKE_FRACTION`] of its acceleration limit; its start cell
//!   for Level 2 is Z(rest point). A vehicle whose rest point is in the
//!   terminal cell is docked (left out, as on a centre).
//! - **Level 2 aware of the offset.** With r = 1/2 − ε, an axis is *past* its
//!   row or column when the rest point is more than r beyond the cell
//!   centre toward the terminal on that axis: no waypoint that keeps that
//!   coordinate can be reached monotonically, so the geodesic must move on
//!   that axis first. In general a path fits a start iff at every knot
//!   k ≥ 1 the squared toward-terminal offsets of the axes it has not yet
//!   moved on sum to at most r² ([`fits`]). Level 2 first plans as before;
//!   a level whose paths do not fit is re-solved exactly by max-flow with the
//!   forced first moves ([`super::discrete::exact::solve_level_forced`],
//!   checked against brute force); a level that has no fitting paths gets
//!   its constrained vehicles settled, one at a time, until it has.
//! - **Settle phase.** A vehicle that needs it (past on both axes; its
//!   level's geodesics do not fit; another vehicle in its cell; closer than
//!   ρ + 2ε to another; its Level 1 problem infeasible or beyond the limits
//!   from the measured state) moves inside its own cell to the cell centre at
//!   rest, from which the old plan always exists. The settle phase lives at
//!   NEGATIVE plan time, on [−S, 0] (S whole steps, from [`SETTLE_STEPS`],
//!   the shortest that is within the limits and certified): plan time 0
//!   stays the synchronized start of the docking plan, so steps, knots and
//!   P2 are unchanged, and every spline starts at −S (a consumer that flies
//!   [`Spline::start_time`]..[`Spline::end_time`] flies it). While any
//!   vehicle settles, every other vehicle brakes to rest at its rest point
//!   and waits there. With nobody settling, S = 0 and the plan is exactly
//!   the old one from the measured states.
//! - **Crowded cells.** Several vehicles in one cell: the one nearest the
//!   centre keeps the cell and settles to its centre; each other moves,
//!   during the settle phase, to the centre of a free neighbouring cell
//!   (no vehicle there, not the terminal; the nearest first) and is planned
//!   from there. No free neighbour: refused, with the sysids and distances.
//! - **Hazards.** Two vehicles closer than ρ at the snapshot are reported
//!   ([`Hazard`]); they are planned only if the settle phase is certified.
//!
//! # The settle predicate
//! [`p1_settled`] checks any such plan: the docking part (t ≥ 0) is P1 as
//! before; the settle part (t ≤ 0) keeps each vehicle inside its declared
//! region (its own cell, or its cell and the free neighbour it moves to),
//! joins the docking part continuously in position and velocity at t = 0,
//! and keeps every pair at least min(ρ + 2ε, d₀) apart over continuous time,
//! where d₀ is the pair's distance at the snapshot: a pair that meets ρ + 2ε
//! keeps it, a pair that starts closer never comes closer than it was.
//!
//! Files: this one holds the types, the geometry of offsets and
//! [`plan_from_states`]; `crowding` (rest points, hazards, crowded cells,
//! closing pairs), `level2` (the offset-aware Level 2), `settle` (the
//! settle moves) and `check` (the settle predicate).

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use super::capability::{self, CapabilityError, Demand, Excess, Limits};
use super::discrete::{
    self, DiscretePlan, PlanError, PlanOptions, Policy, Vehicle, VehiclePath, exact,
};
use super::grid::{Cell, MAX_COORD_CELLS, TERMINAL};
use super::separation::{self, P1Report};
use super::spline::{
    FleetError, FleetPlan, Params, Piece, Problem, Spline, SplineError, poly, solve_fleet,
};

mod check;
mod crowding;
mod level2;
mod settle;
use check::settle_separation;
pub use check::{SettleViolation, SettledReport, p1_settled};
use crowding::*;
use level2::*;
use settle::*;

/// Braking for the rest point uses this fraction of the acceleration limit,
/// leaving the rest for the settle move and for tracking.
pub const BRAKE_FRACTION: f64 = 0.5;

/// The settle durations tried, in steps, shortest first: a longer settle
/// asks less of the vehicles.
pub const SETTLE_STEPS: [u32; 7] = [1, 2, 3, 4, 6, 8, 12];

/// The settle moves (rest to rest inside a cell) ask at most this fraction
/// of the acceleration limit: a cubic rest-to-rest move jumps to its peak
/// acceleration at once, which a jerk-limited position controller
/// (ArduCopter's PSC_JERK_NE) follows late. Flown in the SITL, a crowded
/// cell's leaver at 3.3 m/s² lagged past ε (0.113 cells) in its settle
/// phase; a settle at about 1 m/s² tracked (tests/e2e_start.rs).
pub const SETTLE_ACCEL_FRACTION: f64 = 0.25;

/// Pairs closer than ρ + 2ε + this at their rest points settle (cells).
pub const CLOSE_MARGIN_CELLS: f64 = 0.05;

const TOL: f64 = 1e-9;

/// One vehicle as measured at the snapshot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Measured {
    pub sysid: u32,
    pub pos_cells: [f64; 2],
    pub vel_cells_per_step: [f64; 2],
}

impl Measured {
    /// A vehicle at rest on the centre of `cell` (the old input).
    pub fn at_centre(v: Vehicle) -> Measured {
        Measured {
            sysid: v.sysid,
            pos_cells: v.cell.centre(),
            vel_cells_per_step: [0.0, 0.0],
        }
    }
}

/// Everything [`plan_from_states`] needs besides the fleet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartParams {
    pub policy: Policy,
    pub level1: Params,
    pub rho_cells: f64,
    pub limits: Limits,
    pub cell_m: f64,
    pub step_s: f64,
}

/// Why a vehicle settles.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SettleReason {
    /// It shares its cell with others (listed); `moved_to` when it leaves
    /// for a free neighbouring cell.
    Crowded {
        with: Vec<u32>,
        moved_to: Option<Cell>,
    },
    /// Its rest point is past the discs of both its row and its column.
    PastBothAxes { offset_cells: [f64; 2] },
    /// It comes to rest in another cell than the one it is measured in.
    Leaving { from: Cell, to: Cell },
    /// Closer than ρ + 2ε (plus a margin) to another vehicle.
    Close { other: u32, distance_cells: f64 },
    /// No geodesic of its level fits its offset together with the others'.
    Level2 {
        level: u32,
        offset_cells: [f64; 2],
        forced_axis: usize,
    },
    /// Its Level 1 plan from the measured state failed.
    Level1 { why: String },
    /// Its Level 1 plan from the measured state asks more than its limits.
    Capability { why: String },
}

impl std::fmt::Display for SettleReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SettleReason::Crowded { with, moved_to } => {
                write!(f, "shares its cell with {with:?}")?;
                match moved_to {
                    Some(c) => write!(f, "; moves to the free cell {c}"),
                    None => write!(f, "; keeps the cell"),
                }
            }
            SettleReason::PastBothAxes { offset_cells: o } => write!(
                f,
                "its offset ({:+.3}, {:+.3}) cells is past the discs of its row and its column",
                o[0], o[1]
            ),
            SettleReason::Leaving { from, to } => {
                write!(f, "measured in {from}, it comes to rest in {to}")
            }
            SettleReason::Close {
                other,
                distance_cells,
            } => write!(
                f,
                "{distance_cells:.3} cells from vehicle {other}, closer than rho + 2 eps"
            ),
            SettleReason::Level2 {
                level,
                offset_cells: o,
                forced_axis,
            } => write!(
                f,
                "its offset ({:+.3}, {:+.3}) cells is past the disc on axis {forced_axis} ({}), \
                 and no geodesics of level {level} move every such vehicle on its axis first",
                o[0],
                o[1],
                if *forced_axis == 0 { "east" } else { "north" }
            ),
            SettleReason::Level1 { why } => write!(f, "from the measured state: {why}"),
            SettleReason::Capability { why } => write!(f, "from the measured state: {why}"),
        }
    }
}

/// One vehicle's start, as planned.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Start {
    pub measured: Measured,
    pub measured_cell: Cell,
    /// Where it comes to rest braking at [`BRAKE_FRACTION`] of its limit.
    pub rest_cells: [f64; 2],
    /// The cell Level 2 plans it from.
    pub cell: Cell,
    /// Where its docking plan starts at plan time 0 (its rest point, or the
    /// centre of `cell` when it settles; the measured position when nobody
    /// settles).
    pub start_cells: [f64; 2],
    pub settle: Option<SettleReason>,
    /// The cells it may use while settling: the box `[lo, hi]`.
    pub region: [Cell; 2],
}

impl Start {
    fn offset_toward_terminal(&self) -> [f64; 2] {
        toward_offsets(self.cell, self.rest_cells)
    }
}

/// Two vehicles closer than ρ at the snapshot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Hazard {
    pub sysids: [u32; 2],
    pub distance_cells: f64,
}

impl std::fmt::Display for Hazard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "HAZARD: vehicles {} and {} are {:.3} cells apart at the snapshot, closer than rho",
            self.sysids[0], self.sysids[1], self.distance_cells
        )
    }
}

/// The result of [`plan_from_states`].
#[derive(Debug, Clone)]
pub struct StartPlan {
    pub plan: DiscretePlan,
    /// The fleet as Level 2 saw it (start cells).
    pub fleet: Vec<Vehicle>,
    /// Every vehicle's start, by sysid.
    pub starts: Vec<Start>,
    /// The settle phase's length in steps (0: nobody settles).
    pub settle_steps: u32,
    pub hazards: Vec<Hazard>,
    /// The Level 1 problems (docking part, from the start points) and the
    /// certified splines, whose pieces include the settle phase; `None`
    /// when there is nothing to plan or Level 2 is blocked.
    pub level1: Option<(Vec<Problem>, FleetPlan)>,
    /// What each certified spline (settle phase included) asks of its
    /// vehicle on the grid, in the plan's order: computed once here, read
    /// by the limits check, the print-out and the JSON. Empty when `level1`
    /// is `None`.
    pub demands: Vec<Demand>,
    /// [`p1_settled`] on the whole plan.
    pub p1: Option<SettledReport>,
    /// The splines ask more than the limits even after settling the
    /// vehicles that asked too much (the plan is returned to be looked at;
    /// it must not be flown).
    pub capability: Option<CapabilityError>,
}

impl StartPlan {
    pub fn start(&self, sysid: u32) -> Option<&Start> {
        self.starts.iter().find(|s| s.measured.sysid == sysid)
    }

    /// The plan's length in steps, settle phase included.
    pub fn total_steps(&self) -> u32 {
        self.settle_steps + self.plan.horizon()
    }
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error("vehicle {sysid}: {what} must be finite, got {value:?}")]
    NotFinite {
        sysid: u32,
        what: &'static str,
        value: [f64; 2],
    },
    #[error("vehicle {sysid} is at {pos:?} cells, more than {max} cells from the terminal")]
    OutOfRange { sysid: u32, pos: [f64; 2], max: i64 },
    #[error(
        "vehicles {sysids:?} crowd cell {cell} and it has no free neighbouring cell to separate them \
         into; distances (cells): {}",
        distances.iter().map(|(a, b, d)| format!("{a}-{b} {d:.3}")).collect::<Vec<_>>().join(", ")
    )]
    Crowded {
        cell: Cell,
        sysids: Vec<u32>,
        distances: Vec<(u32, u32, f64)>,
    },
    #[error("Level 1 for vehicle(s) {sysids:?}: {source}")]
    Level1 {
        sysids: Vec<u32>,
        #[source]
        source: FleetError,
    },
    #[error(
        "vehicles {} and {} are {distance_cells:.3} cells apart, closer than rho + 2 eps \
         ({required_cells}), and closing at {closing_cells_per_step:.3} cells/step: no plan can keep \
         them from coming closer than they are; stop them and plan again",
        sysids[0], sysids[1]
    )]
    Closing {
        sysids: [u32; 2],
        distance_cells: f64,
        required_cells: f64,
        closing_cells_per_step: f64,
    },
    #[error("the settle phase cannot be certified within {max_steps} steps: {why}")]
    Settle { max_steps: u32, why: String },
}

/// Z in cell units.
fn z(p: [f64; 2]) -> Cell {
    let r = |v: f64| {
        let m = v.abs();
        let f = m.floor();
        let r = if m - f > 0.5 { f + 1.0 } else { f } as i32;
        if v < 0.0 { -r } else { r }
    };
    Cell::new(r(p[0]), r(p[1]))
}

/// Per axis, how far `p` lies beyond the centre of `cell` toward the
/// terminal (0 when it lies outward, or on the terminal's line).
pub fn toward_offsets(cell: Cell, p: [f64; 2]) -> [f64; 2] {
    let c = cell.centre();
    let mut out = [0.0; 2];
    for a in 0..2 {
        out[a] = if c[a] > 0.0 {
            (c[a] - p[a]).max(0.0)
        } else if c[a] < 0.0 {
            (p[a] - c[a]).max(0.0)
        } else {
            0.0
        };
    }
    out
}

/// Whether the discrete path `cells` (from `cells[0]`) can be followed
/// monotonically inside the discs of radius `r` from a start at rest at
/// `p` in `cells[0]`: at every knot k ≥ 1, the axes still on the start's
/// row/column must have toward-terminal offsets whose squares sum to ≤ r².
/// On a miss, the first such knot.
pub fn fits(cells: &[Cell], p: [f64; 2], r: f64) -> Result<(), usize> {
    fits_cells(cells.iter().copied(), p, r)
}

/// [`fits`] on the cells as they come (a path's run-length cells, without
/// collecting them: the answer is usually known a few knots in).
fn fits_cells(mut cells: impl Iterator<Item = Cell>, p: [f64; 2], r: f64) -> Result<(), usize> {
    let Some(c0) = cells.next() else {
        return Ok(());
    };
    let d = toward_offsets(c0, p);
    for (k, c) in cells.enumerate().map(|(k, c)| (k + 1, c)) {
        let mut sum = 0.0;
        if c.x == c0.x {
            sum += d[0] * d[0];
        }
        if c.y == c0.y {
            sum += d[1] * d[1];
        }
        if sum == 0.0 {
            return Ok(());
        }
        if sum > r * r + TOL {
            return Err(k);
        }
    }
    Ok(())
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn cell_box(cells: &[Cell]) -> [Cell; 2] {
    let lo = Cell::new(
        cells.iter().map(|c| c.x).min().unwrap_or(0),
        cells.iter().map(|c| c.y).min().unwrap_or(0),
    );
    let hi = Cell::new(
        cells.iter().map(|c| c.x).max().unwrap_or(0),
        cells.iter().map(|c| c.y).max().unwrap_or(0),
    );
    [lo, hi]
}

/// Plans the fleet from its measured states (see the module docs).
pub fn plan_from_states(fleet: &[Measured], p: &StartParams) -> Result<StartPlan, StartError> {
    if fleet.is_empty() {
        return Err(PlanError::EmptyFleet.into());
    }
    let mut seen = HashSet::new();
    for m in fleet {
        if !seen.insert(m.sysid) {
            return Err(PlanError::DuplicateSysid { sysid: m.sysid }.into());
        }
        for (what, v) in [
            ("position", m.pos_cells),
            ("velocity", m.vel_cells_per_step),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(StartError::NotFinite {
                    sysid: m.sysid,
                    what,
                    value: v,
                });
            }
        }
        if m.pos_cells
            .iter()
            .any(|x| x.abs() > MAX_COORD_CELLS as f64 / 2.0)
        {
            return Err(StartError::OutOfRange {
                sysid: m.sysid,
                pos: m.pos_cells,
                max: MAX_COORD_CELLS / 2,
            });
        }
    }
    let eps = p.level1.epsilon;
    let required = p.rho_cells + 2.0 * eps;
    let a_brake = BRAKE_FRACTION * p.limits.max_accel_mps2 * p.step_s * p.step_s / p.cell_m;
    let mut starts = rest_points(fleet, a_brake);
    let hazards = hazards(&starts, p.rho_cells);
    refuse_closing(&starts, required)?;
    resolve_crowding(&mut starts)?;
    mark_close(&mut starts, required + CLOSE_MARGIN_CELLS);
    for s in starts.iter_mut().filter(|s| s.settle.is_none()) {
        let o = s.offset_toward_terminal();
        let r = 0.5 - eps;
        if o[0] > r && o[1] > r {
            s.settle = Some(SettleReason::PastBothAxes {
                offset_cells: signed_offset(s),
            });
        }
    }
    loop {
        let (plan, fleet_cells) = level2(&mut starts, p.policy, 0.5 - eps)?;
        let settling = starts.iter().any(|s| s.settle.is_some());
        if !plan.unplanned.is_empty() || plan.paths.is_empty() {
            return Ok(StartPlan {
                plan,
                fleet: fleet_cells,
                starts,
                settle_steps: 0,
                hazards,
                level1: None,
                demands: Vec::new(),
                p1: None,
                capability: None,
            });
        }
        let by_sysid: HashMap<u32, usize> = starts
            .iter()
            .enumerate()
            .map(|(i, s)| (s.measured.sysid, i))
            .collect();
        for s in &mut starts {
            s.start_cells = if !settling {
                s.measured.pos_cells
            } else if s.settle.is_some() {
                s.cell.centre()
            } else {
                s.rest_cells
            };
        }
        let problems: Vec<Problem> = plan
            .paths
            .iter()
            .map(|path| {
                let s = &starts[by_sysid[&path.sysid]];
                Problem {
                    waypoints: path.cells().map(|c| c.centre()).collect(),
                    p0: s.start_cells,
                    v0: if settling {
                        [0.0, 0.0]
                    } else {
                        s.measured.vel_cells_per_step
                    },
                }
            })
            .collect();
        let sysid_of = |i: usize| plan.paths[i].sysid;
        let mut capability_error = None;
        let fleet_plan = match solve_fleet(&problems, &p.level1, p.rho_cells) {
            Ok(f) => f,
            Err(e) => {
                let culprits = culprits(&e).into_iter().map(sysid_of).collect::<Vec<_>>();
                if settle_more(&mut starts, &by_sysid, &culprits, || SettleReason::Level1 {
                    why: e.to_string(),
                }) {
                    continue;
                }
                return Err(StartError::Level1 {
                    sysids: culprits,
                    source: e,
                });
            }
        };
        let demands: Vec<Demand> = plan
            .paths
            .iter()
            .zip(&fleet_plan.solutions)
            .map(|(path, s)| Demand::of(path.sysid, &s.spline, p.cell_m, p.step_s))
            .collect();
        if let Err(e) = capability::check(&demands, &p.limits) {
            let over: Vec<u32> = e
                .excesses
                .iter()
                .map(|x| match x {
                    Excess::Speed { sysid, .. } | Excess::Accel { sysid, .. } => *sysid,
                })
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            if settle_more(&mut starts, &by_sysid, &over, || SettleReason::Capability {
                why: e.to_string(),
            }) {
                continue;
            }
            capability_error = Some(e);
        }
        if !settling {
            return Ok(StartPlan {
                plan,
                fleet: fleet_cells,
                starts,
                settle_steps: 0,
                hazards,
                p1: None,
                level1: Some((problems, fleet_plan)),
                // Nobody settles: the splines checked are the final ones.
                demands,
                capability: capability_error,
            });
        }
        let planned: Vec<&Start> = plan
            .paths
            .iter()
            .map(|path| &starts[by_sysid[&path.sysid]])
            .collect();
        let (steps, settle) = settle_phase(&planned, p, a_brake, required)?;
        let mut fleet_plan = fleet_plan;
        for (sol, pieces) in fleet_plan.solutions.iter_mut().zip(settle) {
            let mut all = pieces;
            all.append(&mut sol.spline.pieces);
            sol.spline = Spline { pieces: all };
        }
        let waypoints: Vec<&[[f64; 2]]> = problems.iter().map(|q| q.waypoints.as_slice()).collect();
        let splines: Vec<&Spline> = fleet_plan.solutions.iter().map(|s| &s.spline).collect();
        let sysids: Vec<u32> = plan.paths.iter().map(|p| p.sysid).collect();
        // The settle phase changed every spline (its braking often asks
        // the most acceleration): the demands of the final splines.
        let demands = demands_of(&sysids, &splines, p);
        let regions: Vec<[Cell; 2]> = planned.iter().map(|s| s.region).collect();
        let report = p1_settled(&sysids, &waypoints, &splines, &regions, eps, p.rho_cells);
        if !report.holds() {
            return Err(StartError::Settle {
                max_steps: steps,
                why: report
                    .violations
                    .iter()
                    .map(|v| v.to_string())
                    .collect::<Vec<_>>()
                    .join("; "),
            });
        }
        return Ok(StartPlan {
            plan,
            fleet: fleet_cells,
            starts,
            settle_steps: steps,
            hazards,
            p1: Some(report),
            level1: Some((problems, fleet_plan)),
            demands,
            capability: capability_error,
        });
    }
}

/// Each spline's demand on the grid of `p`, beside its sysid.
fn demands_of(sysids: &[u32], splines: &[&Spline], p: &StartParams) -> Vec<Demand> {
    sysids
        .iter()
        .zip(splines)
        .map(|(&sysid, s)| Demand::of(sysid, s, p.cell_m, p.step_s))
        .collect()
}

fn signed_offset(s: &Start) -> [f64; 2] {
    let c = s.cell.centre();
    [s.rest_cells[0] - c[0], s.rest_cells[1] - c[1]]
}

/// The vehicles (planning-order indices) a Level 1 failure names.
fn culprits(e: &FleetError) -> Vec<usize> {
    match e {
        FleetError::Spline(
            SplineError::BadInput { vehicle, .. }
            | SplineError::Infeasible { vehicle, .. }
            | SplineError::Solver { vehicle, .. },
        )
        | FleetError::CutInfeasible { vehicle, .. } => vec![*vehicle],
        FleetError::NotSeparated { i, j, .. } => vec![*i, *j],
        FleetError::Unsafe(vs) => vs
            .iter()
            .flat_map(|v| match v {
                separation::P1Violation::Passage { vehicle, .. }
                | separation::P1Violation::NotMonotone { vehicle, .. }
                | separation::P1Violation::Length { vehicle, .. } => vec![*vehicle],
                separation::P1Violation::TooClose { i, j, .. } => vec![*i, *j],
            })
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
        FleetError::BadRho(_) => vec![],
    }
}

/// Marks the not-yet-settling vehicles among `sysids` to settle; false if
/// there were none (settling cannot help further).
fn settle_more(
    starts: &mut [Start],
    by_sysid: &HashMap<u32, usize>,
    sysids: &[u32],
    why: impl Fn() -> SettleReason,
) -> bool {
    let mut any = false;
    for s in sysids {
        let st = &mut starts[by_sysid[s]];
        if st.settle.is_none() {
            st.settle = Some(why());
            any = true;
        }
    }
    any
}

#[cfg(test)]
mod tests;
