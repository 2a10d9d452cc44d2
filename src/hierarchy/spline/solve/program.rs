//! The conic program on one knot set (`Setup::solve_on`): Hermite pieces
//! between the knots, the monotonicity cones, the knot discs, the rest
//! windows pinned or free, the separation cuts and knot bounds, collected
//! in triplets (`Builder`) and solved by clarabel. Pure; depends on
//! [`super::setup`] and clarabel.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use super::setup::Setup;
use super::{Cut, KnotBound, MIN_KNOT_GAP};
use crate::hierarchy::spline::{EndCondition, Piece, Solution, Spline, SplineError};

impl Setup<'_> {
    pub(super) fn solve_on(
        &self,
        extra: &[f64],
        windows: &[[Option<(f64, f64)>; 2]],
        pin: bool,
        cuts: &[Cut],
        bounds: &[KnotBound],
        rough: bool,
    ) -> Result<Solution, SplineError> {
        let p = self.p;
        let mut knots: Vec<f64> = Vec::with_capacity(p + 1 + extra.len() + 4 * p);
        let mut orig: Vec<usize> = Vec::with_capacity(p + 1); // index of knot k in `knots`
        for k in 0..=p {
            orig.push(knots.len());
            knots.push(k as f64);
            if k < p {
                let mut inner: Vec<f64> = windows[k]
                    .iter()
                    .flatten()
                    .flat_map(|&(a, b)| [a, b])
                    .chain(extra.iter().copied())
                    .filter(|&t| {
                        t > k as f64 + MIN_KNOT_GAP / 2.0 && t < k as f64 + 1.0 - MIN_KNOT_GAP / 2.0
                    })
                    .collect();
                inner.sort_by(f64::total_cmp);
                inner.dedup_by(|b, a| (*b - *a).abs() < MIN_KNOT_GAP / 2.0);
                knots.extend(inner);
            }
        }
        let knot_index = |t: f64| {
            let i = knots.partition_point(|&x| x < t - MIN_KNOT_GAP / 2.0);
            i.min(knots.len() - 1)
        };
        // Pieces (and knots) at rest on an axis, from the windows.
        let mut rest_piece = vec![[false; 2]; knots.len()];
        let mut rest_pins: Vec<(usize, usize, usize)> = Vec::new(); // (axis, ja, jb)
        for w in windows {
            for (a, win) in w.iter().enumerate() {
                if let Some((ta, tb)) = *win {
                    let (ja, jb) = (knot_index(ta), knot_index(tb));
                    if jb > ja && pin {
                        for r in &mut rest_piece[ja..jb] {
                            r[a] = true;
                        }
                        rest_pins.push((a, ja, jb));
                    }
                }
            }
        }
        let m = knots.len() - 1; // pieces
        let xi = |j: usize, a: usize| (j * 2 + a) * 2;
        let vi = |j: usize, a: usize| (j * 2 + a) * 2 + 1;
        let wi = |j: usize, a: usize| 4 * (m + 1) + j * 2 + a;
        let n = 4 * (m + 1) + 2 * m;

        let mut b = Builder::new(n);
        // Solve for the deviation from the waypoints' piecewise-linear
        // interpolation (positions) and its slopes (velocities): in absolute
        // cells the objective carries τΣ|ξ_k|² (1e7 on a 100-step path) as a
        // constant, the relative gap tolerance is measured against it, and
        // clarabel stopped early or failed (InsufficientProgress) with the
        // path 10 % above its optimum.
        let w = &self.problem.waypoints;
        let slope = |k: usize, a: usize| w[k + 1][a] - w[k][a];
        for (j, &t) in knots.iter().enumerate() {
            let k = (t.floor() as usize).min(p - 1);
            let at_knot = t == k as f64 || t == (k + 1) as f64;
            for a in 0..2 {
                b.off[xi(j, a)] = w[k][a] + (t - k as f64) * slope(k, a);
                b.off[vi(j, a)] = if at_knot {
                    // Mean of the slopes either side (one at the ends).
                    let kk = t as usize;
                    0.5 * (slope(kk.saturating_sub(1), a) + slope(kk.min(p - 1), a))
                } else {
                    slope(k, a)
                };
            }
        }
        let tau = self.params.tau;
        // Energy: per piece and axis, two squared linear forms.
        for j in 0..m {
            let h = knots[j + 1] - knots[j];
            for a in 0..2 {
                let s = (12.0 / (h * h * h)).sqrt();
                b.square(&[
                    (xi(j + 1, a), s),
                    (xi(j, a), -s),
                    (vi(j, a), -s * h / 2.0),
                    (vi(j + 1, a), -s * h / 2.0),
                ]);
                let s2 = 1.0 / h.sqrt();
                b.square(&[(vi(j + 1, a), s2), (vi(j, a), -s2)]);
            }
        }
        // Waypoint penalty at the integer knots.
        for (k, &j) in orig.iter().enumerate() {
            for a in 0..2 {
                let target = self.problem.waypoints[k][a];
                b.diag(xi(j, a), 2.0 * tau);
                b.q[xi(j, a)] += -2.0 * tau * target;
            }
        }
        // Initial state.
        for a in 0..2 {
            b.zero(&[(xi(0, a), 1.0)], self.problem.p0[a]);
            b.zero(&[(vi(0, a), 1.0)], self.v0[a]);
        }
        // End.
        for a in 0..2 {
            let d = self.dir[a];
            if d == 0.0 {
                continue; // fixed at 0 below
            }
            match self.params.end {
                EndCondition::Dock => {
                    b.zero(&[(xi(m, a), 1.0)], 0.0);
                    b.zero(&[(vi(m, a), 1.0)], 0.0);
                }
                EndCondition::Free => {
                    // −d·x_m ≥ 0: never past the axis.
                    b.nonneg(&[(xi(m, a), d)], 0.0);
                }
            }
        }
        // Rest windows: velocity 0 and position constant on [a, b].
        let mut pinned_v = vec![[false; 2]; knots.len()];
        for a in 0..2 {
            // "Pinned" means fixed at zero: then the cone degenerates.
            pinned_v[0][a] = self.v0[a] == 0.0;
            if self.params.end == EndCondition::Dock || self.dir[a] == 0.0 {
                pinned_v[m][a] = true;
            }
        }
        for &(a, ja, jb) in &rest_pins {
            if self.dir[a] == 0.0 {
                continue;
            }
            for j in ja..=jb {
                if !pinned_v[j][a] {
                    pinned_v[j][a] = true;
                    b.zero(&[(vi(j, a), 1.0)], 0.0);
                }
                if j > ja {
                    b.zero(&[(xi(j, a), 1.0), (xi(ja, a), -1.0)], 0.0);
                }
            }
        }
        // Monotonicity, exactly, per piece and axis.
        for j in 0..m {
            let h = knots[j + 1] - knots[j];
            for a in 0..2 {
                let d = self.dir[a];
                if d == 0.0 {
                    if j == 0 {
                        for jj in 0..=m {
                            if jj > 0 {
                                b.zero(&[(xi(jj, a), 1.0)], 0.0);
                                b.zero(&[(vi(jj, a), 1.0)], 0.0);
                            }
                        }
                    }
                    b.zero(&[(wi(j, a), 1.0)], 0.0);
                    continue;
                }
                if rest_piece[j][a] {
                    // At rest (pinned below): a cone at its apex would only
                    // slow the interior-point method down.
                    b.zero(&[(wi(j, a), 1.0)], 0.0);
                    continue;
                }
                // s = w + d(3(x_b − x_a)/h − v_a − v_b) ≥ 0
                b.nonneg(
                    &[
                        (wi(j, a), -1.0),
                        (xi(j + 1, a), -3.0 * d / h),
                        (xi(j, a), 3.0 * d / h),
                        (vi(j, a), d),
                        (vi(j + 1, a), d),
                    ],
                    0.0,
                );
                if pinned_v[j][a] || pinned_v[j + 1][a] {
                    // One end velocity is fixed (at rest or measured): then
                    // ẋ ≥ 0 on the piece iff β ≥ 0 with w = 0 and the other
                    // end ≥ 0 — linear, no cone at its apex.
                    b.zero(&[(wi(j, a), 1.0)], 0.0);
                    let other = if pinned_v[j][a] {
                        vi(j + 1, a)
                    } else {
                        vi(j, a)
                    };
                    b.nonneg(&[(other, -d)], 0.0);
                    if pinned_v[j][a] && pinned_v[j + 1][a] {
                        b.nonneg(&[(vi(j, a), -d)], 0.0);
                    }
                    continue;
                }
                // (d(v_a + v_b), 2w, d(v_a − v_b)) ∈ SOC₃
                b.soc(&[
                    (vec![(vi(j, a), -d), (vi(j + 1, a), -d)], 0.0),
                    (vec![(wi(j, a), -2.0)], 0.0),
                    (vec![(vi(j, a), -d), (vi(j + 1, a), d)], 0.0),
                ]);
            }
        }
        // Interior passage at knots 1..p.
        for (k, &j) in orig.iter().enumerate().skip(1) {
            let wpt = self.problem.waypoints[k];
            b.soc(&[
                (vec![], self.radius),
                (vec![(xi(j, 0), -1.0)], -wpt[0]),
                (vec![(xi(j, 1), -1.0)], -wpt[1]),
            ]);
        }
        // Acceleration ramps: zero acceleration at t = 0 on every axis that
        // may move, and at the docked end; on that axis the ramped interval
        // is two cubics, one on the ramp and one on the rest of the
        // interval, joined with continuous acceleration (elsewhere the
        // optimum is C² by itself). Knots inside either cubic (the other
        // axis's, the refinement's) join with continuous acceleration and
        // jerk, which makes the pieces one cubic: the same class as the
        // fast path's ramps, and without it extra knots would let the
        // acceleration jump just past the ramp. On a piece of length h the
        // acceleration at its start is (6(x_b − x_a)/h − 4v_a − 2v_b)/h, at
        // its end (−6(x_b − x_a)/h + 2v_a + 4v_b)/h, its jerk
        // 6(2(x_a − x_b)/h + v_a + v_b)/h²: linear rows. A piece at rest
        // (pinned) has none, so its rows are left out (they would repeat
        // the pins).
        let accel_start = |j: usize, a: usize, sign: f64| {
            let h = knots[j + 1] - knots[j];
            vec![
                (xi(j + 1, a), sign * 6.0 / (h * h)),
                (xi(j, a), -sign * 6.0 / (h * h)),
                (vi(j, a), -sign * 4.0 / h),
                (vi(j + 1, a), -sign * 2.0 / h),
            ]
        };
        let accel_end = |j: usize, a: usize, sign: f64| {
            let h = knots[j + 1] - knots[j];
            vec![
                (xi(j + 1, a), -sign * 6.0 / (h * h)),
                (xi(j, a), sign * 6.0 / (h * h)),
                (vi(j, a), sign * 2.0 / h),
                (vi(j + 1, a), sign * 4.0 / h),
            ]
        };
        let jerk = |j: usize, a: usize, sign: f64| {
            let h = knots[j + 1] - knots[j];
            vec![
                (xi(j, a), sign * 12.0 / (h * h * h)),
                (xi(j + 1, a), -sign * 12.0 / (h * h * h)),
                (vi(j, a), sign * 6.0 / (h * h)),
                (vi(j + 1, a), sign * 6.0 / (h * h)),
            ]
        };
        // One row from two pieces' terms, the shared knot's summed.
        let merged = |mut row: Vec<(usize, f64)>, other: Vec<(usize, f64)>| {
            for (i, v) in other {
                match row.iter_mut().find(|e| e.0 == i) {
                    Some(e) => e.1 += v,
                    None => row.push((i, v)),
                }
            }
            row
        };
        let r = self.params.ramp_steps;
        let near = |t: f64, u: f64| (t - u).abs() < MIN_KNOT_GAP / 2.0;
        for a in 0..2 {
            if self.dir[a] == 0.0 {
                continue;
            }
            // Knots inside the ramped intervals: C² at all, C³ at all but
            // the ramps' own ends.
            let mut joins: Vec<usize> = Vec::new();
            if self.ramp_start[a] {
                if !rest_piece[0][a] {
                    b.zero(&accel_start(0, a, 1.0), 0.0);
                }
                joins.extend((1..m).filter(|&j| knots[j] < 1.0 - MIN_KNOT_GAP / 2.0));
            }
            if self.ramp_dock {
                if !rest_piece[m - 1][a] {
                    b.zero(&accel_end(m - 1, a, 1.0), 0.0);
                }
                let last = p as f64 - 1.0 + MIN_KNOT_GAP / 2.0;
                joins.extend((1..m).filter(|&j| knots[j] > last));
            }
            joins.sort_unstable();
            joins.dedup();
            let ramp_end = |t: f64| {
                (self.ramp_start[a] && near(t, r)) || (self.ramp_dock && near(t, p as f64 - r))
            };
            let one_cubic: Vec<usize> = joins
                .iter()
                .copied()
                .filter(|&j| !ramp_end(knots[j]))
                .collect();
            for &j in &one_cubic {
                if !(rest_piece[j - 1][a] || rest_piece[j][a]) {
                    b.zero(&merged(jerk(j - 1, a, 1.0), jerk(j, a, -1.0)), 0.0);
                }
            }
            for j in joins {
                let row = match (rest_piece[j - 1][a], rest_piece[j][a]) {
                    (true, true) => continue,
                    (true, false) => accel_start(j, a, 1.0),
                    (false, true) => accel_end(j - 1, a, 1.0),
                    (false, false) => merged(accel_end(j - 1, a, 1.0), accel_start(j, a, -1.0)),
                };
                b.zero(&row, 0.0);
            }
        }
        // Separation cuts: nᵀp(t) ≥ bound, p(t) in the Hermite basis.
        for c in cuts {
            let j = knots.partition_point(|&x| x <= c.t).clamp(1, m) - 1;
            let (ta, tb) = (knots[j], knots[j + 1]);
            let h = tb - ta;
            let s = ((c.t - ta) / h).clamp(0.0, 1.0);
            let (h00, h10) = (
                2.0 * s.powi(3) - 3.0 * s * s + 1.0,
                s.powi(3) - 2.0 * s * s + s,
            );
            let (h01, h11) = (-2.0 * s.powi(3) + 3.0 * s * s, s.powi(3) - s * s);
            let mut row = Vec::with_capacity(8);
            for a in 0..2 {
                let na = c.n[a];
                row.push((xi(j, a), -na * h00));
                row.push((vi(j, a), -na * h10 * h));
                row.push((xi(j + 1, a), -na * h01));
                row.push((vi(j + 1, a), -na * h11 * h));
            }
            b.nonneg(&row, -c.bound);
        }
        for kb in bounds {
            let j = orig[kb.k];
            b.nonneg(&[(xi(j, kb.axis), 1.0)], kb.bound);
            b.nonneg(&[(xi(j, kb.axis), -1.0)], kb.bound);
        }

        b.rough = rough;
        let x = b.solve(self.vehicle)?;
        // Read the path back; clip the solver's last-digit cone violations of
        // the knot velocities (|error| ~ 1e-9) so the exact check holds.
        let state = |j: usize| {
            let mut pos = [x[xi(j, 0)], x[xi(j, 1)]];
            let mut vel = [x[vi(j, 0)], x[vi(j, 1)]];
            for a in 0..2 {
                let d = self.dir[a];
                if d == 0.0 {
                    pos[a] = 0.0;
                    vel[a] = 0.0;
                } else if d * vel[a] < 0.0 {
                    vel[a] = 0.0;
                }
            }
            if j == 0 {
                pos = self.problem.p0;
                vel = self.v0;
            }
            if j == m && self.params.end == EndCondition::Dock {
                pos = [0.0; 2];
                vel = [0.0; 2];
            }
            (pos, vel)
        };
        let mut pieces = Vec::with_capacity(m);
        for j in 0..m {
            let (p0, v0) = state(j);
            let (p1, v1) = state(j + 1);
            pieces.push(Piece {
                t0: knots[j],
                t1: knots[j + 1],
                p0,
                v0,
                p1,
                v1,
            });
        }
        Ok(self.solution(Spline { pieces }))
    }
}

type Row = (Vec<(usize, f64)>, f64);

/// Collects the conic program ½xᵀPx + qᵀx, Ax + s = b, s ∈ K in triplets.
struct Builder {
    n: usize,
    p_i: Vec<usize>,
    p_j: Vec<usize>,
    p_v: Vec<f64>,
    q: Vec<f64>,
    zero: Vec<Row>,
    nonneg: Vec<Row>,
    soc: Vec<[Row; 3]>,
    /// The program is solved for x − off (see `solve_on`).
    off: Vec<f64>,
    /// Also return the last iterate of a solve that stopped short.
    rough: bool,
}

impl Builder {
    fn new(n: usize) -> Self {
        Builder {
            n,
            p_i: Vec::new(),
            p_j: Vec::new(),
            p_v: Vec::new(),
            q: vec![0.0; n],
            zero: Vec::new(),
            nonneg: Vec::new(),
            soc: Vec::new(),
            off: vec![0.0; n],
            rough: false,
        }
    }

    /// Adds (gᵀx)² to the objective (P += 2ggᵀ, upper triangle).
    fn square(&mut self, g: &[(usize, f64)]) {
        for (a, &(i, gi)) in g.iter().enumerate() {
            for &(j, gj) in &g[a..] {
                self.p_i.push(i.min(j));
                self.p_j.push(i.max(j));
                self.p_v.push(2.0 * gi * gj);
            }
        }
    }

    fn diag(&mut self, i: usize, v: f64) {
        self.p_i.push(i);
        self.p_j.push(i);
        self.p_v.push(v);
    }

    /// Row: b − aᵀx = 0, written as the equality aᵀx = b.
    fn zero(&mut self, a: &[(usize, f64)], b: f64) {
        self.zero.push((a.to_vec(), b));
    }

    /// Row: b − aᵀx ≥ 0.
    fn nonneg(&mut self, a: &[(usize, f64)], b: f64) {
        self.nonneg.push((a.to_vec(), b));
    }

    /// Three rows b − Ax ∈ SOC₃ (first component the norm bound).
    fn soc(&mut self, rows: &[Row; 3]) {
        self.soc.push(rows.clone());
    }

    fn solve(self, vehicle: usize) -> Result<Vec<f64>, SplineError> {
        let r = self.solve_shifted(vehicle, &self.off);
        if matches!(r, Err(SplineError::Solver { .. })) {
            // The shift helps long paths (see `solve_on`) but is not always
            // what the interior-point method likes best (long holds from
            // the start, many cones at their apex): absolute cells again.
            let zero = vec![0.0; self.n];
            if let Ok(x) = self.solve_shifted(vehicle, &zero) {
                return Ok(x);
            }
        }
        r
    }

    fn solve_shifted(&self, vehicle: usize, off: &[f64]) -> Result<Vec<f64>, SplineError> {
        let n = self.n;
        // x = x̃ + off: ½x̃ᵀPx̃ + (q + P·off)ᵀx̃ + const, and b − A·off.
        let mut q = self.q.clone();
        for ((&i, &j), &v) in self.p_i.iter().zip(&self.p_j).zip(&self.p_v) {
            q[i] += v * off[j];
            if i != j {
                q[j] += v * off[i];
            }
        }
        let shift = |r: &Row| {
            (
                r.0.clone(),
                r.1 - r.0.iter().map(|&(j, a)| a * off[j]).sum::<f64>(),
            )
        };
        let zero: Vec<Row> = self.zero.iter().map(shift).collect();
        let nonneg: Vec<Row> = self.nonneg.iter().map(shift).collect();
        let soc: Vec<[Row; 3]> = self
            .soc
            .iter()
            .map(|b| [shift(&b[0]), shift(&b[1]), shift(&b[2])])
            .collect();
        let p = CscMatrix::new_from_triplets(
            n,
            n,
            self.p_i.clone(),
            self.p_j.clone(),
            self.p_v.clone(),
        );
        let mut ai = Vec::new();
        let mut aj = Vec::new();
        let mut av = Vec::new();
        let mut bv = Vec::new();
        let mut row = 0;
        let mut push = |r: &Row| {
            for &(j, v) in &r.0 {
                ai.push(row);
                aj.push(j);
                av.push(v);
            }
            bv.push(r.1);
            row += 1;
        };
        zero.iter().for_each(&mut push);
        nonneg.iter().for_each(&mut push);
        for block in &soc {
            block.iter().for_each(&mut push);
        }
        let mut cones = vec![
            SupportedConeT::ZeroConeT(zero.len()),
            SupportedConeT::NonnegativeConeT(nonneg.len()),
        ];
        cones.extend(std::iter::repeat_n(
            SupportedConeT::SecondOrderConeT(3),
            soc.len(),
        ));
        let a = CscMatrix::new_from_triplets(row, n, ai, aj, av);
        // Tighter than clarabel's defaults (1e-8 gap and feasibility): at
        // τ = 1000 the rest windows are read off the knot states, and 1e-8
        // there left the refinement ~1e-5 above the optimum; 1e-10 reaches
        // ~1e-7. Where the interior-point method cannot get that far (cones
        // at their apex) it stops with AlmostSolved, whose reduced
        // tolerances are set to the defaults' full ones: that status then
        // still certifies the default accuracy and is accepted below.
        let settings = DefaultSettings {
            verbose: false,
            max_iter: 100,
            tol_gap_abs: 1e-10,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-10,
            tol_ktratio: 1e-7,
            reduced_tol_gap_abs: 1e-8,
            reduced_tol_gap_rel: 1e-8,
            reduced_tol_feas: 1e-8,
            reduced_tol_ktratio: 1e-6,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p, &q, &a, &bv, &cones, settings).map_err(|e| {
            SplineError::Solver {
                vehicle,
                status: "SetupError".into(),
                context: e.to_string(),
            }
        })?;
        solver.solve();
        let stopped_short = matches!(
            solver.solution.status,
            SolverStatus::InsufficientProgress
                | SolverStatus::NumericalError
                | SolverStatus::MaxIterations
        );
        match solver.solution.status {
            _ if self.rough && stopped_short => Ok(solver
                .solution
                .x
                .iter()
                .zip(off)
                .map(|(x, o)| x + o)
                .collect()),
            SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver
                .solution
                .x
                .iter()
                .zip(off)
                .map(|(x, o)| x + o)
                .collect()),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Err(SplineError::Infeasible {
                    vehicle,
                    reason: format!(
                        "no monotone path meets the knot discs, the end condition and the \
                         separation constraints (clarabel: {:?})",
                        solver.solution.status
                    ),
                })
            }
            other => Err(SplineError::Solver {
                vehicle,
                status: format!("{other:?}"),
                context: format!("{n} variables, {row} constraint rows"),
            }),
        }
    }
}
