//! Level 1's capability check: does a plan ask a vehicle for more speed or
//! acceleration than it can fly? The splines are dimensionless (cells,
//! steps), so a plan's demand in m/s and m/s² scales with the grid:
//! speed × cell_m / step_s, acceleration × cell_m / step_s². A vehicle that
//! cannot follow its spline lags behind it from every start from rest, and
//! the lag, not the planner's ε, then decides whether it keeps its cells.
//!
//! A pure check of any plan, however it was made, beside P1: `plan`,
//! `replay` and `run` call it on the same splines before anything is
//! written or uploaded. Depends on [`super::spline`] only.

use super::spline::Spline;

/// What the vehicles can fly: horizontal ground speed and acceleration.
/// The defaults are a modest multirotor (ArduCopter-class, and
/// `mavdock-sitl`'s default vehicle).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest horizontal ground speed, m/s (> 0, default 15).
    pub max_speed_mps: f64,
    /// Largest horizontal acceleration, m/s² (> 0, default 4).
    pub max_accel_mps2: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_speed_mps: 15.0,
            max_accel_mps2: 4.0,
        }
    }
}

/// What one vehicle's spline asks: its exact largest speed and
/// acceleration, and when (seconds of plan time).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Demand {
    pub sysid: u32,
    pub speed_mps: f64,
    pub speed_at_s: f64,
    pub accel_mps2: f64,
    pub accel_at_s: f64,
}

impl Demand {
    /// The demand of `spline` on a grid of `cell_m` metres and `step_s`
    /// seconds.
    pub fn of(sysid: u32, spline: &Spline, cell_m: f64, step_s: f64) -> Demand {
        let (ts, v) = spline.max_speed();
        let (ta, a) = spline.max_accel();
        Demand {
            sysid,
            speed_mps: v * cell_m / step_s,
            speed_at_s: ts * step_s,
            accel_mps2: a * cell_m / (step_s * step_s),
            accel_at_s: ta * step_s,
        }
    }

    /// The larger of speed / limit and acceleration / limit (1 = at a limit).
    pub fn fraction(&self, limits: &Limits) -> f64 {
        (self.speed_mps / limits.max_speed_mps).max(self.accel_mps2 / limits.max_accel_mps2)
    }
}

/// One demand above one limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Excess {
    Speed {
        sysid: u32,
        demand_mps: f64,
        at_s: f64,
        limit_mps: f64,
    },
    Accel {
        sysid: u32,
        demand_mps2: f64,
        at_s: f64,
        limit_mps2: f64,
    },
}

impl std::fmt::Display for Excess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Excess::Speed {
                sysid,
                demand_mps,
                at_s,
                limit_mps,
            } => write!(
                f,
                "vehicle {sysid} needs {demand_mps:.2} m/s at t = {at_s:.2} s, above limits.max_speed_mps = {limit_mps}"
            ),
            Excess::Accel {
                sysid,
                demand_mps2,
                at_s,
                limit_mps2,
            } => write!(
                f,
                "vehicle {sysid} needs {demand_mps2:.2} m/s² at t = {at_s:.2} s, above limits.max_accel_mps2 = {limit_mps2}"
            ),
        }
    }
}

/// The plan asks more than the vehicles can fly: every excess, by vehicle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the plan asks more than the vehicles can fly: {} (a longer grid.step_s asks less)",
    .excesses.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; ")
)]
pub struct CapabilityError {
    pub excesses: Vec<Excess>,
}

/// Every demand against `limits`; all excesses, in the order of `demands`.
pub fn check(demands: &[Demand], limits: &Limits) -> Result<(), CapabilityError> {
    let mut excesses = Vec::new();
    for d in demands {
        if d.speed_mps > limits.max_speed_mps {
            excesses.push(Excess::Speed {
                sysid: d.sysid,
                demand_mps: d.speed_mps,
                at_s: d.speed_at_s,
                limit_mps: limits.max_speed_mps,
            });
        }
        if d.accel_mps2 > limits.max_accel_mps2 {
            excesses.push(Excess::Accel {
                sysid: d.sysid,
                demand_mps2: d.accel_mps2,
                at_s: d.accel_at_s,
                limit_mps2: limits.max_accel_mps2,
            });
        }
    }
    if excesses.is_empty() {
        Ok(())
    } else {
        Err(CapabilityError { excesses })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::spline::Piece;

    /// One cell east to west, rest to rest in one step: the cubic
    /// 3s² − 2s³, speed 1.5 cells/step at s = 1/2, acceleration 6 at the ends.
    fn one_cell() -> Spline {
        Spline {
            pieces: vec![Piece {
                t0: 0.0,
                t1: 1.0,
                p0: [1.0, 0.0],
                v0: [0.0, 0.0],
                p1: [0.0, 0.0],
                v1: [0.0, 0.0],
            }],
        }
    }

    #[test]
    fn demand_scales_with_the_grid() {
        // 10 m cells: 2 s steps ask 7.5 m/s and 15 m/s²; 4 s steps half the
        // speed and a quarter of the acceleration.
        let d2 = Demand::of(1, &one_cell(), 10.0, 2.0);
        assert!((d2.speed_mps - 7.5).abs() < 1e-9, "{d2:?}");
        assert!((d2.speed_at_s - 1.0).abs() < 1e-6, "{d2:?}");
        assert!((d2.accel_mps2 - 15.0).abs() < 1e-9, "{d2:?}");
        let d4 = Demand::of(1, &one_cell(), 10.0, 4.0);
        assert!((d4.speed_mps - 3.75).abs() < 1e-9);
        assert!((d4.accel_mps2 - 3.75).abs() < 1e-9);
        assert!((d4.fraction(&Limits::default()) - 3.75 / 4.0).abs() < 1e-12);
    }

    #[test]
    fn excesses_name_vehicle_demand_and_limit() {
        let limits = Limits::default();
        let slow = Demand::of(3, &one_cell(), 10.0, 5.0);
        assert_eq!(check(&[slow], &limits), Ok(()));
        let fast = Demand::of(7, &one_cell(), 10.0, 2.0);
        let e = check(&[slow, fast], &limits).unwrap_err();
        assert_eq!(e.excesses.len(), 1, "{e}");
        assert!(matches!(e.excesses[0], Excess::Accel { sysid: 7, .. }));
        let text = e.to_string();
        assert!(
            text.contains(
                "vehicle 7 needs 15.00 m/s² at t = 0.00 s, above limits.max_accel_mps2 = 4"
            ),
            "{text}"
        );
        // A speed limit below 7.5 m/s is a second excess of the same vehicle.
        let e = check(
            &[fast],
            &Limits {
                max_speed_mps: 5.0,
                ..limits
            },
        )
        .unwrap_err();
        assert_eq!(e.excesses.len(), 2);
        assert!(
            e.to_string()
                .contains("vehicle 7 needs 7.50 m/s at t = 1.00 s, above limits.max_speed_mps = 5"),
            "{e}"
        );
        // Exactly at a limit is within it.
        let at = Limits {
            max_speed_mps: fast.speed_mps,
            max_accel_mps2: fast.accel_mps2,
        };
        assert_eq!(check(&[fast], &at), Ok(()));
    }
}
