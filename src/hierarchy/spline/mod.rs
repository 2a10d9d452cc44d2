//! Level 1: monotone smoothing splines (X1 = C¹ piecewise-cubic paths, C² at
//! the optimum), their evaluation, and the per-vehicle convex solve.
//!
//! Everything here is dimensionless: one cell = 1, one step = 1, the terminal
//! at the origin. Pure: depends on clarabel and rayon only (no
//! tokio, sockets, clock or files).
//!
//! A path is a list of cubic Hermite [`Piece`]s, contiguous in time, of any
//! length (the fast path emits one constant piece for a whole hold). The
//! solver ([`solve`]) minimises
//!
//! ```text
//!   ∫ |p̈|² dt + τ Σ_k |p(k) − ξ_k|²
//! ```
//!
//! over such paths, with each axis monotone toward the terminal for ALL t
//! (exactly: one 3-dimensional second-order cone per piece and axis, see
//! DESIGN.md), the interior-passage disc |p(k) − ξ_k| ≤ 1/2 − ε at knots
//! k = 1..p (knot 0 is the measured state, not planned), the initial state
//! given and the end docked at rest (or free). The true optimum may rest
//! inside an interval, which one cubic per interval cannot represent. [`solve`]
//! first solves the continuous problem directly in the integer-knot states
//! with the closed-form transfer and certifies it by its KKT conditions
//! (`fast/`, [`Method::Certified`]); where that does not certify (separation
//! cuts, a knot disc active with both axes moving, an active set it cannot
//! settle) clarabel solves the conic program and refines (`solve/`, which
//! says what that refinement guarantees).
//!
//! Acceleration ramps ([`Params::ramp_steps`] r > 0). The optimum above is
//! C² inside (ẍ is continuous even where a rest begins or ends), but a path
//! from rest starts with a finite acceleration and docks with one: a step
//! from and to hovering, which a jerk-limited autopilot (ArduCopter,
//! PSC_JERK_NE = 5 m/s³) takes most of a second to build, lagging the plan
//! meanwhile. With ramps, on every axis that moves the first r steps are
//! one cubic from zero acceleration, joined to the rest of the
//! path with continuous acceleration, and likewise the last r steps into
//! the dock end at zero acceleration: linear rows in the conic program, and
//! on the fast path a closed-form quadratic energy of the ramped interval
//! (certified only where its two cubics are strictly monotone, else
//! clarabel decides). The program is otherwise the same; without ramps it
//! is unchanged.

mod fast;
mod fleet;
pub(crate) mod poly;
mod solve;
mod unconstrained;

pub use fleet::{FleetError, FleetPlan, solve_fleet};

pub use solve::{Constraints, Cut, KnotBound, solve, solve_conic, solve_with};
pub use unconstrained::solve_unconstrained;

/// How one solve's fast path used the compression of long holds
/// (`fast/compress.rs`): the axes it compressed, and of those the ones whose
/// optimum moved inside a hold, so that they were solved again uncompressed.
/// A profiling aid (the examples sum it over a fleet); the result is the same
/// either way.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HoldCompression {
    pub axes: u8,
    pub fell_back: u8,
}

/// One cubic Hermite piece on [t0, t1]: end positions and velocities in
/// cells and cells/step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Piece {
    pub t0: f64,
    pub t1: f64,
    pub p0: [f64; 2],
    pub v0: [f64; 2],
    pub p1: [f64; 2],
    pub v1: [f64; 2],
}

impl Piece {
    /// Power-basis coefficients of axis `a` in local time τ = t − t0.
    pub fn coeffs(&self, a: usize) -> [f64; 4] {
        let h = self.t1 - self.t0;
        let (x0, v0, x1, v1) = (self.p0[a], self.v0[a], self.p1[a], self.v1[a]);
        if h <= 0.0 {
            return [x0, 0.0, 0.0, 0.0];
        }
        let c2 = (3.0 * (x1 - x0) / h - 2.0 * v0 - v1) / h;
        let c3 = (2.0 * (x0 - x1) / h + v0 + v1) / (h * h);
        [x0, v0, c2, c3]
    }

    /// ∫ ẍ² + ÿ² over the piece (exact).
    pub fn energy(&self) -> f64 {
        let h = self.t1 - self.t0;
        (0..2)
            .map(|a| hermite_energy(self.p1[a] - self.p0[a], h, self.v0[a], self.v1[a]))
            .sum()
    }

    /// The piece mirrored through the origin (positions and velocities
    /// negated, the same times): its minimum velocity is this one's maximum,
    /// negated.
    pub fn negated(&self) -> Piece {
        Piece {
            p0: self.p0.map(|x| -x),
            v0: self.v0.map(|x| -x),
            p1: self.p1.map(|x| -x),
            v1: self.v1.map(|x| -x),
            ..*self
        }
    }

    /// The exact minimum over the piece of axis `a`'s velocity, and where.
    pub fn min_velocity(&self, a: usize) -> (f64, f64) {
        let c = self.coeffs(a);
        let dv = [c[1], 2.0 * c[2], 3.0 * c[3]];
        let (tau, v) = poly::min_on(&dv, 0.0, self.t1 - self.t0);
        (self.t0 + tau, v)
    }
}

/// ∫_0^h ẍ² of the cubic Hermite with displacement `delta` and end
/// velocities `va`, `vb`.
pub fn hermite_energy(delta: f64, h: f64, va: f64, vb: f64) -> f64 {
    let m = delta - h * (va + vb) / 2.0;
    12.0 * m * m / (h * h * h) + (vb - va) * (vb - va) / h
}

/// The least ∫ẍ² over all paths on one interval of length `h` from velocity
/// `va` ≥ 0 to `vb` ≥ 0 covering `delta` ≥ 0 with ẋ ≥ 0 throughout
/// (DESIGN.md's closed form): the Hermite cubic if it is monotone, else
/// decelerate, rest, accelerate. `f64::INFINITY` if impossible.
pub fn monotone_transfer_energy(delta: f64, h: f64, va: f64, vb: f64) -> f64 {
    if delta < 0.0 || va < 0.0 || vb < 0.0 || h <= 0.0 {
        return f64::INFINITY;
    }
    if 3.0 * delta / h >= va + vb - (va * vb).sqrt() {
        hermite_energy(delta, h, va, vb)
    } else if delta == 0.0 {
        // Only reachable with va = vb = 0 excluded above: a positive speed
        // cannot stop within zero distance.
        f64::INFINITY
    } else {
        let s = va.powf(1.5) + vb.powf(1.5);
        4.0 * s * s / (9.0 * delta)
    }
}

/// For the rest branch of [`monotone_transfer_energy`]: the durations of the
/// deceleration and of the acceleration (their sum ≤ h).
pub(crate) fn rest_durations(delta: f64, va: f64, vb: f64) -> (f64, f64) {
    let (ra, rb) = (va.max(0.0).powf(1.5), vb.max(0.0).powf(1.5));
    let s = ra + rb;
    if s <= 0.0 {
        return (0.0, 0.0);
    }
    let d1 = delta * ra / s;
    let d2 = delta * rb / s;
    let t1 = if va > 0.0 { 3.0 * d1 / va } else { 0.0 };
    let t2 = if vb > 0.0 { 3.0 * d2 / vb } else { 0.0 };
    (t1, t2)
}

/// The direction each axis must move in to approach the terminal from `p0`
/// (+1, −1, or 0 for an axis already on the terminal's line), and `v0`
/// clipped into that monotone cone, with which axes were clipped.
pub fn clip_velocity(p0: [f64; 2], v0: [f64; 2]) -> ([f64; 2], [f64; 2], [bool; 2]) {
    let mut dir = [0.0; 2];
    let mut v = v0;
    let mut clipped = [false; 2];
    for a in 0..2 {
        dir[a] = if p0[a].abs() < 1e-12 {
            0.0
        } else {
            -p0[a].signum()
        };
        if dir[a] * v[a] < 0.0 || (dir[a] == 0.0 && v[a] != 0.0) {
            v[a] = 0.0;
            clipped[a] = true;
        }
    }
    (dir, v, clipped)
}

/// A C¹ path made of contiguous cubic Hermite pieces. Before its first time
/// it is at its first point, after its last time at rest at its last point.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Spline {
    pub pieces: Vec<Piece>,
}

/// Position, velocity and acceleration at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub p: [f64; 2],
    pub v: [f64; 2],
    pub a: [f64; 2],
}

impl Spline {
    pub fn start_time(&self) -> f64 {
        self.pieces.first().map_or(0.0, |p| p.t0)
    }

    pub fn end_time(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.t1)
    }

    /// The piece holding time t (clamped to the ends).
    fn piece_at(&self, t: f64) -> Option<&Piece> {
        let i = self.pieces.partition_point(|p| p.t1 < t);
        self.pieces.get(i.min(self.pieces.len().saturating_sub(1)))
    }

    /// Position, velocity and acceleration at t.
    pub fn state(&self, t: f64) -> State {
        let Some(piece) = self.piece_at(t) else {
            return State {
                p: [0.0; 2],
                v: [0.0; 2],
                a: [0.0; 2],
            };
        };
        if t <= piece.t0 && t < self.start_time() {
            return State {
                p: piece.p0,
                v: [0.0; 2],
                a: [0.0; 2],
            };
        }
        if t > piece.t1 {
            return State {
                p: piece.p1,
                v: [0.0; 2],
                a: [0.0; 2],
            };
        }
        let tau = t - piece.t0;
        let mut s = State {
            p: [0.0; 2],
            v: [0.0; 2],
            a: [0.0; 2],
        };
        for a in 0..2 {
            let c = piece.coeffs(a);
            s.p[a] = c[0] + tau * (c[1] + tau * (c[2] + tau * c[3]));
            s.v[a] = c[1] + tau * (2.0 * c[2] + 3.0 * tau * c[3]);
            s.a[a] = 2.0 * c[2] + 6.0 * tau * c[3];
        }
        if t == piece.t1 {
            // The end state exactly, not the power basis's rounding of it
            // (a docked path ends at 0, not at 1e-16).
            s.p = piece.p1;
            s.v = piece.v1;
        }
        s
    }

    pub fn position(&self, t: f64) -> [f64; 2] {
        self.state(t).p
    }

    /// `self.position(k)` at k = 0, 1, 2, … (the same bits, endlessly),
    /// walking the pieces once instead of a binary search per knot, for a path
    /// that starts at 0.
    pub fn knot_positions(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        let (s, pieces, mut at) = (self, &self.pieces, 0);
        (0..).map_while(move |k: usize| {
            let t = k as f64;
            // `Spline::state`'s piece: the first that ends at or after t (else the last).
            while at + 1 < pieces.len() && pieces[at].t1 < t {
                at += 1;
            }
            let Some(piece) = pieces.get(at) else {
                return Some(s.position(t));
            };
            if t < s.start_time() {
                return Some(s.position(t));
            }
            if t >= piece.t1 {
                return Some(piece.p1);
            }
            let tau = t - piece.t0;
            Some(std::array::from_fn(|a| {
                let c = piece.coeffs(a);
                c[0] + tau * (c[1] + tau * (c[2] + tau * c[3]))
            }))
        })
    }

    pub fn velocity(&self, t: f64) -> [f64; 2] {
        self.state(t).v
    }

    pub fn acceleration(&self, t: f64) -> [f64; 2] {
        self.state(t).a
    }

    /// ∫ |p̈|² over the whole path.
    pub fn energy(&self) -> f64 {
        self.pieces.iter().map(Piece::energy).sum()
    }

    /// The exact maximum of |ṗ| (cells/step) and where it occurs.
    ///
    /// A piece whose velocity cannot beat the best so far is skipped: ṗ
    /// on a piece is a quadratic Bézier curve, inside the hull of its three
    /// control points, so their largest norm bounds |ṗ| there. The skip
    /// needs that bound to be below the best by a relative 1e-9, far more
    /// than the rounding of the exact search (whose terms are all of the
    /// control points' size), so the result is the one without skipping.
    pub fn max_speed(&self) -> (f64, f64) {
        let mut best = (self.start_time(), 0.0);
        for piece in &self.pieces {
            let h = piece.t1 - piece.t0;
            let [cx, cy] = [piece.coeffs(0), piece.coeffs(1)];
            let bound = velocity_hull(&cx, &cy, h);
            if bound * (1.0 + 1e-9) < best.1 {
                continue;
            }
            let vx = [cx[1], 2.0 * cx[2], 3.0 * cx[3]];
            let vy = [cy[1], 2.0 * cy[2], 3.0 * cy[3]];
            let sq = poly::add(&poly::mul(&vx, &vx), &poly::mul(&vy, &vy));
            let (tau, v2) = poly::max_on(&sq, 0.0, h);
            if v2 > best.1 {
                best = (piece.t0 + tau, v2);
            }
        }
        (best.0, best.1.max(0.0).sqrt())
    }

    /// The exact maximum of |p̈| (cells/step²) and where: p̈ is linear on a
    /// piece, so its norm is largest at a piece end.
    pub fn max_accel(&self) -> (f64, f64) {
        let mut best = (self.start_time(), 0.0f64);
        for piece in &self.pieces {
            let h = piece.t1 - piece.t0;
            let c = [piece.coeffs(0), piece.coeffs(1)];
            for (tau, t) in [(0.0, piece.t0), (h, piece.t1)] {
                let a = c.map(|c| 2.0 * c[2] + 6.0 * tau * c[3]);
                let n = a[0].hypot(a[1]);
                if n > best.1 {
                    best = (t, n);
                }
            }
        }
        best
    }
}

/// The largest squared norm of the Bézier control points of the velocity
/// (c1 + 2 c2 τ + 3 c3 τ² per axis, τ in [0, h]): a bound on |ṗ|² there.
fn velocity_hull(cx: &[f64; 4], cy: &[f64; 4], h: f64) -> f64 {
    let control = |c: &[f64; 4]| {
        [
            c[1],
            c[1] + c[2] * h,
            c[1] + h * (2.0 * c[2] + 3.0 * c[3] * h),
        ]
    };
    let (bx, by) = (control(cx), control(cy));
    (0..3)
        .map(|k| bx[k] * bx[k] + by[k] * by[k])
        .fold(0.0, f64::max)
}

/// What happens at the last knot t_p.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum EndCondition {
    /// At the terminal centre at rest.
    #[default]
    Dock,
    /// Position and velocity free (still in the last cell's disc, monotone,
    /// never past the axis).
    Free,
}

/// The parameters of Level 1 (dimensionless).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Weight τ of the waypoint penalty (> 0, finite).
    pub tau: f64,
    /// Tracking bound ε in cells: the knot disc has radius 1/2 − ε.
    pub epsilon: f64,
    pub end: EndCondition,
    /// Length in steps (0 ≤ r < 1/2) of the acceleration ramps: with r > 0
    /// every axis starts with zero acceleration (a hovering or cruising
    /// vehicle has none), and a docked path docks with zero acceleration,
    /// each over one cubic piece of length r joined to the rest of the
    /// path with continuous acceleration. A jerk-limited autopilot
    /// (ArduCopter's PSC_JERK_NE, 5 m/s³) cannot follow an acceleration
    /// step, which is what a path from rest starts with otherwise. 0: no
    /// ramps (the plain program).
    pub ramp_steps: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            tau: 100.0,
            epsilon: 0.0,
            end: EndCondition::Dock,
            ramp_steps: 0.0,
        }
    }
}

/// One vehicle's problem in cells and steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Cell centres ξ_0..ξ_p at steps 0..p (a held step repeats its cell).
    pub waypoints: Vec<[f64; 2]>,
    /// Measured position at t = 0.
    pub p0: [f64; 2],
    /// Measured velocity at t = 0 (clipped into the monotone cone).
    pub v0: [f64; 2],
}

impl Problem {
    /// A vehicle at rest on its first waypoint (the benches' and tests'
    /// fleets, which have no measured state).
    pub fn at_rest(waypoints: Vec<[f64; 2]>) -> Problem {
        Problem {
            p0: waypoints[0],
            v0: [0.0, 0.0],
            waypoints,
        }
    }
}

/// A solved vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub spline: Spline,
    /// ∫|u|² + τ Σ|p(k) − ξ_k|², evaluated on the returned spline.
    pub objective: f64,
    pub energy: f64,
    pub penalty: f64,
    /// The initial velocity actually used, after clipping.
    pub v0_used: [f64; 2],
    /// Which axes of the initial velocity were clipped into the cone.
    pub v0_clipped: [bool; 2],
    /// Refinement rounds after the first solve.
    pub refinements: usize,
    /// Why refinement stopped early (a solver status other than Solved on a
    /// refined knot set), if it did: the path returned is the best feasible
    /// one found, but may not be the exact optimum.
    pub refinement_status: Option<String>,
    /// The objective of the first solve (one cubic per interval, plus any
    /// knot the initial speed needs), for comparison.
    pub objective_one_cubic: f64,
    /// Which method produced it.
    pub method: Method,
    /// Whether it has the acceleration ramps ([`Params::ramp_steps`]):
    /// false when none were asked for, or when no path met them and this
    /// is the optimum without them.
    pub ramped: bool,
    /// The fast path's compression of long holds (zero off it).
    pub hold_compression: HoldCompression,
}

/// How a [`Solution`] was found; both are the optimum of the continuous
/// problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The structured Newton solve on the integer knots, certified by its
    /// KKT conditions (see `fast/`); no conic solve.
    Certified,
    /// clarabel with refinement (separation constraints, active knot discs,
    /// or a fast-path certificate that failed).
    Conic,
}

impl Solution {
    /// The states at the original knots t = 0..p.
    pub fn knot_states(&self) -> Vec<(f64, [f64; 2], [f64; 2])> {
        let p = self.spline.end_time().round() as usize;
        (0..=p)
            .map(|k| {
                let s = self.spline.state(k as f64);
                (k as f64, s.p, s.v)
            })
            .collect()
    }
}

/// Why a vehicle's spline could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SplineError {
    #[error("vehicle {vehicle}: {what}")]
    BadInput { vehicle: usize, what: String },
    #[error("vehicle {vehicle}: infeasible: {reason}")]
    Infeasible { vehicle: usize, reason: String },
    #[error("vehicle {vehicle}: the convex solver stopped with status {status} ({context})")]
    Solver {
        vehicle: usize,
        status: String,
        context: String,
    },
}

#[cfg(test)]
mod exact_tests;

#[cfg(test)]
mod tests {
    use super::*;

    fn piece() -> Piece {
        Piece {
            t0: 1.0,
            t1: 3.0,
            p0: [0.0, 1.0],
            v0: [1.0, -0.5],
            p1: [2.0, 0.0],
            v1: [0.2, 0.0],
        }
    }

    #[test]
    fn hermite_interpolates_its_ends() {
        let s = Spline {
            pieces: vec![piece()],
        };
        let a = s.state(1.0);
        let b = s.state(3.0);
        assert_eq!(a.p, [0.0, 1.0]);
        // Exactly, not to rounding: a docked path's end is read back as 0.
        assert_eq!((b.p, b.v), (piece().p1, piece().v1));
        for ax in 0..2 {
            assert!((a.v[ax] - piece().v0[ax]).abs() < 1e-12);
            assert!((b.p[ax] - piece().p1[ax]).abs() < 1e-12);
            assert!((b.v[ax] - piece().v1[ax]).abs() < 1e-12);
        }
    }

    #[test]
    fn energy_matches_numerical_integration() {
        let p = piece();
        let s = Spline { pieces: vec![p] };
        let n = 20_000;
        let dt = (p.t1 - p.t0) / n as f64;
        let num: f64 = (0..n)
            .map(|i| {
                let a = s.acceleration(p.t0 + (i as f64 + 0.5) * dt);
                (a[0] * a[0] + a[1] * a[1]) * dt
            })
            .sum();
        assert!((num - p.energy()).abs() < 1e-6 * p.energy(), "{num}");
    }

    #[test]
    fn closed_form_is_continuous_at_the_branch_switch() {
        let (h, va, vb): (f64, f64, f64) = (1.0, 2.0, 0.5);
        let delta = h * (va + vb - (va * vb).sqrt()) / 3.0;
        let below = monotone_transfer_energy(delta * (1.0 - 1e-9), h, va, vb);
        let above = monotone_transfer_energy(delta * (1.0 + 1e-9), h, va, vb);
        assert!((below - above).abs() < 1e-6 * above, "{below} {above}");
        let (t1, t2) = rest_durations(delta, va, vb);
        assert!((t1 + t2 - h).abs() < 1e-9, "rest fits exactly: {t1} + {t2}");
    }

    /// `Spline::max_speed` without skipping pieces.
    fn max_speed_plain(s: &Spline) -> (f64, f64) {
        let mut best = (s.start_time(), 0.0);
        for piece in &s.pieces {
            let [cx, cy] = [piece.coeffs(0), piece.coeffs(1)];
            let vx = [cx[1], 2.0 * cx[2], 3.0 * cx[3]];
            let vy = [cy[1], 2.0 * cy[2], 3.0 * cy[3]];
            let sq = poly::add(&poly::mul(&vx, &vx), &poly::mul(&vy, &vy));
            let (tau, v2) = poly::max_on(&sq, 0.0, piece.t1 - piece.t0);
            if v2 > best.1 {
                best = (piece.t0 + tau, v2);
            }
        }
        (best.0, best.1.max(0.0).sqrt())
    }

    #[test]
    fn max_speed_skips_only_pieces_that_cannot_win() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut skipped = 0;
        for case in 0..2_000 {
            // Long near-constant runs (most pieces skipped) and wild ones,
            // pieces of a step or much shorter.
            let wild = case % 3 == 0;
            let mut t = 0.0;
            let mut p = [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0)];
            let mut v = [1.0, 0.0];
            let pieces: Vec<Piece> = (0..rng.random_range(1..40))
                .map(|_| {
                    let h = if rng.random_range(0..4) == 0 {
                        rng.random_range(1e-3..0.3)
                    } else {
                        1.0
                    };
                    let jitter = if wild { 1.0 } else { 1e-6 };
                    let v1 = [
                        1.0 + jitter * rng.random_range(-1.0..1.0),
                        jitter * rng.random_range(-1.0..1.0),
                    ];
                    let p1 = [
                        p[0] + h * (v[0] + v1[0]) / 2.0,
                        p[1] + h * (v[1] + v1[1]) / 2.0,
                    ];
                    let piece = Piece {
                        t0: t,
                        t1: t + h,
                        p0: p,
                        v0: v,
                        p1,
                        v1,
                    };
                    (t, p, v) = (t + h, p1, v1);
                    piece
                })
                .collect();
            let s = Spline { pieces };
            let got = s.max_speed();
            assert_eq!(got, max_speed_plain(&s), "case {case}");
            let best2 = got.1 * got.1;
            skipped += s
                .pieces
                .iter()
                .filter(|pc| {
                    let h = pc.t1 - pc.t0;
                    velocity_hull(&pc.coeffs(0), &pc.coeffs(1), h) * (1.0 + 1e-9) < best2
                })
                .count();
        }
        // The skip is taken, not only allowed.
        assert!(skipped > 10_000, "{skipped}");
    }

    #[test]
    fn exact_min_velocity_of_a_piece() {
        // ẋ = 1·(1−s)² + 2β s(1−s) + 1·s² with β = −0.5: min at s = 1/2 is 0.25.
        let p = Piece {
            t0: 0.0,
            t1: 1.0,
            p0: [0.0; 2],
            v0: [1.0, 0.0],
            p1: [0.5, 0.0],
            v1: [1.0, 0.0],
        };
        let (t, v) = p.min_velocity(0);
        assert!(
            (t - 0.5).abs() < 1e-9 && (v - 0.25).abs() < 1e-12,
            "{t} {v}"
        );
    }
}
