//! The simple guidance model (`simple_guidance`): a velocity loop with
//! ideal straight legs, kept for tests that depend on its tight tracking.

use super::*;

/// Horizontal position gain (1/s) and cross-track gain (1/s).
const KP_XY: f64 = 1.0;
const K_CROSS: f64 = 1.5;
const KP_Z: f64 = 1.0;

impl Vehicle {
    /// The velocity command (ENU) of the current guidance target.
    pub(super) fn control(&mut self, now_us: u64) -> [f64; 3] {
        if !self.armed {
            return [0.0; 3];
        }
        let lim = self.p.limits;
        let pos = self.est_pos();
        let vz_to =
            |target_up: f64| (KP_Z * (target_up - pos[2])).clamp(-lim.descent_mps, lim.climb_mps);
        // Braking distance bound with half the acceleration, for margin against the lag.
        let stop_speed = |d: f64| (lim.max_accel_mps2 * d).sqrt();
        let hold_xy = |t: [f64; 2]| {
            let e = [t[0] - pos[0], t[1] - pos[1]];
            let d = norm2(e);
            let s = (KP_XY * d).min(stop_speed(d)).min(lim.max_speed_mps);
            if d > 1e-9 {
                [e[0] / d * s, e[1] / d * s]
            } else {
                [0.0, 0.0]
            }
        };
        match self.nav {
            Nav::Idle => [0.0; 3],
            Nav::Hold(t) => {
                let h = hold_xy([t[0], t[1]]);
                [h[0], h[1], vz_to(t[2])]
            }
            Nav::Takeoff { xy, alt_m } => {
                let h = hold_xy(xy);
                let vz = vz_to(alt_m).max(0.3_f64.min(lim.climb_mps));
                if pos[2] >= alt_m - ALT_TOLERANCE_M && self.mode != Mode::Auto {
                    // GUIDED takeoff done: hold there.
                    self.nav = Nav::Hold([xy[0], xy[1], alt_m]);
                }
                [h[0], h[1], if pos[2] >= alt_m { vz_to(alt_m) } else { vz }]
            }
            Nav::Land { xy } => {
                let h = hold_xy(xy);
                let vz = if pos[2] > self.tuning.land_alt_low {
                    lim.descent_mps
                } else {
                    lim.land_speed_mps
                };
                [h[0], h[1], -vz]
            }
            Nav::Stop { .. } => {
                let h = hold_xy([pos[0], pos[1]]);
                self.nav = Nav::Hold(pos);
                [h[0], h[1], 0.0]
            }
            Nav::GuidedPos { pos: t } => {
                let h = hold_xy([t[0], t[1]]);
                [h[0], h[1], vz_to(t[2])]
            }
            Nav::GuidedPva { cmd, z, .. } => {
                let h = hold_xy(cmd.pos);
                [h[0], h[1], vz_to(z)]
            }
            Nav::Velocity { vel, until_us, .. } => {
                if now_us >= until_us {
                    self.nav = Nav::Hold(pos);
                    return [0.0, 0.0, 0.0];
                }
                let h = clamp2([vel[0], vel[1]], lim.max_speed_mps);
                [h[0], h[1], vel[2].clamp(-lim.descent_mps, lim.climb_mps)]
            }
            Nav::RtlClimb { alt_m } => {
                if pos[2] >= alt_m - ALT_TOLERANCE_M {
                    let home = self.home_enu_m;
                    self.nav = Nav::Leg {
                        from: [pos[0], pos[1]],
                        to: [home[0], home[1], alt_m],
                        speed_mps: self.speed_mps,
                        stop: true,
                    };
                }
                [0.0, 0.0, vz_to(alt_m)]
            }
            Nav::Leg {
                from,
                to,
                speed_mps,
                stop,
            } => {
                if self.mode == Mode::Rtl && norm2([to[0] - pos[0], to[1] - pos[1]]) < 0.5 {
                    self.nav = Nav::Land { xy: [to[0], to[1]] };
                }
                let seg = [to[0] - from[0], to[1] - from[1]];
                let len = norm2(seg);
                let speed = speed_mps.min(lim.max_speed_mps);
                let h = if len < 1e-6 {
                    hold_xy([to[0], to[1]])
                } else {
                    let u = [seg[0] / len, seg[1] / len];
                    let r = [pos[0] - from[0], pos[1] - from[1]];
                    let along = r[0] * u[0] + r[1] * u[1];
                    let cross = [r[0] - along * u[0], r[1] - along * u[1]];
                    let remaining = len - along;
                    let mut s = speed;
                    if stop {
                        s = s
                            .min(stop_speed(remaining.max(0.0)))
                            .min(KP_XY * remaining.max(0.0) + 0.2);
                        if remaining < 0.5 {
                            // At the end: plain position hold on the target.
                            return {
                                let h = hold_xy([to[0], to[1]]);
                                [h[0], h[1], vz_to(to[2])]
                            };
                        }
                    }
                    let v = [u[0] * s - K_CROSS * cross[0], u[1] * s - K_CROSS * cross[1]];
                    clamp2(v, lim.max_speed_mps)
                };
                [h[0], h[1], vz_to(to[2])]
            }
        }
    }
}
