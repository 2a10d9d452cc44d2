//! Seconds from outside (config, command line, logs, the network) turned
//! into `Duration`s and deadlines without a panic for any `f64`.
//!
//! `Duration::from_secs_f64` panics on a negative, NaN or huge value, and
//! `Instant + Duration` panics on overflow; neither is ever called on a
//! value from outside. Two kinds of helper:
//! - [`checked_secs`]: validation, for a value the user gave (an error
//!   names the field and the accepted range);
//! - [`secs`], [`after`], [`deadline_after`]: saturating, for values that
//!   were validated already or come from arithmetic on them (NaN and
//!   negatives are 0, anything above [`MAX_SECS`] is [`MAX_SECS`]).
//!
//! Depends on nothing but std and tokio's `Instant`.

use std::time::Duration;

/// The longest duration any input may ask for: 10⁹ s (about 31.7 years),
/// far beyond any flight and far inside what an `Instant` can add.
pub const MAX_SECS: f64 = 1.0e9;

/// A duration the user gave that is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what} must be a number of seconds in {range}, got {}", crate::num::show(*value))]
pub struct DurationError {
    pub what: String,
    pub value: f64,
    pub range: String,
}

impl crate::exit::Coded for DurationError {
    fn exit_code(&self) -> u8 {
        crate::exit::BAD_INPUT
    }
}

/// `s` seconds, saturating: NaN and negatives are zero, anything above
/// [`MAX_SECS`] (including +∞) is [`MAX_SECS`]. Never panics.
pub fn secs(s: f64) -> Duration {
    if s.is_nan() || s <= 0.0 {
        return Duration::ZERO;
    }
    Duration::from_secs_f64(s.min(MAX_SECS))
}

/// `s` seconds if finite and in `(0, MAX_SECS]` (`[0, MAX_SECS]` with
/// `allow_zero`); else an error naming `what`.
pub fn checked_secs(what: &str, s: f64, allow_zero: bool) -> Result<Duration, DurationError> {
    let ok = s.is_finite() && s <= MAX_SECS && (s > 0.0 || (allow_zero && s == 0.0));
    if ok {
        Ok(secs(s))
    } else {
        Err(DurationError {
            what: what.to_string(),
            value: s,
            range: if allow_zero {
                format!("[0, {MAX_SECS:e}]")
            } else {
                format!("(0, {MAX_SECS:e}]")
            },
        })
    }
}

/// `now + d`, or the latest instant `now + MAX_SECS` can be when the sum
/// overflows (never a panic).
pub fn after(now: tokio::time::Instant, d: Duration) -> tokio::time::Instant {
    let d = d.min(secs(MAX_SECS));
    now.checked_add(d)
        .or_else(|| now.checked_add(Duration::from_secs(86_400)))
        .unwrap_or(now)
}

/// Now plus `s` seconds, saturating as [`secs`] and [`after`].
pub fn deadline_after(s: f64) -> tokio::time::Instant {
    after(tokio::time::Instant::now(), secs(s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn edge_values_saturate() {
        assert_eq!(secs(f64::NAN), Duration::ZERO);
        assert_eq!(secs(-1.0), Duration::ZERO);
        assert_eq!(secs(f64::NEG_INFINITY), Duration::ZERO);
        assert_eq!(secs(f64::INFINITY), Duration::from_secs(1_000_000_000));
        assert_eq!(secs(1e300), Duration::from_secs(1_000_000_000));
        assert_eq!(secs(1.5), Duration::from_millis(1500));
    }

    #[test]
    fn checked_names_the_field_and_range() {
        let e = checked_secs("telemetry --duration", 1e19, false).unwrap_err();
        assert_eq!(
            e.to_string(),
            "telemetry --duration must be a number of seconds in (0, 1e9], got 1e19"
        );
        assert!(checked_secs("x", 0.0, false).is_err());
        assert_eq!(checked_secs("x", 0.0, true).unwrap(), Duration::ZERO);
        assert!(checked_secs("x", f64::NAN, true).is_err());
        assert!(checked_secs("x", -1.0, true).is_err());
        assert_eq!(
            checked_secs("x", 2.0, false).unwrap(),
            Duration::from_secs(2)
        );
    }

    #[test]
    fn a_huge_deadline_is_far_but_not_a_panic() {
        let now = tokio::time::Instant::now();
        let d = after(now, Duration::MAX);
        assert!(d >= now + Duration::from_secs(86_400));
        assert!(deadline_after(1e300) > now);
    }

    proptest! {
        /// No f64 panics any helper, and every result is within bounds.
        #[test]
        fn no_f64_panics(bits in any::<u64>(), x in any::<f64>()) {
            for s in [f64::from_bits(bits), x] {
                let d = secs(s);
                prop_assert!(d <= Duration::from_secs(1_000_000_000));
                if let Ok(c) = checked_secs("x", s, true) {
                    prop_assert_eq!(c, d);
                    prop_assert!(s.is_finite() && s >= 0.0);
                }
                let now = tokio::time::Instant::now();
                prop_assert!(after(now, d) >= now);
                let _ = deadline_after(s);
            }
        }
    }
}
