//! The ArduCopter guidance model: every navigation target becomes input to
//! the position controller ([`crate::psc`]) as ArduCopter's modes feed
//! theirs, and the airframe follows the controller's acceleration demand
//! ([`crate::dynamics::step_airframe`]).
//!
//! - GUIDED position + velocity + acceleration (type_mask 3072): the target
//!   is dead-reckoned between setpoints and shaped toward with feed-forward
//!   (`input_pos_vel_accel`); velocity / acceleration set to zero after
//!   GUID_TIMEOUT without a new setpoint.
//! - GUIDED position only: shaped to stop at the point, WP_SPD / WP_ACC /
//!   PSC_JERK_NE (`input_pos_xyz`), which is why a moving position-only
//!   setpoint lags.
//! - GUIDED velocity (+ acceleration): velocity shaping; stop after GUID_TIMEOUT.
//! - AUTO / RTL legs: S-curves ([`crate::scurve`]), handing over at braking.
//! - BRAKE, LOITER, POSHOLD: decelerate to a stop (BRAKE at 7.5 m/s²,
//!   LOITER / POSHOLD at LOIT_BRK_ACC_M), then hold.
//! - Take-off at WP_SPD_UP, LAND at WP_SPD_DN (LAND_SPD_HIGH_MS) down to
//!   LAND_ALT_LOW_M, then LAND_SPD_MS.

use super::{ALT_TOLERANCE_M, Mode, Nav, Vehicle};
use crate::params::Params;
use crate::psc::{Gains, Kin2};

/// ArduCopter's BRAKE mode deceleration (BRAKE_MODE_DECEL_RATE), m/s².
pub(crate) const BRAKE_DECEL_MPS2: f64 = 7.5;
/// Deceleration while LOITER waits LOIT_BRK_DELAY before braking, m/s²
/// (calibrated: 6 m/s to rest in ~12 m on the reference binary).
const LOITER_COAST_DECEL_MPS2: f64 = 0.5;
/// Seconds from a waypoint command starting to its S-curve starting, as the
/// reference recording shows (the vehicle begins to move ~0.4 s after
/// "Mission: N WP" once the controller's own lag is added).
pub(crate) const WP_HANDOVER_S: f64 = 0.25;
/// Lag of the airframe's acceleration behind the demand beyond the
/// attitude controller's ATC_INPUT_TC (rate loop, motors), s; calibrated.
pub(crate) const AIRFRAME_LAG_S: f64 = 0.15;
/// Pure delay of the airframe's response to a demand, s; calibrated.
pub(crate) const AIRFRAME_DELAY_S: f64 = 0.04;

/// Parameter values the model reads every step, cached from [`Params`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tuning {
    pub wp_spd: f64,
    pub wp_acc: f64,
    pub wp_jerk: f64,
    pub spd_up: f64,
    pub spd_dn: f64,
    pub acc_z: f64,
    pub jerk_ne: f64,
    pub jerk_d: f64,
    pub radius: f64,
    pub land_spd: f64,
    pub land_spd_high: f64,
    pub land_alt_low: f64,
    pub rtl_alt: f64,
    pub loit_brk_acc: f64,
    pub loit_brk_jrk: f64,
    pub loit_brk_delay: f64,
    pub guid_timeout_us: u64,
    pub input_tc: f64,
    pub gains: Gains,
}

impl Tuning {
    pub fn from_params(p: &Params) -> Tuning {
        let g = |n: &str| p.get_f64(n);
        let angle_max = g("ATC_ANGLE_MAX").clamp(10.0, 80.0);
        Tuning {
            wp_spd: g("WP_SPD").max(0.1),
            wp_acc: g("WP_ACC").max(0.1),
            wp_jerk: g("WP_JERK").max(0.1),
            spd_up: g("WP_SPD_UP").max(0.1),
            spd_dn: g("WP_SPD_DN").max(0.1),
            acc_z: g("WP_ACC_Z").max(0.1),
            jerk_ne: g("PSC_JERK_NE").max(0.1),
            jerk_d: g("PSC_JERK_D").max(0.1),
            radius: g("WP_RADIUS_M").max(0.05),
            land_spd: g("LAND_SPD_MS").max(0.05),
            land_spd_high: g("LAND_SPD_HIGH_MS").max(0.0),
            land_alt_low: g("LAND_ALT_LOW_M").max(0.0),
            rtl_alt: g("RTL_ALT_M").max(0.0),
            loit_brk_acc: g("LOIT_BRK_ACC_M").max(0.1),
            loit_brk_jrk: g("LOIT_BRK_JRK_M").max(0.1),
            loit_brk_delay: g("LOIT_BRK_DELAY").clamp(0.0, 10.0),
            guid_timeout_us: (g("GUID_TIMEOUT").max(0.1) * 1e6) as u64,
            input_tc: g("ATC_INPUT_TC").clamp(0.0, 1.0),
            gains: Gains {
                ne_pos_p: g("PSC_NE_POS_P"),
                ne_vel_p: g("PSC_NE_VEL_P"),
                ne_vel_i: g("PSC_NE_VEL_I"),
                ne_vel_d: g("PSC_NE_VEL_D"),
                ne_vel_imax: g("PSC_NE_VEL_IMAX"),
                d_pos_p: g("PSC_D_POS_P"),
                d_vel_p: g("PSC_D_VEL_P"),
                accel_max: crate::psc::GRAVITY * angle_max.to_radians().tan(),
            },
        }
    }
}

/// What the controller is doing, to notice when the target kind changes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Idle,
    Hold,
    Stop,
    Takeoff,
    Land,
    Velocity,
    Pva,
    Pos,
    Leg([u64; 3]),
    RtlClimb,
}

fn kind(n: &Nav) -> Kind {
    match n {
        Nav::Idle => Kind::Idle,
        Nav::Hold(_) => Kind::Hold,
        Nav::Stop { .. } => Kind::Stop,
        Nav::Takeoff { .. } => Kind::Takeoff,
        Nav::Land { .. } => Kind::Land,
        Nav::Velocity { .. } => Kind::Velocity,
        Nav::GuidedPva { .. } => Kind::Pva,
        Nav::GuidedPos { .. } => Kind::Pos,
        Nav::Leg { to, .. } => Kind::Leg(to.map(f64::to_bits)),
        Nav::RtlClimb { .. } => Kind::RtlClimb,
    }
}

/// The model's memory between steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct CopterState {
    pub psc: crate::psc::Psc,
    pub wp: crate::scurve::WpNav,
    /// Thrust acceleration the airframe produces now (ENU, m/s²).
    pub acc: [f64; 3],
    /// Recent demands, oldest first: the airframe answers after a delay.
    pub delayed: std::collections::VecDeque<[f64; 3]>,
    last: Option<KindCell>,
}

#[derive(Debug, Clone, Copy)]
struct KindCell(Kind);

impl Vehicle {
    /// The acceleration demand of the ArduCopter model for this step.
    pub(super) fn copter_control(&mut self, now_us: u64, dt: f64) -> [f64; 3] {
        let pos = self.est_pos();
        let vel = self.body.vel_enu_mps;
        let t = self.tuning;
        let now_s = now_us as f64 * 1e-6;
        if !self.armed || matches!(self.nav, Nav::Idle) {
            self.copter.psc.init(pos, vel);
            self.copter.wp.clear();
            self.copter.last = Some(KindCell(Kind::Idle));
            return [0.0; 3];
        }
        // Transitions that depend on progress.
        match self.nav {
            Nav::Takeoff { xy, alt_m }
                if pos[2] >= alt_m - ALT_TOLERANCE_M && self.mode != Mode::Auto =>
            {
                self.nav = Nav::Hold([xy[0], xy[1], alt_m]);
            }
            Nav::Velocity { until_us, .. } if now_us >= until_us => {
                // GUID_TIMEOUT: velocity and acceleration to zero.
                self.nav = Nav::Stop {
                    decel_mps2: t.wp_acc,
                    coast_until_us: 0,
                };
            }
            Nav::GuidedPva {
                ref mut cmd,
                updated_us,
                ..
            } if now_us.saturating_sub(updated_us) > t.guid_timeout_us => {
                cmd.vel = [0.0; 2];
                cmd.acc = [0.0; 2];
            }
            Nav::RtlClimb { alt_m } if pos[2] >= alt_m - ALT_TOLERANCE_M => {
                let home = self.home_enu_m;
                self.nav = Nav::Leg {
                    from: [pos[0], pos[1]],
                    to: [home[0], home[1], alt_m],
                    speed_mps: self.speed_mps,
                    stop: true,
                };
            }
            Nav::Leg { to, .. }
                if self.mode == Mode::Rtl
                    && matches!(self.copter.last, Some(KindCell(Kind::Leg(_))))
                    && self.leg_done(now_s)
                    && (pos[0] - to[0]).hypot(pos[1] - to[1]) < 1.0 =>
            {
                // Home reached: land (RTL_LOIT_TIME is not modelled).
                self.nav = Nav::Land { xy: [to[0], to[1]] };
            }
            _ => {}
        }
        let k = kind(&self.nav);
        let changed = self.copter.last.is_none_or(|c| c.0 != k);
        if changed {
            let from_idle = self.copter.last.is_none_or(|c| c.0 == Kind::Idle);
            if from_idle {
                self.copter.psc.init(pos, vel);
            }
            if let Nav::Leg { to, speed_mps, .. } = self.nav {
                // A leg handed over from a fly-through one continues its
                // path at once; one from rest starts after the hand-over.
                let continuing = matches!(self.copter.last, Some(KindCell(Kind::Leg(_))))
                    && self
                        .copter
                        .wp
                        .this
                        .as_ref()
                        .is_some_and(|l| !l.finished(now_s));
                if !continuing {
                    self.copter.wp.clear();
                }
                let delay = if continuing { 0.0 } else { WP_HANDOVER_S };
                let speed = speed_mps.min(self.p.limits.max_speed_mps);
                let here = self.copter.psc.xy.pos;
                self.copter.wp.start(
                    here,
                    [to[0], to[1]],
                    speed,
                    t.wp_acc,
                    t.wp_jerk,
                    now_s + delay,
                );
            } else {
                self.copter.wp.clear();
            }
            self.copter.last = Some(KindCell(k));
        }
        let psc = &mut self.copter.psc;
        let vmax = t.wp_spd.min(self.p.limits.max_speed_mps);
        match &mut self.nav {
            Nav::Idle => {}
            Nav::Hold(p) => {
                psc.input_pos_xy([p[0], p[1]], vmax, t.wp_acc, t.jerk_ne, dt);
                psc.input_z(p[2], 0.0, t.spd_dn, t.spd_up, t.acc_z, t.jerk_d, dt);
            }
            Nav::Stop {
                decel_mps2,
                coast_until_us,
            } => {
                // Shaped with the mode's deceleration as the limit (BRAKE's
                // 7.5 m/s² is not lean-limited here: it sets the shaping
                // gain jerk / accel, as in ArduCopter).
                let a = if now_us < *coast_until_us {
                    LOITER_COAST_DECEL_MPS2
                } else {
                    *decel_mps2
                };
                psc.input_vel_accel_xy([0.0; 2], [0.0; 2], a, t.loit_brk_jrk, dt);
                psc.input_vel_z(0.0, t.acc_z, t.jerk_d, dt);
            }
            Nav::Takeoff { xy, alt_m } => {
                psc.input_pos_xy(*xy, vmax, t.wp_acc, t.jerk_ne, dt);
                psc.input_z(*alt_m, 0.0, t.spd_dn, t.spd_up, t.acc_z, t.jerk_d, dt);
            }
            Nav::Land { xy } => {
                psc.input_pos_xy(*xy, vmax, t.wp_acc, t.jerk_ne, dt);
                let high = if t.land_spd_high > 0.0 {
                    t.land_spd_high
                } else {
                    t.spd_dn
                };
                let v = if pos[2] > t.land_alt_low {
                    high
                } else {
                    t.land_spd
                };
                psc.input_vel_z(-v, t.acc_z, t.jerk_d, dt);
            }
            Nav::Velocity { vel, acc, .. } => {
                let v = crate::psc::Kin2 {
                    vel: [vel[0], vel[1]],
                    ..Kin2::default()
                };
                let vv = limit2(v.vel, vmax);
                psc.input_vel_accel_xy(vv, *acc, t.wp_acc, t.jerk_ne, dt);
                psc.input_vel_z(vel[2].clamp(-t.spd_dn, t.spd_up), t.acc_z, t.jerk_d, dt);
            }
            Nav::GuidedPva { cmd, z, vz, .. } => {
                psc.input_pos_vel_accel_xy(cmd, vmax, t.wp_acc, t.jerk_ne, dt);
                *z += *vz * dt;
                psc.input_z(*z, *vz, t.spd_dn, t.spd_up, t.acc_z, t.jerk_d, dt);
            }
            Nav::GuidedPos { pos: p } => {
                psc.input_pos_xy([p[0], p[1]], vmax, t.wp_acc, t.jerk_ne, dt);
                psc.input_z(p[2], 0.0, t.spd_dn, t.spd_up, t.acc_z, t.jerk_d, dt);
            }
            Nav::Leg { to, .. } => {
                let started = self.copter.wp.this.as_ref().is_some_and(|l| now_s >= l.t0);
                match self.copter.wp.target(now_s) {
                    Some(k) if started => psc.set_xy(k),
                    _ => {
                        // The hand-over: the target coasts to a stop until
                        // the curve starts.
                        let a = t.wp_acc;
                        psc.input_vel_accel_xy([0.0; 2], [0.0; 2], a, t.jerk_ne, dt);
                    }
                }
                psc.input_z(to[2], 0.0, t.spd_dn, t.spd_up, t.acc_z, t.jerk_d, dt);
            }
            Nav::RtlClimb { alt_m } => {
                let a = t.loit_brk_acc.min(t.gains.accel_max);
                psc.input_vel_accel_xy([0.0; 2], [0.0; 2], a, t.jerk_ne, dt);
                psc.input_z(*alt_m, 0.0, t.spd_dn, t.spd_up, t.acc_z, t.jerk_d, dt);
            }
        }
        let mut a = psc.update(&t.gains, pos, vel, dt);
        if self.landed {
            // Spooling up on the ground: no horizontal push until airborne.
            a[0] = 0.0;
            a[1] = 0.0;
        }
        a
    }

    /// The current leg's curve has ended (its target is at the destination).
    pub(super) fn leg_done(&self, now_s: f64) -> bool {
        self.copter
            .wp
            .this
            .as_ref()
            .is_none_or(|l| l.finished(now_s))
    }

    /// Whether the current AUTO leg counts as reached, as AC_WPNav decides:
    /// a fly-through waypoint once its curve begins to brake, a stopping one
    /// once the curve ended and the vehicle is within the radius.
    pub(super) fn copter_leg_reached(
        &self,
        now_s: f64,
        stop: bool,
        dist_m: f64,
        radius: f64,
    ) -> bool {
        let Some(l) = &self.copter.wp.this else {
            return false;
        };
        if stop {
            l.finished(now_s) && dist_m <= radius
        } else {
            l.braking(now_s)
        }
    }
}

fn limit2(v: [f64; 2], max: f64) -> [f64; 2] {
    let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
    if n > max && n > 0.0 {
        [v[0] * max / n, v[1] * max / n]
    } else {
        v
    }
}
