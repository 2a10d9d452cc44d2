//! The prioritized planner's space-time BFS: one vehicle's earliest-docking
//! path around the reservations, one word of 64 box cells at a time.
//!
//! Pure; depends on [`crate::hierarchy::grid`] and the parent module.

use super::super::{Vehicle, VehiclePath};
use super::reservations::Reservations;
use crate::hierarchy::grid::{Cell, TERMINAL};

/// Reusable buffers of the space-time BFS: per step, the reachable cells of
/// the vehicle's box as `hgt` rows of bit words (bit i of row j = box cell
/// (i, j), |x| = i, |y| = j).
#[derive(Default)]
pub(super) struct Bfs {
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
    pub(super) fn earliest(&mut self, v: Vehicle, res: &Reservations) -> Option<VehiclePath> {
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
