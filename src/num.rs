//! Numbers from outside printed back readable: `1e300`, not 301 digits.
//!
//! Depends on nothing.

/// `v` as Rust prints it when that is short, else in scientific notation
/// (magnitudes from 10¹⁵ up, or below 10⁻⁶).
pub fn show(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-6..1e15).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::show;

    #[test]
    fn huge_and_tiny_numbers_are_short() {
        assert_eq!(show(1e300), "1e300");
        assert_eq!(show(-1e-300), "-1e-300");
        assert_eq!(show(2.5), "2.5");
        assert_eq!(show(0.0), "0");
        assert_eq!(show(f64::NAN), "NaN");
        assert_eq!(show(f64::NEG_INFINITY), "-inf");
        assert_eq!(show(1e19), "1e19");
    }
}
