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
//!   total may exceed the minimum.
//!
//! Pure; depends on [`crate::hierarchy::grid`] and the sibling modules.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};

use super::assumption::{assign_axes, two_leg};
use super::{HoldMethod, PlanOptions, Vehicle, VehiclePath};
use crate::hierarchy::grid::{Cell, SemiAxis, TERMINAL};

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

/// The minimum-hold plan by A* over joint positions, or `None` when more
/// than `max_states` states would be stored.
pub fn exact_joint(fleet: &[Vehicle], max_states: usize) -> Option<Vec<VehiclePath>> {
    let n = fleet.len();
    let start: Vec<Cell> = fleet.iter().map(|v| v.cell).collect();
    let h = |s: &[Cell]| {
        let mut ls: Vec<u32> = s.iter().map(|c| c.level()).collect();
        dock_rate_bound(&mut ls)
    };
    // Arena of states: positions, parent, best cost.
    let mut states: Vec<(Vec<Cell>, usize, u64)> = vec![(start.clone(), usize::MAX, 0)];
    let mut index: HashMap<Vec<Cell>, usize> = HashMap::from([(start.clone(), 0)]);
    let mut heap = BinaryHeap::from([Reverse((h(&start), 0u64, 0usize))]);
    let mut next: Vec<Cell> = vec![TERMINAL; n];
    let mut succ: Vec<(Vec<Cell>, u64)> = Vec::new();
    while let Some(Reverse((_, g, i))) = heap.pop() {
        if g > states[i].2 {
            continue; // stale entry
        }
        if states[i].0.iter().all(|&c| c == TERMINAL) {
            return Some(reconstruct(fleet, &states, i));
        }
        succ.clear();
        let cur = states[i].0.clone();
        successors(&cur, 0, 0, &mut next, &mut succ);
        for (s, cost) in succ.drain(..) {
            let ng = g + cost;
            match index.get(&s) {
                Some(&j) if states[j].2 <= ng => {}
                Some(&j) => {
                    states[j].1 = i;
                    states[j].2 = ng;
                    heap.push(Reverse((ng + h(&s), ng, j)));
                }
                None => {
                    if states.len() >= max_states {
                        return None;
                    }
                    let j = states.len();
                    heap.push(Reverse((ng + h(&s), ng, j)));
                    index.insert(s.clone(), j);
                    states.push((s, i, ng));
                }
            }
        }
    }
    None // unreachable: waiting in place always leads to the goal eventually
}

/// All joint successors of `cur` (each vehicle holds or moves inward; docked
/// ones stay), with no two vehicles in one non-terminal cell; cost = holds.
fn successors(
    cur: &[Cell],
    k: usize,
    holds: u64,
    next: &mut Vec<Cell>,
    out: &mut Vec<(Vec<Cell>, u64)>,
) {
    if k == cur.len() {
        if holds < cur.iter().filter(|&&c| c != TERMINAL).count() as u64 {
            out.push((next.clone(), holds)); // everyone holding is a self-loop
        }
        return;
    }
    let c = cur[k];
    let free = |x: Cell, next: &[Cell]| x == TERMINAL || !next[..k].contains(&x);
    if c == TERMINAL {
        next[k] = TERMINAL;
        successors(cur, k + 1, holds, next, out);
        return;
    }
    for nb in c.inward_neighbours() {
        if free(nb, next) {
            next[k] = nb;
            successors(cur, k + 1, holds, next, out);
        }
    }
    if free(c, next) {
        next[k] = c;
        successors(cur, k + 1, holds + 1, next, out);
    }
}

fn reconstruct(
    fleet: &[Vehicle],
    states: &[(Vec<Cell>, usize, u64)],
    goal: usize,
) -> Vec<VehiclePath> {
    let mut chain = vec![goal];
    let mut cur = goal;
    while states[cur].1 != usize::MAX {
        cur = states[cur].1;
        chain.push(cur);
    }
    chain.reverse();
    fleet
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let mut cells: Vec<Cell> = Vec::new();
            for &s in &chain {
                let c = states[s].0[k];
                cells.push(c);
                if c == TERMINAL {
                    break;
                }
            }
            VehiclePath::from_cells(v.sysid, &cells)
        })
        .collect()
}

/// Occupied (step, cell) pairs of the paths fixed so far. Dense bitsets per
/// step when the fleet's box is small, a hash set otherwise.
struct Reservations {
    radius: i32,
    side: usize,
    dense: Option<Vec<Vec<u64>>>,
    sparse: HashSet<(u32, Cell)>,
    /// Last step with any reservation.
    horizon: u32,
}

impl Reservations {
    fn new(radius: u32) -> Self {
        let dense = radius <= 256;
        let side = 2 * radius as usize + 1;
        Reservations {
            radius: radius as i32,
            side,
            dense: dense.then(Vec::new),
            sparse: HashSet::new(),
            horizon: 0,
        }
    }

    fn bit(&self, c: Cell) -> usize {
        (c.y + self.radius) as usize * self.side + (c.x + self.radius) as usize
    }

    fn is_free(&self, step: u32, c: Cell) -> bool {
        if c == TERMINAL {
            return true;
        }
        match &self.dense {
            Some(d) => d.get(step as usize).is_none_or(|w| {
                let b = self.bit(c);
                w[b / 64] >> (b % 64) & 1 == 0
            }),
            None => !self.sparse.contains(&(step, c)),
        }
    }

    fn reserve_path(&mut self, p: &VehiclePath) {
        for (k, c) in p.cells().enumerate() {
            if c == TERMINAL {
                break;
            }
            let k = k as u32;
            self.horizon = self.horizon.max(k);
            let b = self.bit_if_dense(c);
            match (&mut self.dense, b) {
                (Some(d), Some(b)) => {
                    let words = (self.side * self.side).div_ceil(64);
                    while d.len() <= k as usize {
                        d.push(vec![0; words]);
                    }
                    d[k as usize][b / 64] |= 1 << (b % 64);
                }
                _ => {
                    self.sparse.insert((k, c));
                }
            }
        }
    }

    fn bit_if_dense(&self, c: Cell) -> Option<usize> {
        self.dense.as_ref().map(|_| self.bit(c))
    }

    fn path_is_free(&self, p: &VehiclePath) -> bool {
        p.cells()
            .enumerate()
            .all(|(k, c)| self.is_free(k as u32, c))
    }
}

/// Cells (area) up to which a vehicle's earliest path is found by the
/// space-time BFS; beyond it, two-leg paths with holds at the start are
/// tried instead (still sound, less economical).
const BFS_MAX_AREA: u64 = 1 << 16;

/// Prioritized planning (see the module header). Sound for any fleet with
/// distinct non-terminal start cells.
pub fn prioritized(fleet: &[Vehicle]) -> Vec<VehiclePath> {
    let mut order: Vec<Vehicle> = fleet.to_vec();
    order.sort_by_key(|v| (v.cell.level(), v.sysid));
    let radius = order.last().map_or(0, |v| v.cell.level());
    let mut res = Reservations::new(radius);
    let mut bfs = Bfs::default();
    let mut out = Vec::with_capacity(order.len());
    for group in order.chunk_by(|a, b| a.cell.level() == b.cell.level()) {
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
                    let found = if area <= BFS_MAX_AREA {
                        bfs.earliest(v, &res)
                    } else {
                        None
                    };
                    found.unwrap_or_else(|| start_holds(v, &res))
                }
            };
            res.reserve_path(&path);
            out.push(path);
        }
    }
    out
}

/// The two-leg path with the fewest start holds that is free.
fn start_holds(v: Vehicle, res: &Reservations) -> VehiclePath {
    let axes: Vec<SemiAxis> = SemiAxis::ALL
        .into_iter()
        .filter(|&a| v.cell.can_reach(a))
        .collect();
    let mut h = 0;
    loop {
        for &a in &axes {
            let p = two_leg(v.sysid, v.cell, a, h);
            if res.path_is_free(&p) {
                return p;
            }
        }
        // Past the horizon every path is free, so this ends.
        h += 1;
    }
}

/// Reusable buffers of the space-time BFS.
#[derive(Default)]
struct Bfs {
    layers: Vec<Vec<bool>>,
}

impl Bfs {
    /// The earliest-docking path of `v` given the reservations, holds
    /// anywhere; moves are preferred over holds near the end, so holds come
    /// as early as possible. `None` only if the start is taken at step 0.
    fn earliest(&mut self, v: Vehicle, res: &Reservations) -> Option<VehiclePath> {
        let (w, hgt) = (
            v.cell.x.unsigned_abs() as usize + 1,
            v.cell.y.unsigned_abs() as usize + 1,
        );
        let (sx, sy) = (v.cell.x.signum(), v.cell.y.signum());
        let cell = |i: usize, j: usize| Cell::new(sx * i as i32, sy * j as i32);
        let start = (w - 1) + (hgt - 1) * w;
        if !res.is_free(0, v.cell) {
            return None;
        }
        let limit = res.horizon + v.cell.level() + 2;
        let mut t = 0usize;
        self.ensure(0, w * hgt);
        self.layers[0].fill(false);
        self.layers[0][start] = true;
        loop {
            if self.layers[t][0] {
                break;
            }
            if t as u32 > limit {
                return None;
            }
            self.ensure(t + 1, w * hgt);
            let (before, after) = self.layers.split_at_mut(t + 1);
            let cur = &before[t];
            let nxt = &mut after[0];
            let mut any = false;
            for j in 0..hgt {
                for i in 0..w {
                    let k = i + j * w;
                    let reach = cur[k] || (i + 1 < w && cur[k + 1]) || (j + 1 < hgt && cur[k + w]);
                    let ok = reach && res.is_free(t as u32 + 1, cell(i, j));
                    nxt[k] = ok;
                    any |= ok;
                }
            }
            if !any {
                return None;
            }
            t += 1;
        }
        // Backtrack from the terminal at step t.
        let mut cells = vec![TERMINAL; t + 1];
        let (mut i, mut j) = (0usize, 0usize);
        for s in (1..=t).rev() {
            let prev = &self.layers[s - 1];
            if i + 1 < w && prev[(i + 1) + j * w] {
                i += 1;
            } else if j + 1 < hgt && prev[i + (j + 1) * w] {
                j += 1;
            } // else: hold, (i, j) unchanged
            cells[s - 1] = cell(i, j);
        }
        Some(VehiclePath::from_cells(v.sysid, &cells))
    }

    fn ensure(&mut self, t: usize, size: usize) {
        while self.layers.len() <= t {
            self.layers.push(Vec::new());
        }
        if self.layers[t].len() != size {
            self.layers[t] = vec![false; size];
        }
    }
}
