//! The settle predicate [`p1_settled`]: P1 for the docking part, and the
//! settle part's regions, junction and separation.

use super::*;

/// One settle-phase or junction failure of [`p1_settled`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettleViolation {
    #[error("vehicle {sysid}: the settle phase leaves its cells {lo}..{hi} at t = {t:.3} steps")]
    LeavesRegion {
        sysid: u32,
        lo: Cell,
        hi: Cell,
        t: f64,
    },
    #[error("vehicle {sysid}: the path is not continuous at t = {t:.3} steps")]
    Discontinuous { sysid: u32, t: f64 },
    #[error(
        "vehicles {a} and {b} come within {distance:.4} cells at t = {t:.3} steps of the settle phase \
         (they start {start:.4} apart; rho + 2 eps = {required})"
    )]
    TooClose {
        a: u32,
        b: u32,
        t: f64,
        distance: f64,
        start: f64,
        required: f64,
    },
    #[error("vehicle {sysid}: {what}")]
    Docking { sysid: u32, what: String },
}

/// [`p1_settled`]'s verdict.
#[derive(Debug, Clone)]
pub struct SettledReport {
    /// P1 of the docking part (t ≥ 0).
    pub docking: P1Report,
    pub violations: Vec<SettleViolation>,
    /// The settle phase's length in steps.
    pub settle_steps: f64,
}

impl SettledReport {
    pub fn holds(&self) -> bool {
        self.violations.is_empty()
    }
}

/// P1 for a plan with a settle phase at negative time, however it was made
/// (see the module docs). `regions[i]` is the box of cells vehicle i may use
/// while settling; `sysids` name the vehicles.
pub fn p1_settled(
    sysids: &[u32],
    waypoints: &[&[[f64; 2]]],
    splines: &[&Spline],
    regions: &[[Cell; 2]],
    epsilon: f64,
    rho: f64,
) -> SettledReport {
    let mut violations = Vec::new();
    let mut settle: Vec<Spline> = Vec::new();
    let mut dock: Vec<Spline> = Vec::new();
    let start = splines
        .iter()
        .map(|s| s.start_time())
        .fold(0.0f64, f64::min);
    for (i, s) in splines.iter().enumerate() {
        let sysid = sysids[i];
        let before: Vec<Piece> = s.pieces.iter().filter(|p| p.t1 <= 0.0).copied().collect();
        let after: Vec<Piece> = s.pieces.iter().filter(|p| p.t0 >= 0.0).copied().collect();
        if before.len() + after.len() != s.pieces.len() {
            violations.push(SettleViolation::Discontinuous { sysid, t: 0.0 });
        }
        if (s.start_time() - start).abs() > TOL && start < 0.0 {
            violations.push(SettleViolation::Discontinuous {
                sysid,
                t: s.start_time(),
            });
        }
        for w in s.pieces.windows(2) {
            let (a, b) = (w[0], w[1]);
            let gap = (a.t1 - b.t0).abs()
                + (0..2)
                    .map(|k| (a.p1[k] - b.p0[k]).abs() + (a.v1[k] - b.v0[k]).abs())
                    .sum::<f64>();
            if gap > 1e-9 {
                violations.push(SettleViolation::Discontinuous { sysid, t: a.t1 });
            }
        }
        let [lo, hi] = regions[i];
        for piece in &before {
            for a in 0..2 {
                let c = piece.coeffs(a);
                let h = piece.t1 - piece.t0;
                let (tmin, vmin) = poly::min_on(&c, 0.0, h);
                let (tmax, vmax) = poly::max_on(&c, 0.0, h);
                let (l, u) = if a == 0 {
                    (f64::from(lo.x) - 0.5, f64::from(hi.x) + 0.5)
                } else {
                    (f64::from(lo.y) - 0.5, f64::from(hi.y) + 0.5)
                };
                let t = if vmin < l - TOL {
                    Some(tmin)
                } else if vmax > u + TOL {
                    Some(tmax)
                } else {
                    None
                };
                if let Some(t) = t {
                    violations.push(SettleViolation::LeavesRegion {
                        sysid,
                        lo,
                        hi,
                        t: piece.t0 + t,
                    });
                }
            }
        }
        settle.push(Spline { pieces: before });
        dock.push(Spline { pieces: after });
    }
    let refs: Vec<&Spline> = dock.iter().collect();
    let docking = separation::check_p1(waypoints, &refs, epsilon, rho);
    for v in &docking.violations {
        violations.push(SettleViolation::Docking {
            sysid: match v {
                separation::P1Violation::Passage { vehicle, .. }
                | separation::P1Violation::NotMonotone { vehicle, .. }
                | separation::P1Violation::Length { vehicle, .. }
                | separation::P1Violation::TooClose { i: vehicle, .. } => sysids[*vehicle],
            },
            what: v.to_string(),
        });
    }
    if start < 0.0 {
        let refs: Vec<&Spline> = settle.iter().collect();
        violations.extend(settle_separation(sysids, &refs, rho + 2.0 * epsilon, start));
    }
    SettledReport {
        docking,
        violations,
        settle_steps: -start,
    }
}

/// The settle-window pairs that come closer than min(required, d₀).
pub(super) fn settle_separation(
    sysids: &[u32],
    splines: &[&Spline],
    required: f64,
    start: f64,
) -> Vec<SettleViolation> {
    separation::close_pairs(splines, required)
        .into_iter()
        .filter_map(|m| {
            let d0 = dist(splines[m.i].position(start), splines[m.j].position(start));
            (m.distance < required.min(d0) - 1e-9).then_some(SettleViolation::TooClose {
                a: sysids[m.i],
                b: sysids[m.j],
                t: m.t,
                distance: m.distance,
                start: d0,
                required,
            })
        })
        .collect()
}
