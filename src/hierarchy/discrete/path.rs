//! Run-length vehicle paths: a geodesic with a few turns and a few holds is a
//! handful of runs, so 10,000 vehicles at levels up to 5,000 stay small; cells
//! are expanded lazily ([`VehiclePath::cell_at`], [`VehiclePath::cells`]).
//!
//! A path is only a string of cells: whether it obeys the move rules is for
//! [`super::p2`] to say. Pure; depends on [`crate::hierarchy::grid`].

use crate::hierarchy::grid::Cell;

/// `len` consecutive steps of the same displacement (`dx`, `dy`), in cells
/// per step; (0, 0) is a hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    pub dx: i8,
    pub dy: i8,
    pub len: u32,
}

impl Run {
    pub fn is_hold(&self) -> bool {
        self.dx == 0 && self.dy == 0
    }
}

/// One vehicle's discrete path from its start cell (step 0) to its dock step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VehiclePath {
    pub sysid: u32,
    pub start: Cell,
    pub runs: Vec<Run>,
}

impl VehiclePath {
    /// Builds a path from its runs, merging adjacent runs of the same
    /// displacement and dropping empty ones.
    pub fn new(sysid: u32, start: Cell, runs: impl IntoIterator<Item = Run>) -> Self {
        let mut merged: Vec<Run> = Vec::new();
        for r in runs {
            if r.len == 0 {
                continue;
            }
            match merged.last_mut() {
                Some(last) if last.dx == r.dx && last.dy == r.dy => last.len += r.len,
                _ => merged.push(r),
            }
        }
        VehiclePath {
            sysid,
            start,
            runs: merged,
        }
    }

    /// Compresses a string of cells (`cells[0]` is the start). Displacements
    /// that are not unit steps or holds are kept as they are, for P2 to flag.
    pub fn from_cells(sysid: u32, cells: &[Cell]) -> Self {
        let start = cells
            .first()
            .copied()
            .unwrap_or(crate::hierarchy::grid::TERMINAL);
        let runs = cells.windows(2).map(|w| Run {
            dx: (w[1].x - w[0].x).clamp(-127, 127) as i8,
            dy: (w[1].y - w[0].y).clamp(-127, 127) as i8,
            len: 1,
        });
        VehiclePath::new(sysid, start, runs)
    }

    /// The step at which the path ends (the dock step of a valid path).
    pub fn dock_step(&self) -> u32 {
        self.runs.iter().map(|r| r.len).sum()
    }

    /// Number of hold steps (steps spent in the same cell).
    pub fn holds(&self) -> u32 {
        self.runs
            .iter()
            .filter(|r| r.is_hold())
            .map(|r| r.len)
            .sum()
    }

    /// The cell at `step`; past the end, the last cell.
    pub fn cell_at(&self, step: u32) -> Cell {
        let mut c = self.start;
        let mut left = step;
        for r in &self.runs {
            let k = left.min(r.len) as i32;
            c = Cell::new(c.x + i32::from(r.dx) * k, c.y + i32::from(r.dy) * k);
            left -= k as u32;
            if left == 0 {
                break;
            }
        }
        c
    }

    /// The last cell (the terminal for a valid path).
    pub fn end(&self) -> Cell {
        self.cell_at(self.dock_step())
    }

    /// The cell at every step 0..=dock_step (a hold repeats the cell).
    pub fn cells(&self) -> impl Iterator<Item = Cell> + '_ {
        let start = std::iter::once(self.start);
        let mut c = self.start;
        start.chain(
            self.runs
                .iter()
                .flat_map(|r| std::iter::repeat_n(*r, r.len as usize))
                .map(move |r| {
                    c = Cell::new(c.x + i32::from(r.dx), c.y + i32::from(r.dy));
                    c
                }),
        )
    }

    /// The steps k at which the vehicle holds, i.e. cell(k) = cell(k − 1).
    pub fn hold_steps(&self) -> Vec<u32> {
        let mut out = Vec::new();
        let mut k = 0;
        for r in &self.runs {
            if r.is_hold() {
                out.extend(k + 1..=k + r.len);
            }
            k += r.len;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_expand_lazily_and_compress_back() {
        let p = VehiclePath::new(
            7,
            Cell::new(2, -3),
            [
                Run {
                    dx: 0,
                    dy: 0,
                    len: 2,
                },
                Run {
                    dx: -1,
                    dy: 0,
                    len: 2,
                },
                Run {
                    dx: 0,
                    dy: 1,
                    len: 0,
                },
                Run {
                    dx: 0,
                    dy: 1,
                    len: 3,
                },
            ],
        );
        assert_eq!(p.runs.len(), 3);
        assert_eq!(p.dock_step(), 7);
        assert_eq!(p.holds(), 2);
        assert_eq!(p.hold_steps(), vec![1, 2]);
        let cells: Vec<Cell> = p.cells().collect();
        assert_eq!(cells.len(), 8);
        for (k, c) in cells.iter().enumerate() {
            assert_eq!(p.cell_at(k as u32), *c);
        }
        assert_eq!(cells[3], Cell::new(1, -3));
        assert_eq!(p.end(), Cell::new(0, 0));
        assert_eq!(p.cell_at(100), Cell::new(0, 0));
        assert_eq!(VehiclePath::from_cells(7, &cells), p);
    }
}
