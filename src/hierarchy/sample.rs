//! Sampling a Level 1 spline for Level 0: timed points in ENU metres and
//! seconds, each with the speed of the straight leg that reaches it, ready to
//! become mission items (a waypoint plus MAV_CMD_DO_CHANGE_SPEED).
//!
//! This is the one place where cells and steps become metres and seconds.
//! Pure; depends on [`super::spline`] only.

use super::spline::Spline;

/// One sample: where the vehicle should be at `t_s`, and the speed of the
/// straight leg from the previous sample (0 for the first), which flies the
/// leg in exactly the planned time.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EnuSample {
    pub t_s: f64,
    /// [east, north], metres from the terminal.
    pub enu_m: [f64; 2],
    pub leg_speed_mps: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampleError {
    #[error("spline.samples_per_step must be in 1..={MAX_SAMPLES_PER_STEP}, got {0}")]
    SamplesPerStep(u32),
    #[error(
        "a spline of {steps} steps at {per_step} samples per step is {n} samples, more than {MAX_SAMPLES}"
    )]
    TooMany { steps: f64, per_step: u32, n: f64 },
    #[error("grid.cell_m must be > 0 and finite, got {0}")]
    CellM(f64),
    #[error("grid.step_s must be > 0 and finite, got {0}")]
    StepS(f64),
}

/// The most samples per step: a mission item every 1/64 step is already
/// far denser than an autopilot can use.
pub const MAX_SAMPLES_PER_STEP: u32 = 64;
/// The most samples of one spline (a bound on memory whatever the input).
pub const MAX_SAMPLES: usize = 1_000_000;

/// Samples `spline` at `samples_per_step` points per step, from its start to
/// its end inclusive (so every integer knot is a sample).
pub fn sample(
    spline: &Spline,
    samples_per_step: u32,
    cell_m: f64,
    step_s: f64,
) -> Result<Vec<EnuSample>, SampleError> {
    if !(1..=MAX_SAMPLES_PER_STEP).contains(&samples_per_step) {
        return Err(SampleError::SamplesPerStep(samples_per_step));
    }
    if !(cell_m > 0.0 && cell_m.is_finite()) {
        return Err(SampleError::CellM(cell_m));
    }
    if !(step_s > 0.0 && step_s.is_finite()) {
        return Err(SampleError::StepS(step_s));
    }
    let (t0, t1) = (spline.start_time(), spline.end_time());
    let nf = ((t1 - t0) * f64::from(samples_per_step)).round().max(0.0);
    if !(nf.is_finite() && nf <= MAX_SAMPLES as f64) {
        return Err(SampleError::TooMany {
            steps: t1 - t0,
            per_step: samples_per_step,
            n: nf,
        });
    }
    let n = nf as usize;
    let mut out: Vec<EnuSample> = Vec::with_capacity(n + 1);
    for i in 0..=n {
        let t = if n == 0 {
            t0
        } else {
            t0 + (t1 - t0) * i as f64 / n as f64
        };
        let p = spline.position(t);
        let enu_m = [p[0] * cell_m, p[1] * cell_m];
        let t_s = t * step_s;
        let leg_speed_mps = match out.last() {
            Some(prev) => {
                let d = (enu_m[0] - prev.enu_m[0]).hypot(enu_m[1] - prev.enu_m[1]);
                d / (t_s - prev.t_s)
            }
            None => 0.0,
        };
        out.push(EnuSample {
            t_s,
            enu_m,
            leg_speed_mps,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::spline::Piece;

    #[test]
    fn samples_include_knots_and_carry_leg_speeds() {
        // 2 cells in 2 steps at constant 1 cell/step: 10 m cells, 2 s steps
        // → 5 m/s on every leg.
        let s = Spline {
            pieces: vec![
                Piece {
                    t0: 0.0,
                    t1: 1.0,
                    p0: [-2.0, 0.0],
                    v0: [1.0, 0.0],
                    p1: [-1.0, 0.0],
                    v1: [1.0, 0.0],
                },
                Piece {
                    t0: 1.0,
                    t1: 2.0,
                    p0: [-1.0, 0.0],
                    v0: [1.0, 0.0],
                    p1: [0.0, 0.0],
                    v1: [1.0, 0.0],
                },
            ],
        };
        let out = sample(&s, 4, 10.0, 2.0).unwrap();
        assert_eq!(out.len(), 9);
        assert_eq!(out[4].t_s, 2.0);
        assert!((out[4].enu_m[0] + 10.0).abs() < 1e-12);
        assert_eq!(out[0].leg_speed_mps, 0.0);
        for p in &out[1..] {
            assert!((p.leg_speed_mps - 5.0).abs() < 1e-9, "{p:?}");
        }
    }

    #[test]
    fn bad_parameters_are_typed_errors() {
        let s = Spline { pieces: vec![] };
        assert_eq!(sample(&s, 0, 1.0, 1.0), Err(SampleError::SamplesPerStep(0)));
        assert_eq!(
            sample(&s, 4_294_967_295, 1.0, 1.0),
            Err(SampleError::SamplesPerStep(4_294_967_295))
        );
        assert_eq!(
            sample(&s, 65, 1.0, 1.0),
            Err(SampleError::SamplesPerStep(65))
        );
        assert_eq!(sample(&s, 1, -3.0, 1.0), Err(SampleError::CellM(-3.0)));
        assert!(matches!(
            sample(&s, 1, 1.0, f64::NAN),
            Err(SampleError::StepS(_))
        ));
    }
}
