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
//!   kept as the test oracle `hold_reference.rs`).
//!
//! [`holds_lower_bound`] (four docks per step) bounds any plan's total from
//! below; a heuristic result that meets it is optimal. Measured: on 62
//! small random fleets that need holds the heuristic was 1 hold above the
//! minimum once; on 1,000 vehicles within radius 60 it is 0.6 % above the
//! bound.
//!
//! Pure; depends on [`crate::hierarchy::grid`] and the sibling modules.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};

use super::assumption::{assign_axes, constructive_paths, two_leg};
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

/// Occupied (step, cell) pairs of the paths fixed so far. Cells with both
/// coordinates within `radius` of the terminal (where the traffic is) are
/// dense bitsets laid out per closed quadrant: bit i of row j of quadrant
/// (sx, sy) is the cell (sx·i, sy·j), so the space-time BFS of a vehicle in
/// that quadrant reads 64 cells of a row of its box in one word. A cell on
/// an axis lies in two quadrants and is set in both (the terminal is never
/// reserved). Cells beyond are in a hash set.
///
/// The same pairs are also kept per cell as a bitset over steps (its
/// timeline), which the start-hold fallback reads 64 steps at a time.
struct Reservations {
    radius: usize,
    /// Words per quadrant row (radius + 1 bits).
    row_words: usize,
    /// Per step: 4 quadrants × (radius + 1) rows × `row_words`.
    dense: Vec<u64>,
    sparse: HashSet<(u32, Cell)>,
    /// Per reserved cell: bit k of word k / 64 is set when it is taken at
    /// step k.
    timelines: HashMap<Cell, Vec<u64>>,
    /// Last step with any reservation.
    horizon: u32,
}

/// Bits `from..from + 64` of a timeline (bit b = step from + b; zero past
/// its end).
fn timeline_word(t: &[u64], from: u32) -> u64 {
    let (w, b) = ((from / 64) as usize, from % 64);
    let lo = t.get(w).map_or(0, |x| x >> b);
    let hi = if b == 0 {
        0
    } else {
        t.get(w + 1).map_or(0, |x| x << (64 - b))
    };
    lo | hi
}

/// The largest radius kept dense: 4 × 257 rows × 5 words = 41 KB per step
/// (a random fleet within radius 200 holding for 2,700 steps: 69 MB). Beyond
/// it the hash set costs one lookup per cell and step.
const DENSE_MAX_RADIUS: u32 = 256;

/// The index of the closed quadrant (sx, sy); a zero sign counts as +.
fn quadrant(sx: i32, sy: i32) -> usize {
    usize::from(sx < 0) + 2 * usize::from(sy < 0)
}

impl Reservations {
    fn new(radius: u32) -> Self {
        let radius = radius.min(DENSE_MAX_RADIUS) as usize;
        Reservations {
            radius,
            row_words: (radius + 1).div_ceil(64),
            dense: Vec::new(),
            sparse: HashSet::new(),
            timelines: HashMap::new(),
            horizon: 0,
        }
    }

    /// Marks `c` taken at steps `from..=to` in its timeline.
    fn mark_timeline(&mut self, c: Cell, from: u32, to: u32) {
        let t = self.timelines.entry(c).or_default();
        let need = (to / 64) as usize + 1;
        if t.len() < need {
            t.resize(need, 0);
        }
        for k in from..=to {
            t[(k / 64) as usize] |= 1 << (k % 64);
        }
    }

    fn step_words(&self) -> usize {
        4 * (self.radius + 1) * self.row_words
    }

    /// Where row `j` of quadrant `q` at `step` starts in `dense`, if stored.
    fn row(&self, step: usize, q: usize, j: usize) -> Option<usize> {
        let at = ((step * 4 + q) * (self.radius + 1) + j) * self.row_words;
        (j <= self.radius && at < self.dense.len()).then_some(at)
    }

    fn is_free(&self, step: u32, c: Cell) -> bool {
        if c == TERMINAL || step > self.horizon {
            return true;
        }
        let (i, j) = (c.x.unsigned_abs() as usize, c.y.unsigned_abs() as usize);
        if i <= self.radius && j <= self.radius {
            self.row(step as usize, quadrant(c.x, c.y), j)
                .is_none_or(|at| self.dense[at + i / 64] >> (i % 64) & 1 == 0)
        } else {
            !self.sparse.contains(&(step, c))
        }
    }

    /// Bits 0..`bits` of word `word` of row `j` in quadrant (sx, sy) (signs
    /// ±1) at `step`: bit b is set where cell (sx·i, sy·j), i = 64·word + b,
    /// is taken.
    fn taken_word(
        &self,
        step: u32,
        (sx, sy): (i32, i32),
        j: usize,
        word: usize,
        bits: usize,
    ) -> u64 {
        if step > self.horizon {
            return 0;
        }
        let mut taken = self
            .row(step as usize, quadrant(sx, sy), j)
            .filter(|_| word < self.row_words)
            .map_or(0, |at| self.dense[at + word]);
        let lo = 64 * word;
        if !self.sparse.is_empty() && (j > self.radius || lo + bits > self.radius + 1) {
            for b in 0..bits {
                let i = lo + b;
                if (i > self.radius || j > self.radius)
                    && self
                        .sparse
                        .contains(&(step, Cell::new(sx * i as i32, sy * j as i32)))
                {
                    taken |= 1 << b;
                }
            }
        }
        taken
    }

    /// For a box of `w` × `hgt` cells in quadrant (sx, sy) that lies within
    /// the dense radius: `Some(None)` when nothing is reserved at `step`,
    /// else `Some(rows)` with row j's words at `j * row_words`. `None` when
    /// the box reaches beyond the dense radius (ask [`Self::taken_word`]).
    fn quadrant_rows(
        &self,
        step: u32,
        (sx, sy): (i32, i32),
        w: usize,
        hgt: usize,
    ) -> Option<Option<&[u64]>> {
        if w > self.radius + 1 || hgt > self.radius + 1 {
            return None;
        }
        if step > self.horizon {
            return Some(None);
        }
        let len = (self.radius + 1) * self.row_words;
        let at = (step as usize * 4 + quadrant(sx, sy)) * len;
        Some(self.dense.get(at..at + len))
    }

    fn reserve_path(&mut self, p: &VehiclePath) {
        // Timelines: one span of steps per cell the path stays in.
        let (mut c, mut from, mut k) = (p.start, 0u32, 0u32);
        for r in &p.runs {
            if c == TERMINAL {
                break;
            }
            if r.is_hold() {
                k += r.len;
                continue;
            }
            for _ in 0..r.len {
                self.mark_timeline(c, from, k);
                c = Cell::new(c.x + i32::from(r.dx), c.y + i32::from(r.dy));
                k += 1;
                from = k;
                if c == TERMINAL {
                    break;
                }
            }
        }
        if c != TERMINAL {
            self.mark_timeline(c, from, k);
        }
        for (k, c) in p.cells().enumerate() {
            if c == TERMINAL {
                break;
            }
            self.horizon = self.horizon.max(k as u32);
            let (i, j) = (c.x.unsigned_abs() as usize, c.y.unsigned_abs() as usize);
            if i <= self.radius && j <= self.radius {
                let need = (k + 1) * self.step_words();
                if self.dense.len() < need {
                    self.dense.resize(need, 0);
                }
                let signs = |s: i32| if s == 0 { [1, -1] } else { [s, s] };
                for sx in signs(c.x.signum()) {
                    for sy in signs(c.y.signum()) {
                        let at = self.row(k, quadrant(sx, sy), j).expect("resized");
                        self.dense[at + i / 64] |= 1 << (i % 64);
                    }
                }
            } else {
                self.sparse.insert((k as u32, c));
            }
        }
    }

    fn path_is_free(&self, p: &VehiclePath) -> bool {
        p.cells()
            .enumerate()
            .all(|(k, c)| self.is_free(k as u32, c))
    }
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
    let moves: Vec<(SemiAxis, Vec<(u32, &[u64])>)> = SemiAxis::ALL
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

/// Reusable buffers of the space-time BFS: per step, the reachable cells of
/// the vehicle's box as `hgt` rows of bit words (bit i of row j = box cell
/// (i, j), |x| = i, |y| = j).
#[derive(Default)]
struct Bfs {
    layers: Vec<Vec<u64>>,
}

impl Bfs {
    /// The earliest-docking path of `v` given the reservations, holds
    /// anywhere; moves are preferred over holds near the end, so holds come
    /// as early as possible. `None` only if the start is taken at step 0.
    ///
    /// One step of the BFS is word-parallel: a box cell is reachable at
    /// t + 1 if it, its outer x-neighbour (bit i + 1) or its outer
    /// y-neighbour (row j + 1) is reachable at t, and it is free at t + 1.
    fn earliest(&mut self, v: Vehicle, res: &Reservations) -> Option<VehiclePath> {
        let (w, hgt) = (
            v.cell.x.unsigned_abs() as usize + 1,
            v.cell.y.unsigned_abs() as usize + 1,
        );
        let (sx, sy) = (v.cell.x.signum(), v.cell.y.signum());
        let cell = |i: usize, j: usize| Cell::new(sx * i as i32, sy * j as i32);
        // The box's quadrant; on an axis either side holds the same cells.
        let signs = (if sx == 0 { 1 } else { sx }, if sy == 0 { 1 } else { sy });
        let words = w.div_ceil(64);
        let bits = |k: usize| (w - 64 * k).min(64);
        let mask = |k: usize| u64::MAX >> (64 - bits(k));
        let reached =
            |layer: &[u64], i: usize, j: usize| layer[j * words + i / 64] >> (i % 64) & 1 == 1;
        if !res.is_free(0, v.cell) {
            return None;
        }
        let limit = res.horizon + v.cell.level() + 2;
        let mut t = 0usize;
        self.ensure(0, words * hgt);
        self.layers[0].fill(0);
        self.layers[0][(hgt - 1) * words + (w - 1) / 64] = 1 << ((w - 1) % 64);
        loop {
            if self.layers[t][0] & 1 == 1 {
                break;
            }
            if t as u32 > limit {
                return None;
            }
            self.ensure(t + 1, words * hgt);
            let (before, after) = self.layers.split_at_mut(t + 1);
            let cur = &before[t];
            let nxt = &mut after[0];
            let mut any = 0u64;
            // A box inside the dense radius reads its quadrant's rows
            // directly; one beyond it asks `taken_word`, which also looks
            // in the hash set.
            let dense = res.quadrant_rows(t as u32 + 1, signs, w, hgt);
            for j in 0..hgt {
                let row = j * words;
                for k in 0..words {
                    let here = cur[row + k];
                    let carry = if k + 1 < words {
                        cur[row + k + 1] << 63
                    } else {
                        0
                    };
                    let outer_y = if j + 1 < hgt { cur[row + words + k] } else { 0 };
                    let reach = (here | here >> 1 | carry | outer_y) & mask(k);
                    // Nothing reaches these cells: skip reading what is
                    // taken there (most rows of a long wait).
                    let taken = match dense {
                        _ if reach == 0 => 0,
                        Some(None) => 0,
                        Some(Some(rows)) => rows[j * res.row_words + k],
                        None => res.taken_word(t as u32 + 1, signs, j, k, bits(k)),
                    };
                    let word = reach & !taken;
                    nxt[row + k] = word;
                    any |= word;
                }
            }
            if any == 0 {
                return None;
            }
            t += 1;
        }
        // Backtrack from the terminal at step t.
        let mut cells = vec![TERMINAL; t + 1];
        let (mut i, mut j) = (0usize, 0usize);
        for s in (1..=t).rev() {
            let prev = &self.layers[s - 1];
            if i + 1 < w && reached(prev, i + 1, j) {
                i += 1;
            } else if j + 1 < hgt && reached(prev, i, j + 1) {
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
        // Every word of a layer past the first is overwritten before it is
        // read, so the buffer only needs the size (reused, not reallocated).
        self.layers[t].resize(size, 0);
    }
}

#[cfg(test)]
#[path = "hold_reference.rs"]
mod reference;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::discrete::{DiscretePlan, Policy, fleets, p2, p2_for_fleet, plan_with};

    use crate::hierarchy::discrete::test_util::v;

    fn plan_of(paths: Vec<VehiclePath>) -> DiscretePlan {
        crate::hierarchy::discrete::test_util::plan_of(Policy::Hold, paths)
    }

    /// Every path from `c` with exactly `h` holds placed anywhere before
    /// docking (independent of the planner: plain enumeration).
    fn all_paths(
        c: Cell,
        h: u32,
        start_only: bool,
        prefix: &mut Vec<Cell>,
        out: &mut Vec<Vec<Cell>>,
    ) {
        prefix.push(c);
        if c == TERMINAL {
            if h == 0 {
                out.push(prefix.clone());
            }
        } else {
            if h > 0 {
                all_paths(c, h - 1, start_only, prefix, out);
            }
            // With holds only at the start, no hold may follow a move.
            if !(start_only && h > 0) {
                for n in c.inward_neighbours() {
                    all_paths(n, h, start_only, prefix, out);
                }
            }
        }
        prefix.pop();
    }

    fn fits(path: &[Cell], taken: &HashSet<(usize, Cell)>) -> bool {
        path.iter()
            .enumerate()
            .all(|(k, &c)| c == TERMINAL || !taken.contains(&(k, c)))
    }

    fn search(
        fleet: &[Vehicle],
        i: usize,
        budget: u32,
        start_only: bool,
        taken: &mut HashSet<(usize, Cell)>,
    ) -> bool {
        if i == fleet.len() {
            return true;
        }
        for h in 0..=budget {
            let mut paths = Vec::new();
            all_paths(fleet[i].cell, h, start_only, &mut Vec::new(), &mut paths);
            for p in paths {
                if !fits(&p, taken) {
                    continue;
                }
                let keys: Vec<(usize, Cell)> = p
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| **c != TERMINAL)
                    .map(|(k, &c)| (k, c))
                    .collect();
                taken.extend(keys.iter().copied());
                let ok = search(fleet, i + 1, budget - h, start_only, taken);
                for k in &keys {
                    taken.remove(k);
                }
                if ok {
                    return true;
                }
            }
        }
        false
    }

    /// The minimum total hold steps by brute force over hold placements.
    fn brute_min(fleet: &[Vehicle], start_only: bool) -> u32 {
        (0..)
            .find(|&h| search(fleet, 0, h, start_only, &mut HashSet::new()))
            .unwrap()
    }

    fn small_fleets() -> Vec<Vec<Vehicle>> {
        let mut out = vec![
            vec![v(1, 3, 0), v(2, 2, 1), v(3, 1, 2)], // Figure 1 (a)
            vec![
                v(1, 2, 1),
                v(2, 1, 2),
                v(3, -1, 2),
                v(4, -2, -1),
                v(5, 1, -2),
            ], // (b)
            vec![v(1, 3, 0), v(2, 1, 2), v(3, -1, 2), v(4, -3, 0)], // (c)
            vec![
                v(1, 0, 1),
                v(2, 0, 2),
                v(3, 0, 3),
                v(4, 1, 1),
                v(5, 1, 2),
                v(6, 2, 1),
            ],
        ];
        for seed in 0..60 {
            let n = 2 + (seed as usize % 5);
            out.push(fleets::random_fleet(seed, n, 3));
        }
        out
    }

    #[test]
    fn exact_hold_plans_match_brute_force_minimum() {
        for fleet in small_fleets() {
            let paths = exact_joint(&fleet, 1_000_000).expect("within budget");
            let plan = plan_of(paths);
            let r = p2(&plan);
            assert!(r.ok(), "{fleet:?}: {r:?}");
            let brute = brute_min(&fleet, false);
            assert_eq!(r.total_holds, u64::from(brute), "{fleet:?}");
            // The heuristic is sound and never beats the minimum.
            let h = plan_of(prioritized(&fleet));
            let rh = p2(&h);
            assert!(rh.ok(), "{fleet:?}: {rh:?}");
            assert!(rh.total_holds >= r.total_holds);
        }
    }

    /// Whether holding only at the start loses anything is checked, not
    /// assumed: on every small fleet here (and on 20,000 random fleets of 5-8
    /// vehicles within radius 2-5 in a one-off release-mode exploration with
    /// this same brute force) the minimum with start-only holds equalled the
    /// minimum over all hold placements. The planners do not rely on it: the
    /// exact joint search and the heuristic both place holds anywhere.
    #[test]
    fn start_only_holds_reach_the_minimum_on_small_fleets() {
        for fleet in small_fleets() {
            let general = brute_min(&fleet, false);
            let start_only = brute_min(&fleet, true);
            assert_eq!(general, start_only, "{fleet:?}");
        }
        // The brute force does tell the two apart when holds are needed.
        let f = [v(1, 3, 0), v(2, 2, 1), v(3, 1, 2)];
        assert_eq!(brute_min(&f, false), 1);
    }

    /// Six vehicles are always within the exact search's default budget,
    /// even packed into one quadrant far out or spread over many levels.
    #[test]
    fn six_vehicle_fleets_are_solved_exactly() {
        let hard = [
            vec![
                v(1, 6, 0),
                v(2, 5, 1),
                v(3, 4, 2),
                v(4, 3, 3),
                v(5, 2, 4),
                v(6, 1, 5),
            ],
            vec![
                v(1, 0, 6),
                v(2, 0, 5),
                v(3, 0, 4),
                v(4, 0, 3),
                v(5, 0, 2),
                v(6, 0, 1),
            ],
            vec![
                v(1, 8, 0),
                v(2, 7, 1),
                v(3, 1, 1),
                v(4, 2, 1),
                v(5, 1, 2),
                v(6, 6, 2),
            ],
        ];
        let random = (0..20).map(|s| fleets::random_fleet(100 + s, 6, 8));
        for fleet in hard.into_iter().chain(random) {
            let opts = PlanOptions {
                policy: Policy::Hold,
                ..PlanOptions::default()
            };
            let plan = plan_with(&fleet, &opts).unwrap();
            let r = p2(&plan);
            assert!(r.ok(), "{fleet:?}: {r:?}");
            if !plan.blocked.is_empty() {
                assert_eq!(plan.hold_method, Some(HoldMethod::Exact), "{fleet:?}");
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 64,
            // Deterministic: the same cases on every run and machine.
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x6d61_7664_6f63_6b32),
            ..proptest::prelude::ProptestConfig::default()
        })]

        /// Under `hold` every random fleet docks entirely with P2, holds only
        /// where Assumption 3.1 fails, and the holds never beat the
        /// throughput bound of the terminal.
        #[test]
        fn hold_docks_every_random_fleet(seed in 0u64..1_000_000, count in 1usize..80, radius in 1u32..10) {
            let fleet = fleets::random_fleet(seed, count, radius);
            let opts = PlanOptions { policy: Policy::Hold, ..PlanOptions::default() };
            let plan = plan_with(&fleet, &opts).unwrap();
            let r = p2_for_fleet(&plan, &fleet);
            proptest::prop_assert!(r.ok(), "{:?}", r.violations.first());
            proptest::prop_assert_eq!(plan.paths.len(), fleet.len());
            proptest::prop_assert_eq!(plan.blocked.is_empty(), r.total_holds == 0);
            let mut levels: Vec<u32> = fleet.iter().map(|v| v.cell.level()).collect();
            proptest::prop_assert!(r.total_holds >= dock_rate_bound(&mut levels));
        }
    }

    #[test]
    fn dock_rate_bound_is_a_lower_bound() {
        // Six vehicles at level 1..: at most four dock per step.
        assert_eq!(dock_rate_bound(&mut [1, 1, 1, 1, 1, 1]), 2);
        assert_eq!(dock_rate_bound(&mut [0, 2, 1]), 0);
        // Nine at level 3: four dock at 3, four at 4 (one hold each), one at 5.
        assert_eq!(dock_rate_bound(&mut [3; 9]), 6);
    }

    #[test]
    fn heuristic_docks_dense_random_fleets() {
        for seed in 0..10 {
            let fleet = fleets::random_fleet(seed, 150, 10);
            let opts = PlanOptions {
                policy: Policy::Hold,
                ..PlanOptions::default()
            };
            let plan = plan_with(&fleet, &opts).unwrap();
            assert_eq!(plan.hold_method, Some(HoldMethod::Heuristic));
            let r = p2(&plan);
            assert!(r.ok(), "seed {seed}: {:?}", r.violations.first());
            assert_eq!(plan.paths.len(), 150);
            assert!(r.total_holds > 0);
        }
    }

    #[test]
    fn hold_on_a_large_mostly_feasible_fleet() {
        // 2,000 vehicles satisfying Assumption 3.1 up to level 1,000, plus a
        // blocked corner at level 500 (the whole NE quadrant's cells near
        // the diagonal) and two far vehicles that need the BFS-free fallback.
        let mut fleet = fleets::assumption_fleet(11, 2_000, 1_000);
        let taken: HashSet<Cell> = fleet.iter().map(|v| v.cell).collect();
        let mut next = 10_000;
        for x in 200..206 {
            let c = Cell::new(x, 500 - x);
            if !taken.contains(&c) {
                fleet.push(v(next, c.x, c.y));
                next += 1;
            }
        }
        let far = [
            Cell::new(300, 700),
            Cell::new(301, 699),
            Cell::new(302, 698),
        ];
        for c in far {
            if !taken.contains(&c) {
                fleet.push(v(next, c.x, c.y));
                next += 1;
            }
        }
        let opts = PlanOptions {
            policy: Policy::Hold,
            ..PlanOptions::default()
        };
        let plan = plan_with(&fleet, &opts).unwrap();
        assert!(!plan.blocked.is_empty());
        let r = p2(&plan);
        assert!(r.ok(), "{:?}", r.violations.first());
        assert_eq!(plan.paths.len(), fleet.len());
        assert!(r.total_holds > 0);
    }

    /// Random clusters of `count` vehicles within `radius` of `centre`
    /// (distinct cells, none in the terminal).
    fn cluster(seed: u64, count: usize, radius: u32, centre: Cell) -> Vec<Vehicle> {
        fleets::random_fleet(seed, count, radius)
            .into_iter()
            .map(|v| Vehicle {
                cell: Cell::new(v.cell.x + centre.x, v.cell.y + centre.y),
                ..v
            })
            .filter(|v| v.cell != TERMINAL)
            .collect()
    }

    /// The word-parallel BFS over quadrant bitsets returns the very paths of
    /// the cell-by-cell planner it replaced (kept verbatim as the oracle
    /// `reference`): on dense random fleets, on boxes wider than one word
    /// (|x| > 63) and on clusters beyond the dense radius (the hash set).
    #[test]
    fn prioritized_matches_the_cell_by_cell_planner() {
        let mut cases: Vec<Vec<Vehicle>> = (0..24u64)
            .map(|s| fleets::random_fleet(s, 10 + 15 * s as usize, 2 + s as u32 % 11))
            .collect();
        cases.push(fleets::random_fleet(7, 400, 30));
        cases.push(cluster(1, 150, 8, Cell::new(100, 3)));
        cases.push(cluster(2, 150, 8, Cell::new(-4, -90)));
        cases.push(cluster(3, 120, 7, Cell::new(140, -20)));
        let mut mixed = fleets::random_fleet(4, 200, 12);
        mixed.extend(
            cluster(5, 100, 6, Cell::new(-135, 2))
                .into_iter()
                .map(|v| Vehicle {
                    sysid: v.sysid + 1000,
                    ..v
                }),
        );
        cases.push(mixed);
        // Boxes too large for the BFS (the start-hold fallback), and a
        // cluster beyond the dense radius mixed with near traffic.
        cases.push(cluster(6, 60, 6, Cell::new(150, 150)));
        let mut far = fleets::random_fleet(8, 150, 10);
        far.extend(
            cluster(9, 80, 6, Cell::new(-300, 4))
                .into_iter()
                .map(|v| Vehicle {
                    sysid: v.sysid + 1000,
                    ..v
                }),
        );
        cases.push(far);
        let mut holds = 0;
        for (k, fleet) in cases.iter().enumerate() {
            let got = prioritized(fleet);
            assert_eq!(got, reference::prioritized(fleet), "case {k}");
            holds += got.iter().map(|p| u64::from(p.holds())).sum::<u64>();
            let r = p2(&plan_of(got));
            assert!(r.ok(), "case {k}: {:?}", r.violations.first());
        }
        // The cases exercise the BFS (holds), not only the zero-hold paths.
        assert!(holds > 1000, "{holds}");
    }

    #[test]
    fn start_hold_fallback_is_sound() {
        // Force the two-leg fallback and check it against P2.
        let fleet = fleets::random_fleet(5, 80, 8);
        let mut order = fleet.clone();
        order.sort_by_key(|v| (v.cell.level(), v.sysid));
        let mut res = Reservations::new(8);
        let mut paths = Vec::new();
        for v in order {
            let p = start_holds(v, &res);
            res.reserve_path(&p);
            paths.push(p);
        }
        let r = p2(&plan_of(paths));
        assert!(r.ok(), "{:?}", r.violations.first());
    }
}
