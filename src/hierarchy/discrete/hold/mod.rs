//! Policy `hold`: vehicles may spend steps in place so that the whole fleet
//! docks with no shared cell at any step, with as few hold steps as possible.
//!
//! Once a vehicle holds, levels interact: a vehicle from level d holding h
//! steps sits at level d while vehicles from levels d..d+h pass through it.
//! So the fleet is planned as a whole, two ways:
//! - [`exact_joint`]: A* over joint positions (state = every vehicle's cell;
//!   the problem has no clock, so the cost-to-go depends on positions only),
//!   any hold placement, cost = hold steps, with the admissible and
//!   consistent bound "at most four vehicles dock per step" (the terminal has
//!   four level-1 neighbours). Optimal; used on small fleets.
//! - [`prioritized`]: vehicles in ascending start level, each taking its
//!   earliest-docking path given the paths already fixed (a space-time BFS
//!   over the cells between it and the terminal, holds anywhere). Sound and
//!   complete: a lower-level vehicle never enters a higher level's cells,
//!   and a same-level one never enters another's start cell, so a vehicle
//!   can always wait at its start until the way is clear. A heuristic: the
//!   total may exceed the minimum. Levels that satisfy Assumption 3.1 and lie
//!   beyond every held path's reach keep their constructive paths without
//!   reservations, so huge, mostly feasible fleets stay cheap. Cost: a BFS
//!   is O(rows × ⌈width/64⌉ × steps) word operations for a vehicle's box of
//!   (|x| + 1) × (|y| + 1) cells — the reservations are bitsets per closed
//!   quadrant, so one word holds 64 cells of a box row — instead of one
//!   lookup per cell and step (same paths: the cell-by-cell planner is
//!   kept as the test oracle `reference.rs`).
//!
//! [`holds_lower_bound`] (four docks per step) bounds any plan's total from
//! below; a heuristic result that meets it is optimal. Measured: on 62
//! small random fleets that need holds the heuristic was 1 hold above the
//! minimum once; on 1,000 vehicles within radius 60 it is 0.6 % above the
//! bound.
//!
//! Files: this one (the entry point, the bound, the prioritized planner
//! and its start-hold fallback); `joint.rs` (the exact A*);
//! `reservations.rs` (the occupied (step, cell) pairs the prioritized
//! planner searches around); `bfs.rs` (its word-parallel space-time BFS);
//! `reference.rs` and `tests.rs` (test-only).
//!
//! Pure; depends on [`crate::hierarchy::grid`] and the sibling modules.

mod bfs;
mod joint;
mod reservations;

#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;

use super::assumption::{assign_axes, constructive_paths, two_leg};
use super::{HoldMethod, PlanOptions, Vehicle, VehiclePath};
use crate::hierarchy::grid::{Cell, SemiAxis};
use bfs::Bfs;
pub use joint::exact_joint;
use reservations::{Reservations, timeline_word};

/// Plans the fleet (no vehicle in the terminal cell) under `hold`; the paths
/// come back ordered by start level, then sysid.
pub fn plan_holds(active: &[Vehicle], opts: &PlanOptions) -> (Vec<VehiclePath>, HoldMethod) {
    let (mut paths, method) = if active.len() <= opts.exact_hold_max_vehicles {
        match exact_joint(active, opts.exact_hold_max_states) {
            Some(p) => (p, HoldMethod::Exact),
            None => (prioritized(active), HoldMethod::Heuristic),
        }
    } else {
        (prioritized(active), HoldMethod::Heuristic)
    };
    paths.sort_by_key(|p| (p.start.level(), p.sysid));
    (paths, method)
}

/// A lower bound on the total hold steps of any plan for `fleet`: the
/// terminal has four level-1 neighbours, so at most four vehicles dock per
/// step. Shown next to heuristic results to bound their excess.
pub fn holds_lower_bound(fleet: &[Vehicle]) -> u64 {
    let mut levels: Vec<u32> = fleet.iter().map(|v| v.cell.level()).collect();
    dock_rate_bound(&mut levels)
}

/// Lower bound on the hold steps still needed by vehicles at `levels`
/// (remaining distances; 0 = docked): at most four vehicles dock per step.
fn dock_rate_bound(levels: &mut [u32]) -> u64 {
    levels.sort_unstable();
    let mut bound = 0u64;
    let mut slot_time = 0u32;
    let mut used = 0u32;
    for &l in levels.iter().filter(|&&l| l > 0) {
        if l > slot_time {
            slot_time = l;
            used = 0;
        }
        if used == 4 {
            slot_time += 1;
            used = 0;
        }
        used += 1;
        bound += u64::from(slot_time - l);
    }
    bound
}

/// Work (cells × steps) up to which a vehicle's earliest path is found by
/// the space-time BFS; beyond it, two-leg paths with holds at the start are
/// tried instead (still sound, less economical).
const BFS_MAX_WORK: u64 = 1 << 22;

/// Prioritized planning (see the module header). Sound for any fleet with
/// distinct non-terminal start cells.
pub fn prioritized(fleet: &[Vehicle]) -> Vec<VehiclePath> {
    let mut order: Vec<Vehicle> = fleet.to_vec();
    order.sort_by_key(|v| (v.cell.level(), v.sysid));
    let radius = order.last().map_or(0, |v| v.cell.level());
    let mut res = Reservations::new(radius);
    let mut bfs = Bfs::default();
    let mut out = Vec::with_capacity(order.len());
    // The largest dock step of any reserved path. At a conflict two vehicles
    // have equal step + level, which is a vehicle's start level plus its
    // holds so far; so a level d > reach that satisfies Assumption 3.1 can
    // neither meet a path fixed so far nor any later one (whose values are
    // all > d) with its zero-hold paths: those need no reservations, which
    // keeps huge, mostly feasible fleets cheap.
    let mut reach = 0u32;
    for group in order.chunk_by(|a, b| a.cell.level() == b.cell.level()) {
        let level = group[0].cell.level();
        if level > reach
            && let Some(paths) = constructive_paths(group)
        {
            out.extend(paths);
            continue;
        }
        // Within a level, a maximum semi-axis assignment goes first: those
        // vehicles can usually keep their zero-hold two-leg paths.
        let cells: Vec<Cell> = group.iter().map(|v| v.cell).collect();
        let axes = assign_axes(&cells);
        let mut ranked: Vec<(Option<SemiAxis>, Vehicle)> =
            axes.into_iter().zip(group.iter().copied()).collect();
        ranked.sort_by_key(|(a, _)| a.is_none());
        for (axis, v) in ranked {
            let preferred = axis.map(|a| two_leg(v.sysid, v.cell, a, 0));
            let path = match preferred {
                Some(p) if res.path_is_free(&p) => p,
                _ => {
                    let area = (u64::from(v.cell.x.unsigned_abs()) + 1)
                        * (u64::from(v.cell.y.unsigned_abs()) + 1);
                    let steps = u64::from(v.cell.level()) + u64::from(res.horizon) + 2;
                    let found = if area * steps <= BFS_MAX_WORK {
                        bfs.earliest(v, &res)
                    } else {
                        None
                    };
                    found.unwrap_or_else(|| start_holds(v, &res))
                }
            };
            res.reserve_path(&path);
            reach = reach.max(path.dock_step());
            out.push(path);
        }
    }
    out
}

/// A two-leg path's k-th move cell (k ≥ 1) and its timeline, if reserved.
type Move<'a> = (u32, &'a [u64]);

/// The two-leg path with the fewest start holds that is free (the first
/// free one in `SemiAxis::ALL` order at that count).
///
/// A candidate with h start holds is the start cell at steps 0..=h (never
/// reserved: lower levels never enter it, a same level's paths never touch
/// it), then the axis's k-th move cell at step h + k. So 64 values of h are
/// tried at once: h0 + b is ruled out for an axis when bit b of some move
/// cell's timeline from step h0 + k is set. Checking each h cell by cell
/// instead cost a vehicle holding h steps O(h × level) lookups.
fn start_holds(v: Vehicle, res: &Reservations) -> VehiclePath {
    let moves: Vec<(SemiAxis, Vec<Move>)> = SemiAxis::ALL
        .into_iter()
        .filter(|&a| v.cell.can_reach(a))
        .map(|a| {
            let cells = two_leg(v.sysid, v.cell, a, 0)
                .cells()
                .enumerate()
                .skip(1)
                .filter_map(|(k, c)| res.timelines.get(&c).map(|t| (k as u32, t.as_slice())))
                .collect();
            (a, cells)
        })
        .collect();
    debug_assert!(!res.timelines.contains_key(&v.cell), "start {v:?} reserved");
    let mut h0 = 0u32;
    loop {
        let free: Vec<u64> = moves
            .iter()
            .map(|(_, cells)| {
                !cells
                    .iter()
                    .fold(0, |taken, &(k, t)| taken | timeline_word(t, h0 + k))
            })
            .collect();
        let any = free.iter().fold(0, |a, f| a | f);
        if any != 0 {
            let b = any.trailing_zeros();
            let (a, _) = moves
                .iter()
                .zip(&free)
                .find(|(_, f)| *f >> b & 1 == 1)
                .expect("some axis is free at b")
                .0;
            return two_leg(v.sysid, v.cell, *a, h0 + b);
        }
        // Past the horizon every path is free, so this ends.
        h0 += 64;
    }
}
