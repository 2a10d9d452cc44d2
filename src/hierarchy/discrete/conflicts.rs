//! P2's conflict search on run-length paths, in time O(R log R + C) for R
//! runs and C conflicting (step, cell) entries, whatever the paths' lengths.
//!
//! A vehicle at step k in cell c is the point (key, x, y) with key =
//! k + level(c); given the cell, the key gives the step back, so two
//! vehicles share a cell at a step exactly when they share a point. In these
//! coordinates an inward unit move keeps the key (one step later, one level
//! lower) and a hold raises it by one, so a geodesic run is a segment along
//! x or y at one key and a hold run a segment along the key at one cell.
//! Conflicts are the intersections of these axis-parallel segments:
//! collinear overlaps (same class, same line), and crossings of two classes
//! found by a sweep. Any other step (outward, diagonal, a jump) is kept as a
//! single point, so the search is exact for every plan; such steps are P2
//! violations of their own anyway. The terminal cell is never a conflict.
//!
//! Pure; depends on [`super::path`] and [`crate::hierarchy::grid`].

use std::collections::BTreeSet;

use super::path::VehiclePath;
use crate::hierarchy::grid::Cell;

/// One (step, cell) shared by two or more paths (indices into the slice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Shared {
    pub step: u64,
    pub cell: Cell,
    pub path: usize,
}

/// A segment: the points `(fixed, t)` for `t` in `lo..=hi`, on one line of
/// its class.
#[derive(Debug, Clone, Copy)]
struct Seg {
    /// The line's two fixed coordinates: (key, y) for class X, (key, x) for
    /// Y, (x, y) for H.
    line: (i64, i64),
    lo: i64,
    hi: i64,
    path: usize,
}

/// The three classes of segments of a fleet's paths.
#[derive(Debug, Default)]
struct Segs {
    /// Moves along x at one key: line (key, y), range over x.
    x: Vec<Seg>,
    /// Moves along y at one key: line (key, x), range over y.
    y: Vec<Seg>,
    /// Holds (and single points) at one cell: line (x, y), range over key.
    h: Vec<Seg>,
}

impl Segs {
    fn point(&mut self, path: usize, x: i64, y: i64, step: i64) {
        if (x, y) != (0, 0) {
            let key = step + x.abs() + y.abs();
            self.h.push(Seg {
                line: (x, y),
                lo: key,
                hi: key,
                path,
            });
        }
    }

    /// Adds path `i`'s steps 0..=dock as segments (the start as a point).
    fn add_path(&mut self, i: usize, p: &VehiclePath) {
        let (mut x, mut y) = (i64::from(p.start.x), i64::from(p.start.y));
        let mut k: i64 = 0;
        self.point(i, x, y, 0);
        for r in p.runs.iter().filter(|r| r.len > 0) {
            let (dx, dy, len) = (i64::from(r.dx), i64::from(r.dy), i64::from(r.len));
            if dx == 0 && dy == 0 {
                if (x, y) != (0, 0) {
                    let key = k + x.abs() + y.abs();
                    self.h.push(Seg {
                        line: (x, y),
                        lo: key + 1,
                        hi: key + len,
                        path: i,
                    });
                }
                k += len;
                continue;
            }
            // The inward part of a unit move along an axis: `m` steps at
            // one key; the terminal, if reached, is left out.
            let m = match (dx, dy) {
                (-1 | 1, 0) if x * dx < 0 => len.min(x.abs()),
                (0, -1 | 1) if y * dy < 0 => len.min(y.abs()),
                _ => 0,
            };
            if m > 0 {
                let key = k + x.abs() + y.abs();
                let (x1, y1) = (x + m * dx, y + m * dy);
                let into_terminal = (x1, y1) == (0, 0);
                let last = if into_terminal { m - 1 } else { m };
                if last > 0 {
                    let (ex, ey) = (x + last * dx, y + last * dy);
                    if dx != 0 {
                        self.x.push(Seg {
                            line: (key, y),
                            lo: (x + dx).min(ex),
                            hi: (x + dx).max(ex),
                            path: i,
                        });
                    } else {
                        self.y.push(Seg {
                            line: (key, x),
                            lo: (y + dy).min(ey),
                            hi: (y + dy).max(ey),
                            path: i,
                        });
                    }
                }
                (x, y) = (x1, y1);
                k += m;
            }
            // Whatever is left of the run, step by step.
            for _ in m..len {
                x += dx;
                y += dy;
                k += 1;
                self.point(i, x, y, k);
            }
        }
    }
}

/// Every (step, cell, path) that some other path shares, sorted and without
/// repeats.
pub fn shared_cells(paths: &[VehiclePath]) -> Vec<Shared> {
    let mut s = Segs::default();
    for (i, p) in paths.iter().enumerate() {
        s.add_path(i, p);
    }
    let mut hits: Vec<(i64, i64, i64, usize)> = Vec::new();
    // Collinear overlaps, class by class: (key, x, y) of each shared point.
    overlaps(&mut s.x, &mut |&(key, y), t, a, b| {
        hits.extend([(key, t, y, a), (key, t, y, b)]);
    });
    overlaps(&mut s.y, &mut |&(key, x), t, a, b| {
        hits.extend([(key, x, t, a), (key, x, t, b)]);
    });
    overlaps(&mut s.h, &mut |&(x, y), t, a, b| {
        hits.extend([(t, x, y, a), (t, x, y, b)]);
    });
    // Crossings of two classes on a common plane. X and Y at one key: the
    // X line's y against the Y segment's range, the Y line's x against
    // the X segment's range.
    let by = |line: (i64, i64)| line.0;
    crossings(
        &s.x,
        &s.y,
        by,
        |g| (g.line.1, g.lo, g.hi),
        |v| (v.line.1, v.lo, v.hi),
        &mut |key, x, y, a, b| hits.extend([(key, x, y, a), (key, x, y, b)]),
    );
    // X (at key, y) and H (at x, y) on the plane y = const: u = x, v = key.
    crossings(
        &s.x,
        &s.h,
        |line| line.1,
        |g| (g.line.0, g.lo, g.hi),
        |v| (v.line.0, v.lo, v.hi),
        &mut |y, x, key, a, b| hits.extend([(key, x, y, a), (key, x, y, b)]),
    );
    // Y (at key, x) and H (at x, y) on the plane x = const: u = y, v = key.
    let h_by_x: Vec<Seg> =
        s.h.iter()
            .map(|g| Seg {
                line: (g.line.1, g.line.0),
                ..*g
            })
            .collect();
    crossings(
        &s.y,
        &h_by_x,
        |line| line.1,
        |g| (g.line.0, g.lo, g.hi),
        |v| (v.line.0, v.lo, v.hi),
        &mut |x, y, key, a, b| hits.extend([(key, x, y, a), (key, x, y, b)]),
    );
    let mut out: Vec<Shared> = hits
        .into_iter()
        .map(|(key, x, y, path)| Shared {
            step: (key - x.abs() - y.abs()) as u64,
            cell: Cell::new(x as i32, y as i32),
            path,
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// Overlaps of segments on a common line: `f(line, t, path_a, path_b)` for
/// every point t two of them share.
fn overlaps(segs: &mut [Seg], f: &mut impl FnMut(&(i64, i64), i64, usize, usize)) {
    segs.sort_unstable_by_key(|g| (g.line, g.lo));
    let mut active: Vec<Seg> = Vec::new();
    for line in segs.chunk_by(|a, b| a.line == b.line) {
        active.clear();
        for g in line {
            active.retain(|a| a.hi >= g.lo);
            for a in &active {
                if a.path != g.path {
                    for t in g.lo..=a.hi.min(g.hi) {
                        f(&g.line, t, a.path, g.path);
                    }
                }
            }
            active.push(*g);
        }
    }
}

/// Crossings between "horizontal" segments `hs` (at v, over u in lo..=hi)
/// and "vertical" ones `vs` (at u, over v in lo..=hi) on common planes:
/// `plane` picks the plane from a segment's line, `h_of` gives (v, lo, hi)
/// of an h segment and `v_of` (u, lo, hi) of a v segment. Calls
/// `f(plane, u, v, path_h, path_v)` for each crossing point.
fn crossings(
    hs: &[Seg],
    vs: &[Seg],
    plane: impl Fn((i64, i64)) -> i64,
    h_of: impl Fn(&Seg) -> (i64, i64, i64),
    v_of: impl Fn(&Seg) -> (i64, i64, i64),
    f: &mut impl FnMut(i64, i64, i64, usize, usize),
) {
    // Events per plane, in u order: an h segment opens at its lo (0),
    // verticals query (1), h segments close after their hi (2).
    let mut events: Vec<(i64, i64, u8, usize)> = Vec::with_capacity(2 * hs.len() + vs.len());
    for (n, g) in hs.iter().enumerate() {
        let (_, lo, hi) = h_of(g);
        events.push((plane(g.line), lo, 0, n));
        events.push((plane(g.line), hi, 2, n));
    }
    for (n, g) in vs.iter().enumerate() {
        events.push((plane(g.line), v_of(g).0, 1, n));
    }
    events.sort_unstable();
    let mut open: BTreeSet<(i64, usize)> = BTreeSet::new();
    for per_plane in events.chunk_by(|a, b| a.0 == b.0) {
        open.clear();
        // A plane with only one class crosses nothing.
        if per_plane.iter().all(|e| e.2 == 1) || per_plane.iter().all(|e| e.2 != 1) {
            continue;
        }
        for &(p, u, kind, n) in per_plane {
            match kind {
                0 => {
                    open.insert((h_of(&hs[n]).0, n));
                }
                2 => {
                    open.remove(&(h_of(&hs[n]).0, n));
                }
                _ => {
                    let (_, lo, hi) = v_of(&vs[n]);
                    for &(v, m) in open.range((lo, 0)..=(hi, usize::MAX)) {
                        if hs[m].path != vs[n].path {
                            f(p, u, v, hs[m].path, vs[n].path);
                        }
                    }
                }
            }
        }
    }
}
