//! Which pairs of paths may come near in a window of unit time buckets: a
//! sweep over per-bucket boxes of the moving parts, and a grid hash over
//! the boxes of the parts that stay put for many buckets. Pure; depends on
//! [`super::segment`] and rayon.

use std::collections::HashMap;

use rayon::prelude::*;

use super::PRUNE_SLACK;
use super::pair::{gap, gap_below};
use super::segment::Outside;

/// (vehicle, lo corner, hi corner) of a box in cells.
type BucketBox = (usize, [f64; 2], [f64; 2]);

/// A candidate pair (i < j) with a lower bound on the gap of its boxes.
pub(super) type Candidate = (usize, usize, f64);

/// The unit time buckets b(t) = ⌊t⌋ of a fleet, clamped to 0..=last.
#[derive(Debug, Clone, Copy)]
pub(super) struct Buckets {
    pub last: usize,
}

impl Buckets {
    /// The buckets of a fleet whose paths (and rests) end at `horizon`.
    pub fn up_to(horizon: f64) -> Self {
        Buckets {
            last: (horizon.ceil() as usize).max(1) - 1,
        }
    }

    pub fn count(self) -> usize {
        self.last + 1
    }

    pub fn of(self, t: f64) -> usize {
        (t.floor().max(0.0) as usize).min(self.last)
    }
}

/// A segment's box over a run of whole buckets inside it (its interior,
/// where it is its vehicle's only segment): (vehicle, lo, hi, first, last).
#[derive(Debug, Clone, Copy)]
struct Still {
    v: usize,
    lo: [f64; 2],
    hi: [f64; 2],
    k0: usize,
    k1: usize,
}

/// A segment with at least this many interior buckets in a window is one
/// [`Still`] box there rather than one box per bucket.
const STILL_MIN_BUCKETS: usize = 4;

/// A still box over more grid cells than this is checked against every
/// box instead of being hashed (a long piece that moves far).
const STILL_MAX_CELLS: i64 = 64;

/// The pairs (i < j) that may have two time-overlapping segments in the
/// buckets `k0..k1` whose boxes are nearer than `within`, each with a lower
/// bound on the distance of those boxes (and so, up to rounding, on the
/// pair's distance there): the least gap of its bucket boxes over the
/// buckets of the window they share. Every other pair is certified ≥
/// `within` on the window's buckets. Ordered by (i, j). `paths` hold (at
/// least) every segment touching the window.
///
/// Why it is sound: each vehicle has one box per bucket b(t) = ⌊t⌋ (clamped),
/// the union of the boxes of its segments [t0, t1] over buckets
/// b(t0)..=b(t1) (a segment's box bounds it exactly: per-axis extrema of the
/// cubic). Two segments overlapping at time t both cover bucket b(t), so
/// that bucket's boxes contain theirs and are no farther apart (the segment
/// test skips them too). Every pair of boxes of one bucket nearer than
/// `within` is found:
/// - a bucket inside a segment (b(t0) < k < b(t1)) holds no other segment
///   of its vehicle (segments do not overlap), so its box there is the
///   segment's. A segment with [`STILL_MIN_BUCKETS`] such buckets or more
///   stands for them as one [`Still`] box with its run of buckets, so the
///   boxes of every bucket are the ones a per-bucket sweep would build;
/// - two per-bucket boxes: a sweep along x per bucket;
/// - a still box and a per-bucket box, or two still boxes: a grid hash of
///   the still boxes (cells of side `within`; a box is in every cell it
///   meets), asked for the cells within `within` of the other box, keeping
///   those whose runs hold the bucket, or meet the other run.
///
/// The gaps are the same box gaps, so the bounds are the per-bucket sweep's
/// (`candidates_per_bucket`, the test oracle, over the whole fleet).
pub(super) fn window_candidates(
    paths: &[Outside],
    buckets: Buckets,
    (k0, k1): (usize, usize),
    within: f64,
) -> Vec<Candidate> {
    let reach = within + PRUNE_SLACK;
    let mut per_bucket: Vec<Vec<BucketBox>> = vec![Vec::new(); k1 - k0];
    let mut still: Vec<Still> = Vec::new();
    for (v, path) in paths.iter().enumerate() {
        // Segments are in time order, so a bucket's box only ever grows
        // while it is the latest one.
        let mut open: Option<BucketBox> = None;
        let mut add = |k: usize, lo: [f64; 2], hi: [f64; 2]| match &mut open {
            Some(b) if b.0 == k => {
                for ax in 0..2 {
                    b.1[ax] = b.1[ax].min(lo[ax]);
                    b.2[ax] = b.2[ax].max(hi[ax]);
                }
            }
            _ => {
                if let Some((k, lo, hi)) = open.replace((k, lo, hi)) {
                    per_bucket[k - k0].push((v, lo, hi));
                }
            }
        };
        for sg in path.segments {
            let (b0, b1) = (buckets.of(sg.t0), buckets.of(sg.t1));
            let (a, b) = (b0.max(k0), b1.min(k1 - 1));
            if a > b {
                continue; // not in this window
            }
            // The interior buckets b0 + 1 ..= b1 − 1, within the window.
            let (ia, ib) = ((b0 + 1).max(k0), b1.saturating_sub(1).min(k1 - 1));
            if b1 >= b0 + 2 && ib >= ia && ib - ia + 1 >= STILL_MIN_BUCKETS {
                (a..ia).for_each(|k| add(k, sg.lo, sg.hi));
                still.push(Still {
                    v,
                    lo: sg.lo,
                    hi: sg.hi,
                    k0: ia,
                    k1: ib,
                });
                (ib + 1..=b).for_each(|k| add(k, sg.lo, sg.hi));
            } else {
                (a..=b).for_each(|k| add(k, sg.lo, sg.hi));
            }
        }
        if let Some((k, lo, hi)) = open {
            per_bucket[k - k0].push((v, lo, hi));
        }
    }
    let grid = StillGrid::new(&still, within);
    let mut pairs: Vec<Candidate> = per_bucket
        .par_iter_mut()
        .enumerate()
        .flat_map_iter(|(dk, entries)| {
            let k = k0 + dk;
            let mut found = Vec::new();
            for &(v, lo, hi) in entries.iter() {
                grid.near(lo, hi, reach, |_, s| {
                    if s.k0 <= k && k <= s.k1 {
                        push_near(&mut found, (v, lo, hi), (s.v, s.lo, s.hi), reach);
                    }
                });
            }
            found.extend(sweep(entries, reach));
            found
        })
        .collect();
    let mut among_still: Vec<Candidate> = still
        .par_iter()
        .enumerate()
        .flat_map_iter(|(p, a)| {
            let mut found = Vec::new();
            grid.near(a.lo, a.hi, reach, |q, b| {
                // Each pair once, from its first box; runs that share a bucket.
                if q > p && a.v != b.v && a.k0 <= b.k1 && b.k0 <= a.k1 {
                    push_near(&mut found, (a.v, a.lo, a.hi), (b.v, b.lo, b.hi), reach);
                }
            });
            found
        })
        .collect();
    pairs.append(&mut among_still);
    least_per_pair(&mut pairs);
    pairs
}

/// Records the pair of boxes `a`, `b` if they are nearer than `reach`.
fn push_near(found: &mut Vec<Candidate>, a: BucketBox, b: BucketBox, reach: f64) {
    let dx = (b.1[0] - a.2[0]).max(a.1[0] - b.2[0]).max(0.0);
    let dy = (b.1[1] - a.2[1]).max(a.1[1] - b.2[1]).max(0.0);
    if gap_below(dx, dy, reach) {
        found.push((a.0.min(b.0), a.0.max(b.0), gap(dx, dy)));
    }
}

/// The still boxes of a window hashed by grid cell.
struct StillGrid<'a> {
    still: &'a [Still],
    cell: f64,
    cells: HashMap<(i64, i64), Vec<u32>>,
    /// Boxes over too many cells to hash, checked against every query.
    wide: Vec<u32>,
}

impl<'a> StillGrid<'a> {
    fn new(still: &'a [Still], within: f64) -> Self {
        // Cells no smaller than the reach keep a query to a few cells; a
        // floor keeps a tiny `within` from making points span many cells.
        let cell = within.max(0.25);
        let mut cells: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
        let mut wide = Vec::new();
        for (p, s) in still.iter().enumerate() {
            let (x0, y0) = Self::key(cell, s.lo);
            let (x1, y1) = Self::key(cell, s.hi);
            if span(x0, x1).saturating_mul(span(y0, y1)) > STILL_MAX_CELLS {
                wide.push(p as u32);
                continue;
            }
            for x in x0..=x1 {
                for y in y0..=y1 {
                    cells.entry((x, y)).or_default().push(p as u32);
                }
            }
        }
        StillGrid {
            still,
            cell,
            cells,
            wide,
        }
    }

    fn key(cell: f64, p: [f64; 2]) -> (i64, i64) {
        // `as` saturates, so far boxes only share the outermost cells.
        ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64)
    }

    /// Calls `f` on every still box (index, box) that may be nearer than
    /// `reach` to the box [lo, hi] (some more than once): every box meeting
    /// a cell that meets [lo − reach, hi + reach] (widened a little, so
    /// rounding in the corners cannot miss a cell), and the wide ones.
    fn near(&self, lo: [f64; 2], hi: [f64; 2], reach: f64, mut f: impl FnMut(usize, &Still)) {
        if self.still.is_empty() {
            return;
        }
        let mut visit = |list: &[u32]| {
            for &p in list {
                f(p as usize, &self.still[p as usize]);
            }
        };
        visit(&self.wide);
        if self.cells.is_empty() {
            return;
        }
        let r = reach * (1.0 + 1e-9) + 1e-9;
        let (x0, y0) = Self::key(self.cell, [lo[0] - r, lo[1] - r]);
        let (x1, y1) = Self::key(self.cell, [hi[0] + r, hi[1] + r]);
        if span(x0, x1).saturating_mul(span(y0, y1)) > self.cells.len() as i64 {
            // A query wider than the hash: every hashed box.
            self.cells.values().for_each(|list| visit(list));
            return;
        }
        for x in x0..=x1 {
            for y in y0..=y1 {
                if let Some(list) = self.cells.get(&(x, y)) {
                    visit(list);
                }
            }
        }
    }
}

/// How many cells x0..=x1 are (saturating).
fn span(x0: i64, x1: i64) -> i64 {
    x1.saturating_sub(x0).saturating_add(1)
}

/// The box pairs of one bucket nearer than `reach`, as (i < j, gap).
fn sweep(entries: &mut [BucketBox], reach: f64) -> Vec<Candidate> {
    entries.sort_by(|a, b| a.1[0].total_cmp(&b.1[0]));
    let mut found = Vec::new();
    for (p, a) in entries.iter().enumerate() {
        for b in &entries[p + 1..] {
            if b.1[0] - a.2[0] >= reach {
                break; // sorted by lo x: every later box is farther in x
            }
            push_near(&mut found, *a, *b, reach);
        }
    }
    found
}

/// Sorts by (i, j) and keeps each pair's least bound.
pub(super) fn least_per_pair(pairs: &mut Vec<Candidate>) {
    pairs.par_sort_unstable_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
    // Sorted by bound within a pair: keep the first, the least.
    pairs.dedup_by_key(|p| (p.0, p.1));
}

/// The per-bucket sweep over the whole fleet (one box per vehicle and
/// bucket, every bucket swept): the oracle [`window_candidates`] is tested
/// against.
#[cfg(test)]
pub(super) fn candidates_per_bucket(
    paths: &[Outside],
    horizon: f64,
    within: f64,
) -> Vec<Candidate> {
    let buckets = Buckets::up_to(horizon);
    let reach = within + PRUNE_SLACK;
    let mut per_bucket: Vec<Vec<BucketBox>> = vec![Vec::new(); buckets.count()];
    for (v, path) in paths.iter().enumerate() {
        let mut open: Option<BucketBox> = None;
        for sg in path.segments {
            for k in buckets.of(sg.t0)..=buckets.of(sg.t1) {
                match &mut open {
                    Some(b) if b.0 == k => {
                        for ax in 0..2 {
                            b.1[ax] = b.1[ax].min(sg.lo[ax]);
                            b.2[ax] = b.2[ax].max(sg.hi[ax]);
                        }
                    }
                    _ => {
                        if let Some((k, lo, hi)) = open.replace((k, sg.lo, sg.hi)) {
                            per_bucket[k].push((v, lo, hi));
                        }
                    }
                }
            }
        }
        if let Some((k, lo, hi)) = open {
            per_bucket[k].push((v, lo, hi));
        }
    }
    let mut pairs: Vec<Candidate> = per_bucket
        .iter_mut()
        .flat_map(|entries| sweep(entries, reach))
        .collect();
    least_per_pair(&mut pairs);
    pairs
}
