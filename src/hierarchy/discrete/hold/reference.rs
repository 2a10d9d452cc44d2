//! Test oracle: `hold::prioritized` as it was before the bit-parallel
//! space-time BFS (cell-by-cell BFS over one dense bitset of the whole grid
//! per step), kept verbatim so the fast planner can be checked to return
//! the very same paths. Test-only.

use std::collections::HashSet;

use super::super::assumption::{assign_axes, constructive_paths, two_leg};
use super::super::{Vehicle, VehiclePath};
use super::BFS_MAX_WORK;
use crate::hierarchy::grid::{Cell, SemiAxis, TERMINAL};

/// Occupied (step, cell) pairs of the paths fixed so far: dense bitsets per
/// step for cells within `radius` of the terminal (where the traffic is), a
/// hash set beyond.
struct Reservations {
    radius: i32,
    side: usize,
    dense: Vec<Vec<u64>>,
    sparse: HashSet<(u32, Cell)>,
    /// Last step with any reservation.
    horizon: u32,
}

impl Reservations {
    fn new(radius: u32) -> Self {
        let radius = radius.min(128);
        Reservations {
            radius: radius as i32,
            side: 2 * radius as usize + 1,
            dense: Vec::new(),
            sparse: HashSet::new(),
            horizon: 0,
        }
    }

    fn bit(&self, c: Cell) -> Option<usize> {
        (c.x.abs() <= self.radius && c.y.abs() <= self.radius)
            .then(|| (c.y + self.radius) as usize * self.side + (c.x + self.radius) as usize)
    }

    fn is_free(&self, step: u32, c: Cell) -> bool {
        if c == TERMINAL || step > self.horizon {
            return true;
        }
        match self.bit(c) {
            Some(b) => self
                .dense
                .get(step as usize)
                .is_none_or(|w| w[b / 64] >> (b % 64) & 1 == 0),
            None => !self.sparse.contains(&(step, c)),
        }
    }

    fn reserve_path(&mut self, p: &VehiclePath) {
        let words = (self.side * self.side).div_ceil(64);
        for (k, c) in p.cells().enumerate() {
            if c == TERMINAL {
                break;
            }
            self.horizon = self.horizon.max(k as u32);
            match self.bit(c) {
                Some(b) => {
                    while self.dense.len() <= k {
                        self.dense.push(vec![0; words]);
                    }
                    self.dense[k][b / 64] |= 1 << (b % 64);
                }
                None => {
                    self.sparse.insert((k as u32, c));
                }
            }
        }
    }

    fn path_is_free(&self, p: &VehiclePath) -> bool {
        p.cells()
            .enumerate()
            .all(|(k, c)| self.is_free(k as u32, c))
    }
}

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
