//! The (step, cell) pairs taken by the paths the prioritized planner has
//! fixed so far, laid out for its two searches: per step and quadrant as
//! bit rows (the space-time BFS), per cell as a bitset over steps (the
//! start-hold fallback).
//!
//! Pure; depends on [`crate::hierarchy::grid`] and the parent module.

use std::collections::{HashMap, HashSet};

use super::super::VehiclePath;
use crate::hierarchy::grid::{Cell, TERMINAL};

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
pub(super) struct Reservations {
    pub(super) radius: usize,
    /// Words per quadrant row (radius + 1 bits).
    pub(super) row_words: usize,
    /// Per step: 4 quadrants × (radius + 1) rows × `row_words`.
    pub(super) dense: Vec<u64>,
    pub(super) sparse: HashSet<(u32, Cell)>,
    /// Per reserved cell: bit k of word k / 64 is set when it is taken at
    /// step k.
    pub(super) timelines: HashMap<Cell, Vec<u64>>,
    /// Last step with any reservation.
    pub(super) horizon: u32,
}

/// Bits `from..from + 64` of a timeline (bit b = step from + b; zero past
/// its end).
pub(super) fn timeline_word(t: &[u64], from: u32) -> u64 {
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
    pub(super) fn new(radius: u32) -> Self {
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

    pub(super) fn is_free(&self, step: u32, c: Cell) -> bool {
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
    pub(super) fn taken_word(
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
    pub(super) fn quadrant_rows(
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

    pub(super) fn reserve_path(&mut self, p: &VehiclePath) {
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

    pub(super) fn path_is_free(&self, p: &VehiclePath) -> bool {
        p.cells()
            .enumerate()
            .all(|(k, c)| self.is_free(k as u32, c))
    }
}
