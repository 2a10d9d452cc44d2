//! Real polynomials in the power basis (coefficients lowest degree first) and
//! their real roots and minima on an interval.
//!
//! Roots are isolated by recursion on the derivative: the roots of p' split
//! [a, b] into intervals on which p is monotone, so each holds at most one
//! root, found by bisection to machine precision. No sampling is involved, so
//! a minimum found here is the minimum of the polynomial (up to rounding),
//! which is what the separation certificate needs. Pure; depends on nothing.

/// p(t) by Horner's rule.
pub fn eval(c: &[f64], t: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ci| acc * t + ci)
}

/// Coefficients of p'.
pub fn derivative(c: &[f64]) -> Vec<f64> {
    c.iter()
        .enumerate()
        .skip(1)
        .map(|(i, &ci)| i as f64 * ci)
        .collect()
}

/// Product of two polynomials.
pub fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, &ai) in a.iter().enumerate() {
        for (j, &bj) in b.iter().enumerate() {
            out[i + j] += ai * bj;
        }
    }
    out
}

/// Sum of two polynomials.
pub fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len().max(b.len())];
    for (i, &ai) in a.iter().enumerate() {
        out[i] += ai;
    }
    for (i, &bi) in b.iter().enumerate() {
        out[i] += bi;
    }
    out
}

fn trimmed(c: &[f64]) -> &[f64] {
    let mut n = c.len();
    while n > 0 && c[n - 1] == 0.0 {
        n -= 1;
    }
    &c[..n]
}

/// Polynomials up to this many coefficients (degree 7; the planner's are
/// at most 7: squared distances of cubics) are handled on the stack.
const SMALL: usize = 8;

/// All real roots of p in [a, b], ascending. A polynomial that vanishes
/// identically has no isolated roots and yields none.
pub fn roots_in(c: &[f64], a: f64, b: f64) -> Vec<f64> {
    let c = trimmed(c);
    if c.len() <= SMALL {
        let mut out = [0.0; SMALL];
        let n = small_roots(c, a, b, &mut out);
        out[..n].to_vec()
    } else {
        general_roots(c, a, b)
    }
}

/// `roots_in` without allocating, for at most `SMALL` coefficients: the
/// same steps and the same arithmetic, so the same roots to the bit.
fn small_roots(c: &[f64], a: f64, b: f64, out: &mut [f64; SMALL]) -> usize {
    let c = trimmed(c);
    debug_assert!(c.len() <= SMALL);
    if c.len() <= 1 || a > b {
        return 0;
    }
    if c.len() == 2 {
        let r = -c[0] / c[1];
        if (a..=b).contains(&r) {
            out[0] = r;
            return 1;
        }
        return 0;
    }
    let mut d = [0.0; SMALL];
    for (i, &ci) in c.iter().enumerate().skip(1) {
        d[i - 1] = i as f64 * ci;
    }
    let mut crit = [0.0; SMALL];
    let nc = small_roots(&d[..c.len() - 1], a, b, &mut crit);
    let mut n = 0;
    let mut lo = a;
    for &hi in crit[..nc].iter().chain([&b]) {
        if let Some(r) = monotone_root(c, lo, hi)
            && (n == 0 || r > out[n - 1])
        {
            out[n] = r;
            n += 1;
        }
        lo = hi;
    }
    n
}

/// The root of p on [lo, hi], where p is monotone, if it has one.
fn monotone_root(c: &[f64], lo: f64, hi: f64) -> Option<f64> {
    let (flo, fhi) = (eval(c, lo), eval(c, hi));
    if flo == 0.0 {
        Some(lo)
    } else if fhi == 0.0 {
        Some(hi)
    } else if (flo < 0.0) != (fhi < 0.0) {
        Some(bisect(c, lo, hi, flo))
    } else {
        None
    }
}

/// `roots_in` for any degree (recursion on the derivative, on the heap).
fn general_roots(c: &[f64], a: f64, b: f64) -> Vec<f64> {
    let c = trimmed(c);
    if c.len() <= 1 || a > b {
        return Vec::new();
    }
    if c.len() == 2 {
        let r = -c[0] / c[1];
        return if (a..=b).contains(&r) {
            vec![r]
        } else {
            Vec::new()
        };
    }
    let crit = general_roots(&derivative(c), a, b);
    let mut bounds = Vec::with_capacity(crit.len() + 2);
    bounds.push(a);
    bounds.extend(crit);
    bounds.push(b);
    let mut roots: Vec<f64> = Vec::new();
    for w in bounds.windows(2) {
        if let Some(r) = monotone_root(c, w[0], w[1])
            && roots.last().is_none_or(|&last| r > last)
        {
            roots.push(r);
        }
    }
    roots
}

fn bisect(c: &[f64], mut lo: f64, mut hi: f64, flo: f64) -> f64 {
    let neg_lo = flo < 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        let fm = eval(c, mid);
        if fm == 0.0 {
            return mid;
        }
        if (fm < 0.0) == neg_lo {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The minimum of p on [a, b] and where it is attained: the least of the
/// values at the ends and at the real critical points inside.
pub fn min_on(c: &[f64], a: f64, b: f64) -> (f64, f64) {
    let mut best = (a, eval(c, a));
    let fb = eval(c, b);
    if fb < best.1 {
        best = (b, fb);
    }
    let mut visit = |t: f64| {
        let f = eval(c, t);
        if f < best.1 {
            best = (t, f);
        }
    };
    if c.len() <= SMALL + 1 {
        let mut d = [0.0; SMALL];
        for (i, &ci) in c.iter().enumerate().skip(1) {
            d[i - 1] = i as f64 * ci;
        }
        let mut crit = [0.0; SMALL];
        let n = small_roots(&d[..c.len().saturating_sub(1)], a, b, &mut crit);
        crit[..n].iter().for_each(|&t| visit(t));
    } else {
        roots_in(&derivative(c), a, b).into_iter().for_each(visit);
    }
    best
}

/// The maximum of p on [a, b] and where it is attained.
pub fn max_on(c: &[f64], a: f64, b: f64) -> (f64, f64) {
    let (t, v) = if c.len() <= SMALL + 1 {
        let mut neg = [0.0; SMALL + 1];
        for (n, x) in neg.iter_mut().zip(c) {
            *n = -x;
        }
        min_on(&neg[..c.len()], a, b)
    } else {
        let neg: Vec<f64> = c.iter().map(|x| -x).collect();
        min_on(&neg, a, b)
    };
    (t, -v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_of_a_product_are_found() {
        // (t - 0.1)(t - 0.5)(t - 0.9)(t + 2)
        let p = mul(
            &mul(&[-0.1, 1.0], &[-0.5, 1.0]),
            &mul(&[-0.9, 1.0], &[2.0, 1.0]),
        );
        let r = roots_in(&p, 0.0, 1.0);
        assert_eq!(r.len(), 3);
        for (got, want) in r.iter().zip([0.1, 0.5, 0.9]) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
    }

    #[test]
    fn double_root_minimum_is_found() {
        // (t - 0.3)^2 (t - 0.7)^2 + 1e-6 has two minima of value 1e-6.
        let q = mul(&[-0.3, 1.0], &[-0.7, 1.0]);
        let p = add(&mul(&q, &q), &[1e-6]);
        let (t, v) = min_on(&p, 0.0, 1.0);
        assert!((v - 1e-6).abs() < 1e-15);
        assert!((t - 0.3).abs() < 1e-6 || (t - 0.7).abs() < 1e-6);
    }

    /// The stack path returns the heap path's roots to the bit, on random
    /// polynomials of every degree it takes (with clustered and double
    /// roots, and leading zeros).
    #[test]
    fn stack_roots_equal_the_general_recursion() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut found = 0;
        for k in 0..20_000 {
            let deg = k % SMALL;
            let mut c: Vec<f64> = if k % 3 == 0 {
                // A product of linear factors with roots in [-0.2, 1.2].
                (0..deg).fold(vec![1.0], |p, _| {
                    mul(&p, &[-rng.random_range(-0.2..1.2), 1.0])
                })
            } else {
                (0..=deg).map(|_| rng.random_range(-2.0..2.0)).collect()
            };
            if k % 7 == 0 {
                c.push(0.0);
            }
            let want = general_roots(&c, 0.0, 1.0);
            let got = roots_in(&c, 0.0, 1.0);
            assert_eq!(
                got.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
                "{c:?}"
            );
            found += got.len();
        }
        assert!(found > 10_000, "{found}");
    }

    #[test]
    fn max_of_a_parabola() {
        let (t, v) = max_on(&[0.0, 1.0, -1.0], 0.0, 1.0);
        assert!((t - 0.5).abs() < 1e-12 && (v - 0.25).abs() < 1e-15);
    }
}
