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

/// All real roots of p in [a, b], ascending. A polynomial that vanishes
/// identically has no isolated roots and yields none.
pub fn roots_in(c: &[f64], a: f64, b: f64) -> Vec<f64> {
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
    let crit = roots_in(&derivative(c), a, b);
    let mut bounds = Vec::with_capacity(crit.len() + 2);
    bounds.push(a);
    bounds.extend(crit);
    bounds.push(b);
    let mut roots: Vec<f64> = Vec::new();
    for w in bounds.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let (flo, fhi) = (eval(c, lo), eval(c, hi));
        let root = if flo == 0.0 {
            Some(lo)
        } else if fhi == 0.0 {
            Some(hi)
        } else if (flo < 0.0) != (fhi < 0.0) {
            Some(bisect(c, lo, hi, flo))
        } else {
            None
        };
        if let Some(r) = root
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
    for t in roots_in(&derivative(c), a, b) {
        let f = eval(c, t);
        if f < best.1 {
            best = (t, f);
        }
    }
    best
}

/// The maximum of p on [a, b] and where it is attained.
pub fn max_on(c: &[f64], a: f64, b: f64) -> (f64, f64) {
    let neg: Vec<f64> = c.iter().map(|x| -x).collect();
    let (t, v) = min_on(&neg, a, b);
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

    #[test]
    fn max_of_a_parabola() {
        let (t, v) = max_on(&[0.0, 1.0, -1.0], 0.0, 1.0);
        assert!((t - 0.5).abs() < 1e-12 && (v - 0.25).abs() < 1e-15);
    }
}
