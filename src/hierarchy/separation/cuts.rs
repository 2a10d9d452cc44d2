//! The half-planes that push a too-close pair apart at its closest
//! approach, for the fleet solve's cutting-plane loop. Pure; depends on
//! [`crate::hierarchy::spline`] only.

use super::PairMin;
use crate::hierarchy::spline::{Cut, Spline};

/// The two half-planes that push a too-close pair apart at its closest
/// approach: (cut for m.i, cut for m.j). `target` = ρ + 2ε plus a margin.
pub fn separating_cuts(a: &Spline, b: &Spline, m: &PairMin, target: f64) -> (Cut, Cut) {
    let (pa, pb) = (a.position(m.t), b.position(m.t));
    let d = [pa[0] - pb[0], pa[1] - pb[1]];
    let len = d[0].hypot(d[1]);
    let n = if len > 1e-9 {
        [d[0] / len, d[1] / len]
    } else {
        // On top of each other: separate along the line of their starts.
        let (sa, sb) = (a.position(0.0), b.position(0.0));
        let e = [sa[0] - sb[0], sa[1] - sb[1]];
        let l = e[0].hypot(e[1]).max(1e-12);
        [e[0] / l, e[1] / l]
    };
    let mid = n[0] * (pa[0] + pb[0]) / 2.0 + n[1] * (pa[1] + pb[1]) / 2.0;
    (
        Cut {
            t: m.t,
            n,
            bound: mid + target / 2.0,
        },
        Cut {
            t: m.t,
            n: [-n[0], -n[1]],
            bound: -mid + target / 2.0,
        },
    )
}
