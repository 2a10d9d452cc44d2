//! The unconstrained smoothing spline of the same data (no monotonicity, no
//! knot discs): one banded linear solve per axis. It is the floor the
//! benchmarks compare the exact monotone solve against, and a sanity check:
//! when no constraint is active the two coincide.
#![allow(clippy::needless_range_loop)] // banded index arithmetic reads best as loops

use super::{EndCondition, Params, Piece, Problem, Spline};

pub(super) const BAND: usize = 3;

/// Symmetric banded matrix (lower band) with Cholesky solve.
pub(super) struct Banded {
    n: usize,
    // a[i][d] = H[i][i - d], d = 0..=BAND
    a: Vec<[f64; BAND + 1]>,
}

impl Banded {
    pub(super) fn new(n: usize) -> Self {
        Banded {
            n,
            a: vec![[0.0; BAND + 1]; n],
        }
    }

    pub(super) fn add(&mut self, i: usize, j: usize, v: f64) {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(r - c <= BAND);
        self.a[r][r - c] += v;
    }

    /// Solves H z = b in place (Cholesky on the band); None if not positive.
    /// Row i of the factor is worked on in a local copy, with the rows it
    /// reads already final; the operations (and their order) are those of
    /// the textbook loop, so the result is the same to the bit.
    pub(super) fn solve(mut self, mut b: Vec<f64>) -> Option<Vec<f64>> {
        let n = self.n;
        let a = &mut self.a;
        for i in 0..n {
            let mut row = a[i];
            let first = i.saturating_sub(BAND);
            for d in (1..=BAND.min(i)).rev() {
                let j = i - d;
                let rj = &a[j];
                let mut s = row[d];
                // Columns first..j of rows i and j.
                for k in first..j {
                    s -= row[i - k] * rj[j - k];
                }
                row[d] = s / rj[0];
            }
            let mut s = row[0];
            for k in first..i {
                s -= row[i - k] * row[i - k];
            }
            if s <= 0.0 {
                return None;
            }
            row[0] = s.sqrt();
            a[i] = row;
        }
        for i in 0..n {
            let mut s = b[i];
            for k in i.saturating_sub(BAND)..i {
                s -= a[i][i - k] * b[k];
            }
            b[i] = s / a[i][0];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in (i + 1)..n.min(i + BAND + 1) {
                s -= a[k][k - i] * b[k];
            }
            b[i] = s / a[i][0];
        }
        Some(b)
    }
}

/// The unconstrained optimum on the integer knots (initial state and, for
/// `dock`, the end state fixed). `None` if the data are degenerate.
pub fn solve_unconstrained(problem: &Problem, params: &Params) -> Option<Spline> {
    let w = &problem.waypoints;
    let p = w.len().checked_sub(1).filter(|&p| p >= 1)?;
    let last_free = params.end == EndCondition::Free;
    let free_knots = if last_free { p } else { p - 1 };
    let n = 2 * free_knots;
    let mut states = vec![[[0.0f64; 2]; 2]; p + 1]; // [k][x|v][axis]
    for a in 0..2 {
        // Value of (x_k, v_k): variable index or fixed value.
        let var = |k: usize, which: usize| -> Option<usize> {
            (k >= 1 && k <= free_knots).then(|| 2 * (k - 1) + which)
        };
        let fixed = |k: usize, which: usize| -> f64 {
            if k == 0 {
                if which == 0 {
                    problem.p0[a]
                } else {
                    problem.v0[a]
                }
            } else {
                0.0
            }
        };
        let mut h = Banded::new(n);
        let mut g = vec![0.0; n];
        let mut square = |terms: &[((usize, usize), f64)], c: f64| {
            let mut c0 = c;
            let mut free: Vec<(usize, f64)> = Vec::with_capacity(4);
            for &((k, which), coef) in terms {
                match var(k, which) {
                    Some(i) => free.push((i, coef)),
                    None => c0 += coef * fixed(k, which),
                }
            }
            for (x, &(i, ci)) in free.iter().enumerate() {
                g[i] += 2.0 * c0 * ci;
                for &(j, cj) in &free[x..] {
                    h.add(i, j, 2.0 * ci * cj);
                }
            }
        };
        for k in 0..p {
            let s = 12f64.sqrt();
            square(
                &[
                    ((k + 1, 0), s),
                    ((k, 0), -s),
                    ((k, 1), -s / 2.0),
                    ((k + 1, 1), -s / 2.0),
                ],
                0.0,
            );
            square(&[((k + 1, 1), 1.0), ((k, 1), -1.0)], 0.0);
        }
        let tau_sqrt = params.tau.sqrt();
        for (k, wk) in w.iter().enumerate() {
            square(&[((k, 0), tau_sqrt)], -tau_sqrt * wk[a]);
        }
        let z = h.solve(g.iter().map(|x| -x).collect())?;
        for k in 0..=p {
            for which in 0..2 {
                states[k][which][a] = match var(k, which) {
                    Some(i) => z[i],
                    None => fixed(k, which),
                };
            }
        }
    }
    let pieces = (0..p)
        .map(|k| Piece {
            t0: k as f64,
            t1: k as f64 + 1.0,
            p0: states[k][0],
            v0: states[k][1],
            p1: states[k + 1][0],
            v1: states[k + 1][1],
        })
        .collect();
    Some(Spline { pieces })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::spline::solve;

    fn objective(s: &Spline, w: &[[f64; 2]], tau: f64) -> f64 {
        s.energy()
            + (0..w.len())
                .map(|k| {
                    let p = s.position(k as f64);
                    tau * ((p[0] - w[k][0]).powi(2) + (p[1] - w[k][1]).powi(2))
                })
                .sum::<f64>()
    }

    #[test]
    fn banded_cholesky_solves_random_banded_systems() {
        // Against Gaussian elimination on the dense matrix (an independent
        // method), on random diagonally dominant band matrices; and a
        // matrix that is not positive definite is refused.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in [1usize, 2, 3, 4, 5, 9, 40] {
            let mut dense = vec![vec![0.0f64; n]; n];
            let mut h = Banded::new(n);
            for i in 0..n {
                for j in i.saturating_sub(BAND)..=i {
                    let v = if i == j {
                        8.0 + rng.random_range(0.0..1.0)
                    } else {
                        rng.random_range(-1.0..1.0)
                    };
                    dense[i][j] = v;
                    dense[j][i] = v;
                    h.add(i, j, v);
                }
            }
            let b: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let z = h.solve(b.clone()).unwrap();
            // Dense elimination with partial pivoting.
            let mut m: Vec<Vec<f64>> = (0..n)
                .map(|i| dense[i].iter().copied().chain([b[i]]).collect())
                .collect();
            for c in 0..n {
                let piv = (c..n)
                    .max_by(|&x, &y| m[x][c].abs().total_cmp(&m[y][c].abs()))
                    .unwrap();
                m.swap(c, piv);
                for r in c + 1..n {
                    let f = m[r][c] / m[c][c];
                    for k in c..=n {
                        m[r][k] -= f * m[c][k];
                    }
                }
            }
            let mut x = vec![0.0; n];
            for r in (0..n).rev() {
                let s: f64 = (r + 1..n).map(|k| m[r][k] * x[k]).sum();
                x[r] = (m[r][n] - s) / m[r][r];
            }
            for i in 0..n {
                assert!(
                    (z[i] - x[i]).abs() < 1e-12,
                    "n {n}, {i}: {} vs {}",
                    z[i],
                    x[i]
                );
            }
        }
        let mut indefinite = Banded::new(2);
        indefinite.add(0, 0, 1.0);
        indefinite.add(1, 0, 2.0);
        indefinite.add(1, 1, 1.0);
        assert!(indefinite.solve(vec![1.0, 1.0]).is_none());
    }

    #[test]
    fn is_a_lower_bound_and_tight_when_nothing_is_active() {
        // Evenly spaced straight approach, free end: the smooth optimum is
        // monotone and in every disc, so both agree (to the interior-point
        // tolerance at the active end bound).
        let straight = Problem {
            waypoints: (0..=6).map(|k| [f64::from(k) - 6.0, 0.0]).collect(),
            p0: [-6.0, 0.0],
            v0: [1.0, 0.0],
        };
        let bent = Problem {
            waypoints: vec![
                [-3.0, -2.0],
                [-2.0, -2.0],
                [-2.0, -1.0],
                [-1.0, -1.0],
                [-1.0, 0.0],
                [0.0, 0.0],
            ],
            p0: [-3.0, -2.0],
            v0: [0.0, 0.0],
        };
        for (problem, end) in [(straight, EndCondition::Free), (bent, EndCondition::Dock)] {
            let params = Params {
                tau: 100.0,
                epsilon: 0.1,
                end,
                ramp_steps: 0.0,
            };
            let free = solve_unconstrained(&problem, &params).unwrap();
            let exact = solve(0, &problem, &params).unwrap();
            let lower = objective(&free, &problem.waypoints, params.tau);
            assert!(
                lower <= exact.objective + 1e-9,
                "{lower} > {}",
                exact.objective
            );
            if end == EndCondition::Free {
                for k in 0..=6 {
                    let (a, b) = (free.position(k as f64), exact.spline.position(k as f64));
                    assert!((a[0] - b[0]).abs() < 1e-3, "knot {k}: {a:?} vs {b:?}");
                }
            }
        }
    }
}
