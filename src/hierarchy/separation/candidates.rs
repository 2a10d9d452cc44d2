//! Which pairs of paths may come near: a sweep over per-step boxes, a few
//! steps at a time. Pure; depends on [`super::segment`] and rayon.

use rayon::prelude::*;

use super::PRUNE_SLACK;
use super::pair::{gap, gap_below};
use super::segment::Outside;

/// (vehicle, lo corner, hi corner) of a box in cells.
type BucketBox = (usize, [f64; 2], [f64; 2]);

/// About how many boxes one chunk of buckets holds at once: the sweep's
/// memory (40 bytes a box), whatever the fleet's length.
const BOXES_PER_CHUNK: usize = 1 << 20;

/// The pairs (i < j) that may have two time-overlapping segments whose boxes
/// are nearer than `within`, each with a lower bound on the distance of
/// those boxes (and so, up to rounding, on the pair's distance: the least
/// gap of its bucket boxes over the buckets they share); every other pair
/// is certified ≥ `within`. Ordered by (i, j).
///
/// Why it is sound: each vehicle gets one box per unit time bucket
/// b(t) = ⌊t⌋ (clamped to the horizon), the union of the boxes of its
/// segments [t0, t1] over buckets b(t0)..=b(t1) (a segment's box bounds it
/// exactly: per-axis extrema of the cubic). Two segments overlapping at time
/// t both cover bucket b(t), so that bucket's boxes contain theirs and are no
/// farther apart (the segment test skips them too). A sweep along x per bucket
/// finds the bucket-box pairs nearer than `within`.
///
/// The buckets are swept a chunk at a time (the boxes of all of a long
/// fleet's steps would be gigabytes); a bucket's boxes, and so the result,
/// do not depend on the chunks.
pub(super) fn candidate_pairs(
    paths: &[Outside],
    horizon: f64,
    within: f64,
) -> Vec<(usize, usize, f64)> {
    let buckets = (horizon.ceil() as usize).max(1);
    let last = buckets - 1;
    let bucket = |t: f64| (t.floor().max(0.0) as usize).min(last);
    let chunk = (BOXES_PER_CHUNK / paths.len().max(1)).clamp(1, buckets);
    let reach = within + PRUNE_SLACK;
    // Per path: its first segment not wholly before the current chunk.
    let mut cursor = vec![0usize; paths.len()];
    // Per bucket of the chunk: (vehicle, lo, hi), vehicles in increasing order.
    let mut per_bucket: Vec<Vec<BucketBox>> = vec![Vec::new(); chunk];
    let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
    for k0 in (0..buckets).step_by(chunk) {
        let k1 = (k0 + chunk).min(buckets);
        for b in &mut per_bucket {
            b.clear();
        }
        for (v, path) in paths.iter().enumerate() {
            let segs = &path.segments;
            let at = &mut cursor[v];
            while *at < segs.len() && bucket(segs[*at].t1) < k0 {
                *at += 1;
            }
            // Segments are in time order, so a bucket's box only ever
            // grows while it is the latest one.
            let mut open: Option<BucketBox> = None;
            for sg in segs[*at..].iter().take_while(|sg| bucket(sg.t0) < k1) {
                for k in bucket(sg.t0).max(k0)..=bucket(sg.t1).min(k1 - 1) {
                    match &mut open {
                        Some(b) if b.0 == k => {
                            for ax in 0..2 {
                                b.1[ax] = b.1[ax].min(sg.lo[ax]);
                                b.2[ax] = b.2[ax].max(sg.hi[ax]);
                            }
                        }
                        _ => {
                            if let Some((k, lo, hi)) = open.replace((k, sg.lo, sg.hi)) {
                                per_bucket[k - k0].push((v, lo, hi));
                            }
                        }
                    }
                }
            }
            if let Some((k, lo, hi)) = open {
                per_bucket[k - k0].push((v, lo, hi));
            }
        }
        let mut found: Vec<(usize, usize, f64)> = per_bucket[..k1 - k0]
            .par_iter_mut()
            .flat_map_iter(|entries| sweep(entries, reach))
            .collect();
        pairs.append(&mut found);
        least_per_pair(&mut pairs);
    }
    pairs
}

/// The box pairs of one bucket nearer than `reach`, as (i < j, gap).
fn sweep(entries: &mut [BucketBox], reach: f64) -> Vec<(usize, usize, f64)> {
    entries.sort_by(|a, b| a.1[0].total_cmp(&b.1[0]));
    let mut found = Vec::new();
    for (p, a) in entries.iter().enumerate() {
        for b in &entries[p + 1..] {
            if b.1[0] - a.2[0] >= reach {
                break; // sorted by lo x: every later box is farther in x
            }
            let dx = (b.1[0] - a.2[0]).max(a.1[0] - b.2[0]).max(0.0);
            let dy = (b.1[1] - a.2[1]).max(a.1[1] - b.2[1]).max(0.0);
            if gap_below(dx, dy, reach) {
                found.push((a.0.min(b.0), a.0.max(b.0), gap(dx, dy)));
            }
        }
    }
    found
}

/// Sorts by (i, j) and keeps each pair's least bound.
fn least_per_pair(pairs: &mut Vec<(usize, usize, f64)>) {
    pairs.par_sort_unstable_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
    // Sorted by bound within a pair: keep the first, the least.
    pairs.dedup_by_key(|p| (p.0, p.1));
}
