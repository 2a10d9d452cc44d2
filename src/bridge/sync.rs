//! The synchronized start, pure parts: a pre-agreed absolute start time T
//! (a whole UTC second) that every mission waits for in its first item
//! (MAV_CMD_NAV_DELAY, absolute form), mapped to each vehicle's own
//! time_boot_ms through its SYSTEM_TIME, and the margin that lets
//! MISSION_START (with its retries, and an abort after it) reach every
//! vehicle before T.
//!
//! Why absolute: MISSION_START's COMMAND_ACK round trip only bounds when a
//! vehicle started; when the first MISSION_START arrives but its ACK is
//! lost, the re-sent one is a no-op on a running mission and an estimate
//! from the round trip is late by a retry period. With T agreed in the
//! mission, a re-sent MISSION_START is harmless (the vehicle just waits in
//! NAV_DELAY) and plan time 0 is T on every vehicle, whatever the link did.
//!
//! Pure: depends on nothing but [`crate::link::settings`]; no clock, no I/O.

use crate::link::settings::CommandSettings;

/// One SYSTEM_TIME: the vehicle's UTC and its boot clock at the same instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UtcFix {
    /// UTC, µs since the Unix epoch (0 = the vehicle has no UTC yet).
    pub unix_us: u64,
    pub boot_ms: u32,
}

impl UtcFix {
    /// The vehicle's time_boot_ms at UTC `utc_ms` (ms since the Unix epoch).
    /// Both clocks run at the vehicle's rate (a SITL at a speed-up runs
    /// both faster), so one offset maps them.
    pub fn boot_ms_at(&self, utc_ms: f64) -> f64 {
        f64::from(self.boot_ms) + (utc_ms - self.unix_us as f64 / 1000.0)
    }

    /// The vehicle's UTC (ms since the Unix epoch) at time_boot_ms `boot_ms`.
    pub fn utc_ms_at(&self, boot_ms: f64) -> f64 {
        self.unix_us as f64 / 1000.0 + (boot_ms - f64::from(self.boot_ms))
    }
}

/// Wall-clock seconds one command may take with all its re-sends: the
/// command timeouts are the ground station's, on the wall clock.
pub fn command_budget_s(c: &CommandSettings) -> f64 {
    f64::from(c.retries + 1) * c.ack_timeout_s
}

/// Wall-clock seconds the start needs before T: MISSION_START to every
/// vehicle with all its re-sends, then, if one never got through, an abort
/// (hold everyone) with all its re-sends, plus `slack_s` for scheduling.
pub fn start_window_s(c: &CommandSettings, slack_s: f64) -> f64 {
    2.0 * command_budget_s(c) + slack_s
}

/// The start T (UTC ms since the Unix epoch, a whole second, as NAV_DELAY
/// takes it): at least `wall_s` of wall clock ahead of `now_utc_ms` (the
/// latest vehicle UTC now), on a vehicle clock that runs `rate_ms_per_s`
/// vehicle milliseconds per wall second (1000 in real time, 10 000 for a
/// SITL at 10x: the margin in vehicle time grows with the speed-up).
pub fn choose_start_utc_ms(now_utc_ms: f64, rate_ms_per_s: f64, wall_s: f64) -> u64 {
    let earliest = now_utc_ms + rate_ms_per_s.max(0.0) * wall_s.max(0.0);
    ((earliest / 1000.0).ceil() * 1000.0) as u64
}

/// Wall-clock seconds left until UTC `t_utc_ms` on a vehicle whose boot
/// clock reads `boot_now_ms` now and runs at `rate_ms_per_s`.
pub fn wall_s_until(fix: &UtcFix, t_utc_ms: u64, boot_now_ms: f64, rate_ms_per_s: f64) -> f64 {
    (fix.boot_ms_at(t_utc_ms as f64) - boot_now_ms) / rate_ms_per_s.max(1e-9)
}

/// UTC hour, minute and second of day of `utc_ms` (ms since the Unix
/// epoch), the NAV_DELAY fields.
pub fn utc_time_of_day(utc_ms: u64) -> [u8; 3] {
    let s = utc_ms / 1000 % 86_400;
    [(s / 3600) as u8, (s / 60 % 60) as u8, (s % 60) as u8]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_maps_to_boot_time_and_back_by_one_offset() {
        let fix = UtcFix {
            unix_us: 1_797_309_015_250_400,
            boot_ms: 12_000,
        };
        // 4.7496 s after the fix in UTC is 4.7496 s after it in boot time
        // (to f64 precision at 1.8e12 ms).
        let t = 1_797_309_020_000.0;
        assert!((fix.boot_ms_at(t) - 16_749.6).abs() < 1e-3);
        assert!((fix.utc_ms_at(fix.boot_ms_at(t)) - t).abs() < 1e-3);
        assert!((fix.utc_ms_at(12_000.0) - 1_797_309_015_250.4).abs() < 1e-3);
    }

    #[test]
    fn the_start_is_a_whole_second_beyond_the_margin_in_vehicle_time() {
        let c = CommandSettings {
            ack_timeout_s: 0.5,
            in_progress_timeout_s: 5.0,
            retries: 3,
        };
        assert_eq!(command_budget_s(&c), 2.0);
        assert_eq!(start_window_s(&c, 0.5), 4.5);
        let now = 1_797_309_015_250.0;
        // Real time: 4.5 s ahead, rounded up to the next whole second.
        assert_eq!(choose_start_utc_ms(now, 1000.0, 4.5), 1_797_309_020_000);
        // A SITL at 10x: the same wall margin is 45 s of vehicle time.
        assert_eq!(choose_start_utc_ms(now, 10_000.0, 4.5), 1_797_309_061_000);
        // Already on a whole second: not pushed further.
        assert_eq!(choose_start_utc_ms(1_000_000.0, 1000.0, 2.0), 1_002_000);
        let fix = UtcFix {
            unix_us: 1_797_309_015_250_000,
            boot_ms: 5_000,
        };
        let t = choose_start_utc_ms(now, 10_000.0, 4.5);
        // The vehicle clock reads 5 000 ms now: T is 45.75 s of its time
        // away, 4.575 s of wall clock at 10x.
        assert!((wall_s_until(&fix, t, 5_000.0, 10_000.0) - 4.575).abs() < 1e-9);
    }

    #[test]
    fn time_of_day_fields() {
        // 2026-12-15 04:30:15.250 UTC.
        assert_eq!(utc_time_of_day(1_797_309_015_250), [4, 30, 15]);
        assert_eq!(utc_time_of_day(86_399_999), [23, 59, 59]);
        assert_eq!(utc_time_of_day(86_400_000), [0, 0, 0]);
    }
}
