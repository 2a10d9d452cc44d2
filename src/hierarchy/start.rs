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
    let Some(&c0) = cells.first() else {
        return Ok(());
    };
    let d = toward_offsets(c0, p);
    for (k, c) in cells.iter().enumerate().skip(1) {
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
            capability: capability_error,
        });
    }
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

fn rest_points(fleet: &[Measured], a_brake: f64) -> Vec<Start> {
    let mut starts: Vec<Start> = fleet
        .iter()
        .map(|m| {
            let v = m.vel_cells_per_step;
            let speed = v[0].hypot(v[1]);
            let k = if speed > 0.0 && a_brake > 0.0 {
                speed / (2.0 * a_brake)
            } else {
                0.0
            };
            let rest = [m.pos_cells[0] + v[0] * k, m.pos_cells[1] + v[1] * k];
            let measured_cell = z(m.pos_cells);
            let cell = if measured_cell == TERMINAL {
                TERMINAL
            } else {
                z(rest)
            };
            let settle =
                (cell != measured_cell && cell != TERMINAL).then_some(SettleReason::Leaving {
                    from: measured_cell,
                    to: cell,
                });
            Start {
                measured: *m,
                measured_cell,
                rest_cells: rest,
                cell,
                start_cells: m.pos_cells,
                settle,
                region: cell_box(&[measured_cell, cell]),
            }
        })
        .collect();
    starts.sort_by_key(|s| s.measured.sysid);
    starts
}

/// Every pair of vehicles closer than ρ at the snapshot (outside the
/// terminal cell).
fn hazards(starts: &[Start], rho: f64) -> Vec<Hazard> {
    let mut out = Vec::new();
    for_near_pairs(starts, |a, b| {
        let d = dist(a.measured.pos_cells, b.measured.pos_cells);
        if d < rho && a.measured_cell != TERMINAL && b.measured_cell != TERMINAL {
            out.push(Hazard {
                sysids: [a.measured.sysid, b.measured.sysid],
                distance_cells: d,
            });
        }
    });
    out
}

/// Calls `f` on every pair whose measured cells are within one cell of each
/// other on both axes (every pair that can be less than one cell apart).
fn for_near_pairs(starts: &[Start], mut f: impl FnMut(&Start, &Start)) {
    let mut buckets: HashMap<Cell, Vec<usize>> = HashMap::new();
    for (i, s) in starts.iter().enumerate() {
        buckets.entry(s.measured_cell).or_default().push(i);
    }
    for (i, a) in starts.iter().enumerate() {
        let c = a.measured_cell;
        for dx in -2..=2 {
            for dy in -2..=2 {
                let Some(js) = buckets.get(&Cell::new(c.x + dx, c.y + dy)) else {
                    continue;
                };
                for &j in js.iter().filter(|&&j| j > i) {
                    f(a, &starts[j]);
                }
            }
        }
    }
}

/// Several vehicles in one start cell: the one nearest the centre keeps it,
/// the others move to free neighbouring cells.
fn resolve_crowding(starts: &mut [Start]) -> Result<(), StartError> {
    let mut by_cell: BTreeMap<Cell, Vec<usize>> = BTreeMap::new();
    for (i, s) in starts.iter().enumerate() {
        if s.cell != TERMINAL {
            by_cell.entry(s.cell).or_default().push(i);
        }
    }
    let mut taken: HashSet<Cell> = starts
        .iter()
        .flat_map(|s| [s.cell, s.measured_cell])
        .collect();
    taken.insert(TERMINAL);
    for (cell, mut group) in by_cell.into_iter().filter(|(_, g)| g.len() > 1) {
        let centre = cell.centre();
        group.sort_by(|&a, &b| {
            dist(starts[a].rest_cells, centre)
                .total_cmp(&dist(starts[b].rest_cells, centre))
                .then(starts[a].measured.sysid.cmp(&starts[b].measured.sysid))
        });
        let sysids: Vec<u32> = group.iter().map(|&i| starts[i].measured.sysid).collect();
        let others = |me: u32| sysids.iter().copied().filter(|&s| s != me).collect();
        let keeper = group[0];
        starts[keeper].settle = Some(SettleReason::Crowded {
            with: others(starts[keeper].measured.sysid),
            moved_to: None,
        });
        let mut leavers = group[1..].to_vec();
        leavers.sort_by_key(|&i| starts[i].measured.sysid);
        for i in leavers {
            let rest = starts[i].rest_cells;
            let mut candidates: Vec<Cell> = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .into_iter()
                .map(|(dx, dy)| Cell::new(cell.x + dx, cell.y + dy))
                .filter(|n| !taken.contains(n))
                .collect();
            candidates.sort_by(|a, b| {
                dist(rest, a.centre())
                    .total_cmp(&dist(rest, b.centre()))
                    .then(a.level().cmp(&b.level()))
                    .then(a.cmp(b))
            });
            // The nearest free neighbour whose level stays feasible (a
            // neighbour that blocks its level would trade a crowded cell
            // for a refused fleet); else the nearest.
            let free = candidates
                .iter()
                .copied()
                .find(|&n| level_feasible_with(starts, n))
                .or(candidates.first().copied());
            let Some(n) = free else {
                let mut distances = Vec::new();
                for (k, &a) in group.iter().enumerate() {
                    for &b in &group[k + 1..] {
                        let (sa, sb) = (&starts[a], &starts[b]);
                        distances.push((
                            sa.measured.sysid,
                            sb.measured.sysid,
                            dist(sa.measured.pos_cells, sb.measured.pos_cells),
                        ));
                    }
                }
                return Err(StartError::Crowded {
                    cell,
                    sysids: sysids.clone(),
                    distances,
                });
            };
            taken.insert(n);
            let s = &mut starts[i];
            s.settle = Some(SettleReason::Crowded {
                with: others(s.measured.sysid),
                moved_to: Some(n),
            });
            s.region = cell_box(&[s.measured_cell, s.cell, n]);
            s.cell = n;
        }
    }
    Ok(())
}

/// Whether the level of `extra` is feasible (Assumption 3.1, no holds) with
/// a vehicle added in `extra` to the distinct start cells at that level.
fn level_feasible_with(starts: &[Start], extra: Cell) -> bool {
    let level = extra.level();
    let mut cells: BTreeSet<Cell> = starts
        .iter()
        .map(|s| s.cell)
        .filter(|c| c.level() == level)
        .collect();
    cells.insert(extra);
    let fleet: Vec<Vehicle> = (1..)
        .zip(cells)
        .map(|(sysid, cell)| Vehicle { sysid, cell })
        .collect();
    discrete::plan_with(&fleet, &PlanOptions::default()).is_ok_and(|p| p.unplanned.is_empty())
}

/// A pair closer than ρ + 2ε at the snapshot and closing on each other
/// (their distance decreasing) cannot be planned: every plan starts from
/// the measured state, so its distance falls below the snapshot's at once,
/// and the settle predicate asks min(ρ + 2ε, d₀) (P1, ρ + 2ε). Refused
/// up front, with the pair, rather than after every settle length failed.
fn refuse_closing(starts: &[Start], required: f64) -> Result<(), StartError> {
    let mut found = None;
    for_near_pairs(starts, |a, b| {
        if found.is_some() || a.measured_cell == TERMINAL || b.measured_cell == TERMINAL {
            return;
        }
        let (pa, pb) = (a.measured.pos_cells, b.measured.pos_cells);
        let (va, vb) = (a.measured.vel_cells_per_step, b.measured.vel_cells_per_step);
        let r = [pa[0] - pb[0], pa[1] - pb[1]];
        let d = r[0].hypot(r[1]);
        let rate = if d > 0.0 {
            (r[0] * (va[0] - vb[0]) + r[1] * (va[1] - vb[1])) / d
        } else {
            0.0
        };
        if d < required && rate < -TOL {
            let mut sysids = [a.measured.sysid, b.measured.sysid];
            sysids.sort_unstable();
            found = Some(StartError::Closing {
                sysids,
                distance_cells: d,
                required_cells: required,
                closing_cells_per_step: -rate,
            });
        }
    });
    found.map_or(Ok(()), Err)
}

/// Vehicles closer than `below` at their rest points or at the snapshot
/// settle to their centres.
fn mark_close(starts: &mut [Start], below: f64) {
    let mut close: Vec<(usize, u32, f64)> = Vec::new();
    let index: HashMap<u32, usize> = starts
        .iter()
        .enumerate()
        .map(|(i, s)| (s.measured.sysid, i))
        .collect();
    for_near_pairs(starts, |a, b| {
        if a.cell == TERMINAL || b.cell == TERMINAL {
            return;
        }
        let d =
            dist(a.rest_cells, b.rest_cells).min(dist(a.measured.pos_cells, b.measured.pos_cells));
        if d < below {
            close.push((index[&a.measured.sysid], b.measured.sysid, d));
            close.push((index[&b.measured.sysid], a.measured.sysid, d));
        }
    });
    for (i, other, d) in close {
        if starts[i].settle.is_none() {
            starts[i].settle = Some(SettleReason::Close {
                other,
                distance_cells: d,
            });
        }
    }
}

/// Level 2 from the start cells, with the offsets' forced first moves.
fn level2(
    starts: &mut [Start],
    policy: Policy,
    r: f64,
) -> Result<(DiscretePlan, Vec<Vehicle>), StartError> {
    let fleet: Vec<Vehicle> = starts
        .iter()
        .map(|s| Vehicle {
            sysid: s.measured.sysid,
            cell: s.cell,
        })
        .collect();
    let mut plan = discrete::plan_with(
        &fleet,
        &PlanOptions {
            policy,
            ..PlanOptions::default()
        },
    )?;
    let index: HashMap<u32, usize> = starts
        .iter()
        .enumerate()
        .map(|(i, s)| (s.measured.sysid, i))
        .collect();
    let misfit = |starts: &[Start], path: &VehiclePath| {
        let s = &starts[index[&path.sysid]];
        s.settle.is_none() && fits(&path.cells().collect::<Vec<_>>(), s.rest_cells, r).is_err()
    };
    let mut levels: BTreeSet<u32> = plan
        .paths
        .iter()
        .filter(|path| misfit(starts, path))
        .map(|path| path.start.level())
        .collect();
    if plan.hold_method.is_some() {
        // Holds interleave the levels: the misfits settle to their centres,
        // from which any path fits.
        for path in &plan.paths {
            if misfit(starts, path) {
                let s = &mut starts[index[&path.sysid]];
                s.settle = Some(SettleReason::Level2 {
                    level: path.start.level(),
                    offset_cells: signed_offset(s),
                    forced_axis: forced_axis(s, r).unwrap_or(0),
                });
            }
        }
        levels.clear();
    }
    for level in levels {
        let members: Vec<usize> = (0..plan.paths.len())
            .filter(|&k| plan.paths[k].start.level() == level)
            .collect();
        loop {
            let cells: Vec<Cell> = members.iter().map(|&k| plan.paths[k].start).collect();
            let forced: Vec<Option<Cell>> = members
                .iter()
                .map(|&k| {
                    let s = &starts[index[&plan.paths[k].sysid]];
                    if s.settle.is_some() {
                        return None;
                    }
                    forced_axis(s, r).map(|a| {
                        let c = s.cell;
                        if a == 0 {
                            Cell::new(c.x - c.x.signum(), c.y)
                        } else {
                            Cell::new(c.x, c.y - c.y.signum())
                        }
                    })
                })
                .collect();
            match exact::solve_level_forced(&cells, &forced) {
                exact::LevelSolution::Paths(ps) => {
                    for (&k, cells) in members.iter().zip(ps) {
                        let sysid = plan.paths[k].sysid;
                        plan.paths[k] = VehiclePath::from_cells(sysid, &cells);
                    }
                    break;
                }
                exact::LevelSolution::Blocked { .. } => {
                    // Settle the constrained vehicle with the lowest sysid
                    // and try again; with none constrained the level is
                    // the old, feasible one.
                    let Some(k) = members
                        .iter()
                        .zip(&forced)
                        .filter(|(_, f)| f.is_some())
                        .map(|(&k, _)| k)
                        .min_by_key(|&k| plan.paths[k].sysid)
                    else {
                        return Err(PlanError::SolverDisagreement {
                            level,
                            exact_feasible: false,
                            rule_feasible: true,
                        }
                        .into());
                    };
                    let s = &mut starts[index[&plan.paths[k].sysid]];
                    s.settle = Some(SettleReason::Level2 {
                        level,
                        offset_cells: signed_offset(s),
                        forced_axis: forced_axis(s, r).unwrap_or(0),
                    });
                }
            }
        }
    }
    Ok((plan, fleet))
}

/// The axis a start must move on first (its rest point is past the disc on
/// it), if any.
fn forced_axis(s: &Start, r: f64) -> Option<usize> {
    let o = s.offset_toward_terminal();
    (0..2).find(|&a| o[a] > r)
}

/// The settle pieces on [−S, 0] of every planned vehicle (in `planned`
/// order) for the shortest S in [`SETTLE_STEPS`] within the limits.
///
/// A vehicle's move is straight from its rest point to its start point
/// unless that brings it closer to another than they started: then it first
/// moves radially away from the other, inside its cells, and turns from
/// there (a crowded cell's leaver passing its keeper).
fn settle_phase(
    planned: &[&Start],
    p: &StartParams,
    a_brake: f64,
    required: f64,
) -> Result<(u32, Vec<Vec<Piece>>), StartError> {
    let mut why = String::new();
    let mut vias: Vec<Option<[f64; 2]>> = vec![None; planned.len()];
    let mut steps_k = 0;
    while let Some(&steps) = SETTLE_STEPS.get(steps_k) {
        steps_k += 1;
        let s = f64::from(steps);
        let mut all = Vec::with_capacity(planned.len());
        let mut ok = true;
        for (st, via) in planned.iter().zip(&vias) {
            let pieces = settle_pieces(st, *via, s, a_brake);
            let Some(pieces) = pieces else {
                ok = false;
                why = format!(
                    "vehicle {} needs more than {steps} steps to brake",
                    st.measured.sysid
                );
                break;
            };
            let spline = Spline {
                pieces: pieces.clone(),
            };
            let d = Demand::of(st.measured.sysid, &spline, p.cell_m, p.step_s);
            let moves = Spline {
                pieces: pieces
                    .iter()
                    .filter(|q| q.v0 == [0.0, 0.0])
                    .copied()
                    .collect(),
            };
            let gentle = Limits {
                max_accel_mps2: p.limits.max_accel_mps2 * SETTLE_ACCEL_FRACTION,
                ..p.limits
            };
            let dm = Demand::of(st.measured.sysid, &moves, p.cell_m, p.step_s);
            if let Err(e) =
                capability::check(&[d], &p.limits).and_then(|()| capability::check(&[dm], &gentle))
            {
                ok = false;
                why = e.to_string();
                break;
            }
            all.push(pieces);
        }
        if !ok {
            continue;
        }
        let splines: Vec<Spline> = all.iter().map(|ps| Spline { pieces: ps.clone() }).collect();
        let refs: Vec<&Spline> = splines.iter().collect();
        let sysids: Vec<u32> = planned.iter().map(|st| st.measured.sysid).collect();
        let bad = settle_separation(&sysids, &refs, required, -s);
        if let Some(v) = bad.first() {
            why = v.to_string();
            if let SettleViolation::TooClose { a, b, .. } = v
                && detour(planned, &mut vias, *a, *b).is_some()
            {
                // The same S again, with the detour.
                steps_k -= 1;
            }
            continue;
        }
        return Ok((steps, all));
    }
    Err(StartError::Settle {
        max_steps: *SETTLE_STEPS.last().expect("non-empty"),
        why,
    })
}

/// Gives the one of `a`, `b` that moves farther (and has no detour yet) a
/// via point radially away from the other's rest point, as far as its own
/// measured cell allows; its index, or `None` if both have one already.
fn detour(planned: &[&Start], vias: &mut [Option<[f64; 2]>], a: u32, b: u32) -> Option<usize> {
    let ia = planned.iter().position(|s| s.measured.sysid == a)?;
    let ib = planned.iter().position(|s| s.measured.sysid == b)?;
    let moves = |i: usize| dist(planned[i].rest_cells, planned[i].start_cells);
    let mut order = [(ia, ib), (ib, ia)];
    order.sort_by(|x, y| moves(y.0).total_cmp(&moves(x.0)));
    let (me, other) = order.into_iter().find(|(me, _)| vias[*me].is_none())?;
    let (p, q) = (planned[me].rest_cells, planned[other].rest_cells);
    let d = dist(p, q);
    let dir = if d > 1e-6 {
        [(p[0] - q[0]) / d, (p[1] - q[1]) / d]
    } else {
        // On top of each other: any direction is as good.
        [1.0, 0.0]
    };
    // As far out as 0.45 cells from the other, clipped into its measured
    // cell (a margin inside the border).
    let c = planned[me].measured_cell.centre();
    let mut via = [q[0] + dir[0] * 0.45, q[1] + dir[1] * 0.45];
    for k in 0..2 {
        via[k] = via[k].clamp(c[k] - 0.45, c[k] + 0.45);
    }
    vias[me] = Some(via);
    Some(me)
}

/// Brake (constant deceleration) to the rest point, then move at rest-to-rest
/// to the start point (through `via`, at rest there, if given), on [−s, 0];
/// `None` if braking takes longer than s.
fn settle_pieces(st: &Start, via: Option<[f64; 2]>, s: f64, a_brake: f64) -> Option<Vec<Piece>> {
    let v = st.measured.vel_cells_per_step;
    let speed = v[0].hypot(v[1]);
    let t_brake = if speed > 0.0 { speed / a_brake } else { 0.0 };
    if t_brake > s * 0.75 {
        return None;
    }
    let mut pieces = Vec::new();
    let mut t = -s;
    if t_brake > 0.0 {
        pieces.push(Piece {
            t0: t,
            t1: t + t_brake,
            p0: st.measured.pos_cells,
            v0: v,
            p1: st.rest_cells,
            v1: [0.0, 0.0],
        });
        t += t_brake;
    }
    let mut from = st.rest_cells;
    if let Some(v) = via {
        // Time split by length: the two legs at about the same pace.
        let (l1, l2) = (dist(from, v), dist(v, st.start_cells));
        let mid = t + (0.0 - t) * l1 / (l1 + l2).max(1e-9);
        pieces.push(Piece {
            t0: t,
            t1: mid,
            p0: from,
            v0: [0.0, 0.0],
            p1: v,
            v1: [0.0, 0.0],
        });
        t = mid;
        from = v;
    }
    pieces.push(Piece {
        t0: t,
        t1: 0.0,
        p0: from,
        v0: [0.0, 0.0],
        p1: st.start_cells,
        v1: [0.0, 0.0],
    });
    Some(pieces)
}

/// One settle-phase or junction failure of [`p1_settled`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettleViolation {
    #[error("vehicle {sysid}: the settle phase leaves its cells {lo}..{hi} at t = {t:.3} steps")]
    LeavesRegion {
        sysid: u32,
        lo: Cell,
        hi: Cell,
        t: f64,
    },
    #[error("vehicle {sysid}: the path is not continuous at t = {t:.3} steps")]
    Discontinuous { sysid: u32, t: f64 },
    #[error(
        "vehicles {a} and {b} come within {distance:.4} cells at t = {t:.3} steps of the settle phase \
         (they start {start:.4} apart; rho + 2 eps = {required})"
    )]
    TooClose {
        a: u32,
        b: u32,
        t: f64,
        distance: f64,
        start: f64,
        required: f64,
    },
    #[error("vehicle {sysid}: {what}")]
    Docking { sysid: u32, what: String },
}

/// [`p1_settled`]'s verdict.
#[derive(Debug, Clone)]
pub struct SettledReport {
    /// P1 of the docking part (t ≥ 0).
    pub docking: P1Report,
    pub violations: Vec<SettleViolation>,
    /// The settle phase's length in steps.
    pub settle_steps: f64,
}

impl SettledReport {
    pub fn holds(&self) -> bool {
        self.violations.is_empty()
    }
}

/// P1 for a plan with a settle phase at negative time, however it was made
/// (see the module docs). `regions[i]` is the box of cells vehicle i may use
/// while settling; `sysids` name the vehicles.
pub fn p1_settled(
    sysids: &[u32],
    waypoints: &[&[[f64; 2]]],
    splines: &[&Spline],
    regions: &[[Cell; 2]],
    epsilon: f64,
    rho: f64,
) -> SettledReport {
    let mut violations = Vec::new();
    let mut settle: Vec<Spline> = Vec::new();
    let mut dock: Vec<Spline> = Vec::new();
    let start = splines
        .iter()
        .map(|s| s.start_time())
        .fold(0.0f64, f64::min);
    for (i, s) in splines.iter().enumerate() {
        let sysid = sysids[i];
        let before: Vec<Piece> = s.pieces.iter().filter(|p| p.t1 <= 0.0).copied().collect();
        let after: Vec<Piece> = s.pieces.iter().filter(|p| p.t0 >= 0.0).copied().collect();
        if before.len() + after.len() != s.pieces.len() {
            violations.push(SettleViolation::Discontinuous { sysid, t: 0.0 });
        }
        if (s.start_time() - start).abs() > TOL && start < 0.0 {
            violations.push(SettleViolation::Discontinuous {
                sysid,
                t: s.start_time(),
            });
        }
        for w in s.pieces.windows(2) {
            let (a, b) = (w[0], w[1]);
            let gap = (a.t1 - b.t0).abs()
                + (0..2)
                    .map(|k| (a.p1[k] - b.p0[k]).abs() + (a.v1[k] - b.v0[k]).abs())
                    .sum::<f64>();
            if gap > 1e-9 {
                violations.push(SettleViolation::Discontinuous { sysid, t: a.t1 });
            }
        }
        let [lo, hi] = regions[i];
        for piece in &before {
            for a in 0..2 {
                let c = piece.coeffs(a);
                let h = piece.t1 - piece.t0;
                let (tmin, vmin) = poly::min_on(&c, 0.0, h);
                let (tmax, vmax) = poly::max_on(&c, 0.0, h);
                let (l, u) = if a == 0 {
                    (f64::from(lo.x) - 0.5, f64::from(hi.x) + 0.5)
                } else {
                    (f64::from(lo.y) - 0.5, f64::from(hi.y) + 0.5)
                };
                let t = if vmin < l - TOL {
                    Some(tmin)
                } else if vmax > u + TOL {
                    Some(tmax)
                } else {
                    None
                };
                if let Some(t) = t {
                    violations.push(SettleViolation::LeavesRegion {
                        sysid,
                        lo,
                        hi,
                        t: piece.t0 + t,
                    });
                }
            }
        }
        settle.push(Spline { pieces: before });
        dock.push(Spline { pieces: after });
    }
    let refs: Vec<&Spline> = dock.iter().collect();
    let docking = separation::check_p1(waypoints, &refs, epsilon, rho);
    for v in &docking.violations {
        violations.push(SettleViolation::Docking {
            sysid: match v {
                separation::P1Violation::Passage { vehicle, .. }
                | separation::P1Violation::NotMonotone { vehicle, .. }
                | separation::P1Violation::Length { vehicle, .. }
                | separation::P1Violation::TooClose { i: vehicle, .. } => sysids[*vehicle],
            },
            what: v.to_string(),
        });
    }
    if start < 0.0 {
        let refs: Vec<&Spline> = settle.iter().collect();
        violations.extend(settle_separation(sysids, &refs, rho + 2.0 * epsilon, start));
    }
    SettledReport {
        docking,
        violations,
        settle_steps: -start,
    }
}

/// The settle-window pairs that come closer than min(required, d₀).
fn settle_separation(
    sysids: &[u32],
    splines: &[&Spline],
    required: f64,
    start: f64,
) -> Vec<SettleViolation> {
    separation::close_pairs(splines, required)
        .into_iter()
        .filter_map(|m| {
            let d0 = dist(splines[m.i].position(start), splines[m.j].position(start));
            (m.distance < required.min(d0) - 1e-9).then_some(SettleViolation::TooClose {
                a: sysids[m.i],
                b: sysids[m.j],
                t: m.t,
                distance: m.distance,
                start: d0,
                required,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests;
