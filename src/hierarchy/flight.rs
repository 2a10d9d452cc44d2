//! Level 0 of the hierarchy: what the vehicles actually fly, and the
//! predicate P0 (Def. 2.2) checked on any recorded or simulated trajectory.
//!
//! A trajectory is a time series of planar positions in the hierarchy's
//! dimensionless units (cell = 1, step = 1, time 0 = the synchronized mission
//! start); converting metres and seconds is the caller's job. P0 asks, per
//! vehicle and against the discrete plan when one is given:
//! - terminal approach: at every step k before docking, Z(x(k)) is the
//!   planned cell (without a plan: one cell closer to the terminal than at
//!   step k − 1, which cannot tell a planned hold from a stall);
//! - docking: Z(x(p)) is the terminal cell at the dock step p (without a plan:
//!   p is the start level);
//! - separation: ‖x_i(t) − x_j(t)‖ > ρ for all t while both are outside the
//!   terminal cell. Before plan time 0 (the settle phase of a fleet planned
//!   from where it really was, [`super::start`]) the bound is
//!   min(ρ, d₀ − 2ε), d₀ the pair's distance at its first common sample: a
//!   pair that starts closer than ρ is a hazard of the start state (reported
//!   at planning), and the settle phase is certified to bring it no closer
//!   than it started (P1), which ε-tracking vehicles keep within 2ε.
//!
//! Without a plan and without a known time 0 (a recorded flight audited from
//! the grid alone, [`grid_alone`]): every change of cell along the track
//! must be to an inward neighbour (the Manhattan distance to the terminal
//! never increases; holds are allowed), separation as above, and the track
//! must end in the terminal cell.
//!
//! Positions between samples are linear interpolations, and separation is the
//! exact minimum of the distance between the two piecewise-linear tracks (the
//! squared distance is a quadratic on every interval between merged sample
//! times), so a fast pass between two samples is not missed as long as the
//! samples themselves are dense enough for straight segments to describe the
//! flight. A step at which the track has no sample on both sides is reported
//! as a gap, never silently passed.
//!
//! Pure: depends on [`super::grid`] and [`super::discrete`] only.

use std::collections::HashMap;

use super::discrete::DiscretePlan;
use super::grid::{Cell, TERMINAL};

/// One position sample of a vehicle, in cells, at time `t_steps`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    pub t_steps: f64,
    pub pos_cells: [f64; 2],
}

/// A vehicle's flown trajectory, samples in increasing time.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub sysid: u32,
    pub points: Vec<TrackPoint>,
}

/// P0's parameters, in cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct P0Params {
    /// The required separation ρ.
    pub rho_cells: f64,
    /// The tracking bound ε: before plan time 0 a pair is judged against
    /// min(ρ, d₀ − 2ε) (see the module docs). 0: against min(ρ, d₀).
    pub epsilon_cells: f64,
}

/// One thing P0 found wrong.
#[derive(Debug, Clone, PartialEq)]
pub enum P0Violation {
    /// Z(x(k)) is not the planned cell at step k (or, without a plan, not
    /// one cell closer than at step k − 1).
    Approach {
        sysid: u32,
        step: u32,
        expected: Cell,
        actual: Cell,
    },
    /// Not in the terminal cell at the dock step.
    Dock {
        sysid: u32,
        dock_step: u32,
        actual: Cell,
    },
    /// Two vehicles closer than ρ, both outside the terminal cell: the
    /// closest approach of this encounter.
    Separation {
        sysids: [u32; 2],
        t_steps: f64,
        distance_cells: f64,
    },
    /// No sample on both sides of a step the check needs.
    Gap { sysid: u32, step: u32 },
    /// A sample time or position that is not finite, or times out of order.
    BadSample { sysid: u32, index: usize },
    /// The plan has a vehicle the recording has no track for.
    MissingTrack { sysid: u32 },
    /// Grid alone: the track left cell `from` for `to`, which is not one of
    /// its inward neighbours, at `t_steps`.
    Outward {
        sysid: u32,
        t_steps: f64,
        from: Cell,
        to: Cell,
    },
    /// Grid alone: the track ends at `t_steps` outside the terminal cell.
    NotDocked {
        sysid: u32,
        t_steps: f64,
        actual: Cell,
    },
}

impl P0Violation {
    /// Whether the violation concerns vehicle `sysid`.
    pub fn involves(&self, sysid: u32) -> bool {
        match self {
            P0Violation::Approach { sysid: s, .. }
            | P0Violation::Dock { sysid: s, .. }
            | P0Violation::Gap { sysid: s, .. }
            | P0Violation::BadSample { sysid: s, .. }
            | P0Violation::MissingTrack { sysid: s }
            | P0Violation::Outward { sysid: s, .. }
            | P0Violation::NotDocked { sysid: s, .. } => *s == sysid,
            P0Violation::Separation { sysids, .. } => sysids.contains(&sysid),
        }
    }
}

impl std::fmt::Display for P0Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            P0Violation::Approach {
                sysid,
                step,
                expected,
                actual,
            } => write!(
                f,
                "vehicle {sysid} at step {step}: in cell {actual}, expected {expected}"
            ),
            P0Violation::Dock {
                sysid,
                dock_step,
                actual,
            } => write!(
                f,
                "vehicle {sysid} not docked at step {dock_step}: in cell {actual}"
            ),
            P0Violation::Separation {
                sysids: [a, b],
                t_steps,
                distance_cells,
            } => write!(
                f,
                "vehicles {a} and {b} {distance_cells:.3} cells apart at t = {t_steps:.3} steps"
            ),
            P0Violation::Gap { sysid, step } => {
                write!(f, "vehicle {sysid}: no position around step {step}")
            }
            P0Violation::BadSample { sysid, index } => write!(
                f,
                "vehicle {sysid}: sample {index} is not finite or out of time order"
            ),
            P0Violation::MissingTrack { sysid } => {
                write!(f, "vehicle {sysid} is planned but has no track")
            }
            P0Violation::Outward {
                sysid,
                t_steps,
                from,
                to,
            } => write!(
                f,
                "vehicle {sysid} at t = {t_steps:.3} steps: moved from cell {from} to {to}, not one cell closer"
            ),
            P0Violation::NotDocked {
                sysid,
                t_steps,
                actual,
            } => write!(
                f,
                "vehicle {sysid} not docked at the end (t = {t_steps:.3} steps): in cell {actual}"
            ),
        }
    }
}

/// The closest approach of any two vehicles outside the terminal cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    pub sysids: [u32; 2],
    pub t_steps: f64,
    pub distance_cells: f64,
}

/// What P0 found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct P0Report {
    pub violations: Vec<P0Violation>,
    /// The worst pair over the whole flight (None with fewer than two
    /// vehicles outside the terminal cell at the same time).
    pub min_separation: Option<Closest>,
    /// Per vehicle, the first step at which it was in the terminal cell.
    pub docked_step: Vec<(u32, Option<u32>)>,
    /// Vehicles whose plan was abandoned (held) at a plan time, in steps:
    /// their later steps are not judged against the plan (see [`p0_abandoned`]).
    pub abandoned: Vec<(u32, f64)>,
}

impl P0Report {
    pub fn ok(&self) -> bool {
        self.violations.is_empty()
    }
}

/// The cell of a dimensionless point: Z with cell = 1, the same tie-break as
/// [`super::grid::z_enu`] (half toward the terminal).
pub fn z_cells(p: [f64; 2]) -> Option<Cell> {
    super::grid::z_enu(p[0], p[1], 1.0, "position").ok()
}

impl Track {
    /// The linearly interpolated position at `t`, or None outside the
    /// sampled span.
    pub fn position_at(&self, t: f64) -> Option<[f64; 2]> {
        let pts = &self.points;
        let first = pts.first()?;
        let last = pts.last()?;
        if t < first.t_steps || t > last.t_steps {
            return None;
        }
        // First sample with time >= t.
        let i = pts.partition_point(|p| p.t_steps < t);
        let b = pts[i];
        if b.t_steps == t || i == 0 {
            return Some(b.pos_cells);
        }
        let a = pts[i - 1];
        let s = (t - a.t_steps) / (b.t_steps - a.t_steps);
        Some(lerp(a.pos_cells, b.pos_cells, s))
    }

    fn bad_sample(&self) -> Option<usize> {
        let mut prev = f64::NEG_INFINITY;
        for (i, p) in self.points.iter().enumerate() {
            let finite = p.t_steps.is_finite() && p.pos_cells.iter().all(|v| v.is_finite());
            if !finite || p.t_steps < prev {
                return Some(i);
            }
            prev = p.t_steps;
        }
        None
    }
}

/// The point a fraction `s` of the way from `a` to `b`.
pub fn lerp(a: [f64; 2], b: [f64; 2], s: f64) -> [f64; 2] {
    [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s]
}

fn in_terminal(p: [f64; 2]) -> bool {
    z_cells(p) == Some(TERMINAL)
}

/// Checks P0 on `tracks`, against `plan` when given.
pub fn p0(tracks: &[Track], plan: Option<&DiscretePlan>, params: P0Params) -> P0Report {
    p0_clocks(tracks, None, plan, params)
}

/// P0 when the approach and the separation need different time bases.
/// `own` are the tracks on each vehicle's own clock shifted to its plan time
/// 0 (approach and docking are the vehicle's own schedule); `common`, when
/// given, the same flights on one clock shared by the fleet (separation
/// compares two vehicles at the same moment, which two vehicle clocks need
/// not agree on), in steps since any fixed origin. `None`: `own` serves both.
pub fn p0_clocks(
    own: &[Track],
    common: Option<&[Track]>,
    plan: Option<&DiscretePlan>,
    params: P0Params,
) -> P0Report {
    let mut report = P0Report::default();
    let good = well_formed(own, &mut report.violations);
    let good_common = match common {
        Some(c) => well_formed(c, &mut report.violations),
        None => good.clone(),
    };

    let planned: HashMap<u32, &super::discrete::VehiclePath> = plan
        .map(|p| p.paths.iter().map(|v| (v.sysid, v)).collect())
        .unwrap_or_default();
    if let Some(plan) = plan {
        for v in &plan.paths {
            if !own.iter().any(|t| t.sysid == v.sysid) {
                report
                    .violations
                    .push(P0Violation::MissingTrack { sysid: v.sysid });
            }
        }
    }

    for tr in &good {
        let docked = approach(tr, planned.get(&tr.sysid).copied(), &mut report.violations);
        report.docked_step.push((tr.sysid, docked));
    }

    let (closest, close_calls) = separation(
        &good_common,
        params.rho_cells,
        // A common clock has its own origin: no plan time 0 to split at.
        common.is_none().then_some(params),
    );
    report.min_separation = closest;
    report.violations.extend(close_calls);
    report
}

/// P0 for a flight in which some vehicles were held: `abandoned` gives,
/// per vehicle, the plan time (steps) at which its plan was given up. The
/// plan's steps after that are abandoned, not violated: no approach, gap or
/// dock finding is made for them. Everything the vehicle flew is still
/// judged — its steps up to the hold, and its separation from the others
/// over the whole track, since a held vehicle is still there.
pub fn p0_abandoned(
    tracks: &[Track],
    plan: Option<&DiscretePlan>,
    params: P0Params,
    abandoned: &[(u32, f64)],
) -> P0Report {
    let mut report = p0(tracks, plan, params);
    let after = |sysid: u32, step: u32| {
        abandoned
            .iter()
            .any(|&(s, t)| s == sysid && f64::from(step) > t)
    };
    report.violations.retain(|v| match *v {
        P0Violation::Approach { sysid, step, .. } | P0Violation::Gap { sysid, step } => {
            !after(sysid, step)
        }
        P0Violation::Dock {
            sysid, dock_step, ..
        } => !after(sysid, dock_step),
        _ => true,
    });
    report.abandoned = abandoned.to_vec();
    report
}

/// The tracks whose samples are finite and in time order; one
/// [`P0Violation::BadSample`] for each other.
fn well_formed<'a>(tracks: &'a [Track], out: &mut Vec<P0Violation>) -> Vec<&'a Track> {
    let mut good = Vec::new();
    for tr in tracks {
        match tr.bad_sample() {
            Some(index) => out.push(P0Violation::BadSample {
                sysid: tr.sysid,
                index,
            }),
            None => good.push(tr),
        }
    }
    good
}

/// Def. 2.2 from the grid alone, for a recording with neither a plan nor a
/// known time 0: along each (piecewise-linear) track every change of cell is
/// to an inward neighbour, checked at every cell border the track crosses,
/// not only at samples; the track ends in the terminal cell; every pair
/// stays more than ρ apart while both are outside it (the exact minimum, as
/// in [`p0`]). `docked_step` is the first whole step at or after the
/// entry into the terminal cell, on the tracks' time base.
pub fn grid_alone(tracks: &[Track], params: P0Params) -> P0Report {
    let mut report = P0Report::default();
    let good = well_formed(tracks, &mut report.violations);
    for tr in &good {
        let mut docked = None;
        let mut prev: Option<Cell> = None;
        for (t, cell) in cells_along(tr) {
            if let Some(p) = prev
                && p != cell
                && !p.is_inward_step_to(cell)
            {
                report.violations.push(P0Violation::Outward {
                    sysid: tr.sysid,
                    t_steps: t,
                    from: p,
                    to: cell,
                });
            }
            if docked.is_none() && cell == TERMINAL {
                docked = Some(t.max(0.0).ceil() as u32);
            }
            prev = Some(cell);
        }
        if let (Some(last), Some(p)) = (
            tr.points.last(),
            tr.points.last().and_then(|p| z_cells(p.pos_cells)),
        ) && p != TERMINAL
        {
            report.violations.push(P0Violation::NotDocked {
                sysid: tr.sysid,
                t_steps: last.t_steps,
                actual: p,
            });
        }
        report.docked_step.push((tr.sysid, docked));
    }
    // No time 0 here: negative times are not a settle phase.
    let (closest, close_calls) = separation(&good, params.rho_cells, None);
    report.min_separation = closest;
    report.violations.extend(close_calls);
    report
}

/// The cells a piecewise-linear track passes through, each with the time it
/// enters it: between two samples, the cell after every border crossing is
/// Z of the midpoint before the next crossing (so Z's tie-break decides a
/// point on a border, as everywhere else).
fn cells_along(tr: &Track) -> Vec<(f64, Cell)> {
    let mut out: Vec<(f64, Cell)> = Vec::new();
    let mut push = |t: f64, c: Option<Cell>| {
        if let Some(c) = c
            && out.last().is_none_or(|l| l.1 != c)
        {
            out.push((t, c));
        }
    };
    let Some(first) = tr.points.first() else {
        return out;
    };
    push(first.t_steps, z_cells(first.pos_cells));
    for w in tr.points.windows(2) {
        let (a, b) = (w[0], w[1]);
        // Parameters s in (0, 1) where a coordinate crosses a border k + 1/2.
        let mut cross: Vec<f64> = Vec::new();
        for axis in 0..2 {
            let (u0, u1) = (a.pos_cells[axis], b.pos_cells[axis]);
            if u0 == u1 {
                continue;
            }
            let (lo, hi) = (u0.min(u1), u0.max(u1));
            // A glitch thousands of cells away is judged by its end cells
            // alone rather than walked border by border.
            if hi - lo > 1e4 {
                continue;
            }
            let mut k = (lo - 0.5).ceil();
            while k + 0.5 <= hi {
                let s = (k + 0.5 - u0) / (u1 - u0);
                if s > 0.0 && s < 1.0 {
                    cross.push(s);
                }
                k += 1.0;
            }
        }
        cross.sort_by(f64::total_cmp);
        cross.dedup();
        let at = |s: f64| a.t_steps + (b.t_steps - a.t_steps) * s;
        for (i, &s) in cross.iter().enumerate() {
            let next = cross.get(i + 1).copied().unwrap_or(1.0);
            push(
                at(s),
                z_cells(lerp(a.pos_cells, b.pos_cells, (s + next) / 2.0)),
            );
        }
        push(b.t_steps, z_cells(b.pos_cells));
    }
    out
}

/// Terminal approach and docking of one vehicle; returns its first step in
/// the terminal cell.
fn approach(
    tr: &Track,
    path: Option<&super::discrete::VehiclePath>,
    out: &mut Vec<P0Violation>,
) -> Option<u32> {
    let sysid = tr.sysid;
    let Some(start) = tr.position_at(0.0).and_then(z_cells) else {
        out.push(P0Violation::Gap { sysid, step: 0 });
        return None;
    };
    let dock_step = path.map_or(start.level(), |p| p.dock_step());
    let mut prev = start;
    let mut first_docked = (start == TERMINAL).then_some(0);
    if let Some(p) = path
        && p.start != start
    {
        out.push(P0Violation::Approach {
            sysid,
            step: 0,
            expected: p.start,
            actual: start,
        });
    }
    for k in 1..=dock_step {
        let Some(cell) = tr.position_at(f64::from(k)).and_then(z_cells) else {
            out.push(P0Violation::Gap { sysid, step: k });
            return first_docked;
        };
        if first_docked.is_none() && cell == TERMINAL {
            first_docked = Some(k);
        }
        let ok = match path {
            Some(p) => p.cell_at(k) == cell,
            // Without a plan only the move rule is known: the cell must be an
            // inward neighbour of the previous one.
            None => prev.is_inward_step_to(cell),
        };
        if !ok && k < dock_step {
            let expected = match path {
                Some(p) => p.cell_at(k),
                None => prev.inward_neighbours().next().unwrap_or(TERMINAL),
            };
            out.push(P0Violation::Approach {
                sysid,
                step: k,
                expected,
                actual: cell,
            });
        }
        if k == dock_step && cell != TERMINAL {
            out.push(P0Violation::Dock {
                sysid,
                dock_step,
                actual: cell,
            });
        }
        prev = cell;
    }
    first_docked
}

/// The exact minimum distance of every pair of piecewise-linear tracks
/// while both are outside the terminal cell, and one violation per pair
/// (its closest approach) that comes within `rho` — before plan time 0,
/// with `settle`, within min(ρ, d₀ − 2ε) (see the module docs).
fn separation(
    tracks: &[&Track],
    rho: f64,
    settle: Option<P0Params>,
) -> (Option<Closest>, Vec<P0Violation>) {
    let mut best: Option<Closest> = None;
    let mut close = Vec::new();
    for (i, a) in tracks.iter().enumerate() {
        for b in &tracks[i + 1..] {
            let windows = match settle {
                Some(p) => {
                    let d0 = start_distance(a, b).filter(|(t, _)| *t < 0.0);
                    let before = d0.map(|(_, d)| rho.min(d - 2.0 * p.epsilon_cells));
                    [
                        (f64::NEG_INFINITY, 0.0, before),
                        (0.0, f64::INFINITY, Some(rho)),
                    ]
                }
                None => [
                    (f64::NEG_INFINITY, f64::INFINITY, Some(rho)),
                    (0.0, 0.0, None),
                ],
            };
            let mut pair: Option<Closest> = None;
            for (from, to, bound) in windows {
                let Some(bound) = bound else { continue };
                let Some(c) = pair_min(a, b, from, to) else {
                    continue;
                };
                if pair.is_none_or(|x| c.distance_cells < x.distance_cells) {
                    pair = Some(c);
                }
                if c.distance_cells <= bound
                    && !close
                        .iter()
                        .any(|v: &P0Violation| v.involves(a.sysid) && v.involves(b.sysid))
                {
                    close.push(P0Violation::Separation {
                        sysids: c.sysids,
                        t_steps: c.t_steps,
                        distance_cells: c.distance_cells,
                    });
                }
            }
            if let Some(c) = pair
                && best.is_none_or(|x| c.distance_cells < x.distance_cells)
            {
                best = Some(c);
            }
        }
    }
    (best, close)
}

/// The first common sample time of two tracks and their distance then.
fn start_distance(a: &Track, b: &Track) -> Option<(f64, f64)> {
    let t = a.points.first()?.t_steps.max(b.points.first()?.t_steps);
    let (pa, pb) = (a.position_at(t)?, b.position_at(t)?);
    Some((t, (pa[0] - pb[0]).hypot(pa[1] - pb[1])))
}

/// Closest approach of two tracks over their common span within
/// [`from`, `to`], excluding times when either is inside the terminal cell.
fn pair_min(a: &Track, b: &Track, from: f64, to: f64) -> Option<Closest> {
    let (a0, a1) = (a.points.first()?.t_steps, a.points.last()?.t_steps);
    let (b0, b1) = (b.points.first()?.t_steps, b.points.last()?.t_steps);
    let (lo, hi) = (a0.max(b0).max(from), a1.min(b1).min(to));
    if lo > hi {
        return None;
    }
    // Merged breakpoints: on each interval between them both tracks are
    // straight, so the relative position is affine in time.
    let mut ts: Vec<f64> = a
        .points
        .iter()
        .chain(&b.points)
        .map(|p| p.t_steps)
        .filter(|&t| t >= lo && t <= hi)
        .chain([lo, hi])
        .collect();
    ts.sort_by(f64::total_cmp);
    ts.dedup();
    let mut best: Option<Closest> = None;
    let mut consider = |t: f64| {
        let (Some(pa), Some(pb)) = (a.position_at(t), b.position_at(t)) else {
            return;
        };
        if in_terminal(pa) || in_terminal(pb) {
            return;
        }
        let d = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2)).sqrt();
        if best.is_none_or(|x| d < x.distance_cells) {
            best = Some(Closest {
                sysids: [a.sysid, b.sysid],
                t_steps: t,
                distance_cells: d,
            });
        }
    };
    for w in ts.windows(2) {
        let (t0, t1) = (w[0], w[1]);
        consider(t0);
        consider(t1);
        // Interior minimum of |r0 + (r1 - r0) s|², s in (0, 1).
        let (Some(pa0), Some(pb0), Some(pa1), Some(pb1)) = (
            a.position_at(t0),
            b.position_at(t0),
            a.position_at(t1),
            b.position_at(t1),
        ) else {
            continue;
        };
        let r0 = [pa0[0] - pb0[0], pa0[1] - pb0[1]];
        let dr = [pa1[0] - pb1[0] - r0[0], pa1[1] - pb1[1] - r0[1]];
        let dd = dr[0] * dr[0] + dr[1] * dr[1];
        if dd > 0.0 {
            let s = -(r0[0] * dr[0] + r0[1] * dr[1]) / dd;
            if s > 0.0 && s < 1.0 {
                consider(t0 + s * (t1 - t0));
            }
        }
    }
    if ts.len() == 1 {
        consider(ts[0]);
    }
    best
}

#[cfg(test)]
mod tests;
