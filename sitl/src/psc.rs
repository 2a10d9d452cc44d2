//! A position controller shaped like ArduCopter's AC_PosControl (PSC).
//!
//! Two halves, as in ArduCopter:
//! - **input shaping**: a kinematic target (position, velocity, acceleration)
//!   moved toward the commanded one along a jerk-limited path (square-root
//!   controller on the position error, acceleration bounded, jerk bounded);
//!   a commanded position with velocity and acceleration is dead-reckoned
//!   between updates with its own acceleration, as `input_pos_vel_accel_xy`
//!   does;
//! - **tracking**: P on position (PSC_NE_POS_P) into a velocity demand added
//!   to the target velocity, PID on velocity (PSC_NE_VEL_P/I/D) added to the
//!   target acceleration (the feed-forward), limited by the lean angle.
//!
//! The output is the acceleration the airframe is asked for (ENU, m/s²).
//! Pure and deterministic; frame ENU, metres, seconds.

/// Gravity, m/s².
pub const GRAVITY: f64 = 9.80665;

type V2 = [f64; 2];

fn len(v: V2) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

fn scale(v: V2, k: f64) -> V2 {
    [v[0] * k, v[1] * k]
}

fn add(a: V2, b: V2) -> V2 {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn limit(v: V2, max: f64) -> V2 {
    let n = len(v);
    if n > max && n > 0.0 {
        scale(v, max / n)
    } else {
        v
    }
}

/// Linear near zero, square-root beyond: the rate that brings `error` to
/// zero with gain `p` while never asking more than `accel` of second order;
/// never overshoots within `dt`.
pub fn sqrt_controller(error: f64, p: f64, accel: f64, dt: f64) -> f64 {
    let rate = if accel <= 0.0 {
        error * p
    } else if p <= 0.0 {
        error.signum() * (2.0 * accel * error.abs()).sqrt()
    } else {
        let linear = accel / (p * p);
        if error.abs() > linear {
            error.signum() * (2.0 * accel * (error.abs() - linear / 2.0)).sqrt()
        } else {
            error * p
        }
    };
    if dt > 0.0 {
        rate.clamp(-error.abs() / dt, error.abs() / dt)
    } else {
        rate
    }
}

/// The distance a rate `v` needs to reach zero under [`sqrt_controller`].
pub fn stopping_distance(v: f64, p: f64, accel: f64) -> f64 {
    if accel <= 0.0 {
        return if p > 0.0 { v.abs() / p } else { 0.0 };
    }
    if p <= 0.0 {
        return v * v / (2.0 * accel);
    }
    let linear_v = accel / p;
    if v.abs() < linear_v {
        v.abs() / p
    } else {
        accel / (2.0 * p * p) + v * v / (2.0 * accel)
    }
}

/// A 2-D kinematic state: position, velocity, acceleration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Kin2 {
    pub pos: V2,
    pub vel: V2,
    pub acc: V2,
}

impl Kin2 {
    /// Moves position and velocity forward by `dt` under the acceleration.
    pub fn advance(&mut self, dt: f64) {
        for i in 0..2 {
            self.pos[i] += self.vel[i] * dt + 0.5 * self.acc[i] * dt * dt;
            self.vel[i] += self.acc[i] * dt;
        }
    }
}

/// Jerk-limits `acc` toward `acc_des`.
fn shape_accel(acc_des: V2, acc: &mut V2, jerk: f64, dt: f64) {
    let d = limit(sub(acc_des, *acc), jerk * dt);
    *acc = add(*acc, d);
}

/// Shapes the target's acceleration toward the velocity `vel_des` (plus the
/// feed-forward `acc_des`), bounded by `accel` and `jerk`.
pub fn shape_vel_accel(vel_des: V2, acc_des: V2, t: &mut Kin2, accel: f64, jerk: f64, dt: f64) {
    let kpa = jerk / accel;
    let err = sub(vel_des, t.vel);
    let e = len(err);
    let corr = if e > 0.0 {
        scale(err, sqrt_controller(e, kpa, jerk, dt) / e)
    } else {
        [0.0; 2]
    };
    let a = add(limit(corr, accel), acc_des);
    shape_accel(a, &mut t.acc, jerk, dt);
}

/// Shapes the target's acceleration toward the position `cmd.pos` moving at
/// `cmd.vel` (plus the feed-forward `cmd.acc`): a square-root velocity
/// correction bounded by `vel_max` on top of the commanded velocity, then
/// an acceleration bounded by `accel` and jerk by `jerk`.
pub fn shape_pos_vel_accel(cmd: &Kin2, t: &mut Kin2, vel_max: f64, accel: f64, jerk: f64, dt: f64) {
    let kv = jerk / accel;
    let err = sub(cmd.pos, t.pos);
    let e = len(err);
    let mut corr = [0.0; 2];
    if e > 0.0 {
        let mut c = sqrt_controller(e, kv, accel, dt);
        // The rate the correction already closes at (correction frame),
        // turned into a bias as ArduPilot's sqrt_controller_accel does.
        let proj = ((t.vel[0] - cmd.vel[0]) * err[0] + (t.vel[1] - cmd.vel[1]) * err[1]) / e;
        if c * proj > 0.0 {
            let dc = if e <= accel / (kv * kv) {
                -kv * proj
            } else {
                -(accel / c.abs()) * proj
            };
            c += dc / kv;
        }
        if vel_max > 0.0 {
            c = c.clamp(-vel_max, vel_max);
        }
        corr = scale(err, c / e);
    }
    let vel_target = add(cmd.vel, corr);
    let a = limit(scale(sub(vel_target, t.vel), kv), accel);
    shape_accel(add(a, cmd.acc), &mut t.acc, jerk, dt);
}

/// One-axis version of [`shape_pos_vel_accel`] (vertical), with separate
/// up and down speed limits.
#[allow(clippy::too_many_arguments)]
pub fn shape_pos_1d(
    cmd_pos: f64,
    cmd_vel: f64,
    pos: f64,
    vel: f64,
    acc: &mut f64,
    vel_down: f64,
    vel_up: f64,
    accel: f64,
    jerk: f64,
    dt: f64,
) {
    let kv = jerk / accel;
    let c = sqrt_controller(cmd_pos - pos, kv, accel, dt).clamp(-vel_down, vel_up);
    let target = (cmd_vel + c).clamp(-vel_down, vel_up);
    let a = ((target - vel) * kv).clamp(-accel, accel);
    *acc += (a - *acc).clamp(-jerk * dt, jerk * dt);
}

/// PSC gains and limits (ArduCopter 4.8 names in the comments).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// PSC_NE_POS_P, 1/s.
    pub ne_pos_p: f64,
    /// PSC_NE_VEL_P, 1/s.
    pub ne_vel_p: f64,
    /// PSC_NE_VEL_I, 1/s².
    pub ne_vel_i: f64,
    /// PSC_NE_VEL_D.
    pub ne_vel_d: f64,
    /// PSC_NE_VEL_IMAX, m/s².
    pub ne_vel_imax: f64,
    /// PSC_D_POS_P, 1/s.
    pub d_pos_p: f64,
    /// PSC_D_VEL_P, 1/s.
    pub d_vel_p: f64,
    /// Lean-angle limit as a horizontal acceleration, m/s² (ANGLE_MAX).
    pub accel_max: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Gains {
            ne_pos_p: 1.0,
            ne_vel_p: 2.0,
            ne_vel_i: 1.0,
            ne_vel_d: 0.25,
            ne_vel_imax: 10.0,
            d_pos_p: 1.0,
            d_vel_p: 5.0,
            accel_max: GRAVITY * 30f64.to_radians().tan(),
        }
    }
}

/// Cut-off of the velocity-error and D-term filters (PSC_NE_VEL_FLTE/FLTD), Hz.
const VEL_FILTER_HZ: f64 = 5.0;

/// The controller: the shaped target and the loops' memory.
#[derive(Debug, Clone, Default)]
pub struct Psc {
    /// Horizontal target (ENU east, north).
    pub xy: Kin2,
    /// Vertical target: height, climb rate, vertical acceleration.
    pub z: [f64; 3],
    integ: V2,
    err_f: V2,
    deriv_f: V2,
    prev_err: Option<V2>,
}

impl Psc {
    /// Resets the target to the vehicle's state (ArduCopter's init_xy/z_controller).
    pub fn init(&mut self, pos: [f64; 3], vel: [f64; 3]) {
        self.xy = Kin2 {
            pos: [pos[0], pos[1]],
            vel: [vel[0], vel[1]],
            acc: [0.0; 2],
        };
        self.z = [pos[2], vel[2], 0.0];
        self.prev_err = None;
        self.err_f = [0.0; 2];
        self.deriv_f = [0.0; 2];
    }

    /// Keeps the integrator (the wind estimate) but moves the target to the
    /// vehicle, as a mode change does.
    pub fn relax(&mut self, pos: [f64; 3], vel: [f64; 3]) {
        let integ = self.integ;
        self.init(pos, vel);
        self.integ = integ;
    }

    /// Dead-reckons `cmd` by its own acceleration and shapes the target
    /// toward it (`input_pos_vel_accel_xy`).
    pub fn input_pos_vel_accel_xy(
        &mut self,
        cmd: &mut Kin2,
        vel_max: f64,
        accel: f64,
        jerk: f64,
        dt: f64,
    ) {
        cmd.advance(dt);
        shape_pos_vel_accel(cmd, &mut self.xy, vel_max, accel, jerk, dt);
        self.xy.advance(dt);
    }

    /// Shapes the target to stop at `pos` (`input_pos_xyz`, horizontal part).
    pub fn input_pos_xy(&mut self, pos: V2, vel_max: f64, accel: f64, jerk: f64, dt: f64) {
        let cmd = Kin2 {
            pos,
            ..Kin2::default()
        };
        shape_pos_vel_accel(&cmd, &mut self.xy, vel_max, accel, jerk, dt);
        self.xy.advance(dt);
    }

    /// Shapes the target's velocity toward `vel` (+ feed-forward `acc`)
    /// (`input_vel_accel_xy`); the target position follows.
    pub fn input_vel_accel_xy(&mut self, vel: V2, acc: V2, accel: f64, jerk: f64, dt: f64) {
        shape_vel_accel(vel, acc, &mut self.xy, accel, jerk, dt);
        self.xy.advance(dt);
    }

    /// Sets the horizontal target directly (a path generator's output).
    pub fn set_xy(&mut self, t: Kin2) {
        self.xy = t;
    }

    /// Shapes the vertical target toward height `pos` moving at `vel`.
    #[allow(clippy::too_many_arguments)]
    pub fn input_z(
        &mut self,
        pos: f64,
        vel: f64,
        vel_down: f64,
        vel_up: f64,
        accel: f64,
        jerk: f64,
        dt: f64,
    ) {
        let [p, v, a] = &mut self.z;
        shape_pos_1d(pos, vel, *p, *v, a, vel_down, vel_up, accel, jerk, dt);
        *p += *v * dt + 0.5 * *a * dt * dt;
        *v += *a * dt;
    }

    /// Shapes the vertical target toward the climb rate `vel`.
    pub fn input_vel_z(&mut self, vel: f64, accel: f64, jerk: f64, dt: f64) {
        let [p, v, a] = &mut self.z;
        let kpa = jerk / accel;
        let want = (sqrt_controller(vel - *v, kpa, jerk, dt)).clamp(-accel, accel);
        *a += (want - *a).clamp(-jerk * dt, jerk * dt);
        *p += *v * dt + 0.5 * *a * dt * dt;
        *v += *a * dt;
    }

    /// The acceleration demand (ENU) for a vehicle estimated at `pos`, `vel`.
    pub fn update(&mut self, g: &Gains, pos: [f64; 3], vel: [f64; 3], dt: f64) -> [f64; 3] {
        // Horizontal: P on position, PID on velocity, feed-forward acceleration.
        let pos_err = sub(self.xy.pos, [pos[0], pos[1]]);
        let vel_dem = add(self.xy.vel, scale(pos_err, g.ne_pos_p));
        let err = sub(vel_dem, [vel[0], vel[1]]);
        let alpha = 1.0 - (-std::f64::consts::TAU * VEL_FILTER_HZ * dt).exp();
        for (f, e) in self.err_f.iter_mut().zip(err) {
            *f += alpha * (e - *f);
        }
        let d_raw = match self.prev_err {
            Some(p) if dt > 0.0 => scale(sub(self.err_f, p), 1.0 / dt),
            _ => [0.0; 2],
        };
        self.prev_err = Some(self.err_f);
        for (f, d) in self.deriv_f.iter_mut().zip(d_raw) {
            *f += alpha * (d - *f);
        }
        let mut acc = add(
            self.xy.acc,
            add(
                scale(self.err_f, g.ne_vel_p),
                scale(self.deriv_f, g.ne_vel_d),
            ),
        );
        acc = add(acc, self.integ);
        let limited = len(acc) > g.accel_max;
        if !limited {
            self.integ = limit(
                add(self.integ, scale(self.err_f, g.ne_vel_i * dt)),
                g.ne_vel_imax,
            );
        }
        acc = limit(acc, g.accel_max);
        // Vertical: P on height, P on climb rate, feed-forward.
        let [zp, zv, za] = self.z;
        let vz_dem = zv + g.d_pos_p * (zp - pos[2]);
        let az = za + g.d_vel_p * (vz_dem - vel[2]);
        [acc[0], acc[1], az.clamp(-GRAVITY, GRAVITY)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sqrt_controller_is_linear_then_sqrt_and_inverts() {
        assert!((sqrt_controller(0.5, 1.0, 2.5, 0.0) - 0.5).abs() < 1e-12);
        let v = sqrt_controller(20.0, 1.0, 2.5, 0.0);
        assert!((v - (2.0 * 2.5 * (20.0 - 1.25f64)).sqrt()).abs() < 1e-9);
        assert!((stopping_distance(v, 1.0, 2.5) - 20.0).abs() < 1e-9);
        assert!(sqrt_controller(0.01, 100.0, 0.0, 0.02) <= 0.5 + 1e-12);
    }

    #[test]
    fn position_shaping_stops_at_the_point_within_its_limits() {
        let mut t = Kin2::default();
        let (dt, mut vmax_seen, mut amax_seen) = (0.02, 0.0f64, 0.0f64);
        let mut prev_acc = [0.0; 2];
        for _ in 0..3000 {
            let cmd = Kin2 {
                pos: [30.0, 0.0],
                ..Kin2::default()
            };
            shape_pos_vel_accel(&cmd, &mut t, 5.0, 2.5, 5.0, dt);
            assert!(len(sub(t.acc, prev_acc)) <= 5.0 * dt + 1e-9, "jerk bound");
            prev_acc = t.acc;
            t.advance(dt);
            vmax_seen = vmax_seen.max(len(t.vel));
            amax_seen = amax_seen.max(len(t.acc));
        }
        assert!((t.pos[0] - 30.0).abs() < 0.05, "{:?}", t.pos);
        assert!(vmax_seen <= 5.0 + 0.3, "speed {vmax_seen}");
        assert!(amax_seen <= 2.5 + 1e-6, "accel {amax_seen}");
    }

    #[test]
    fn the_loops_track_a_moving_target_with_feed_forward() {
        let mut psc = Psc::default();
        psc.init([0.0; 3], [0.0; 3]);
        let g = Gains::default();
        let (mut pos, mut vel) = ([0.0f64; 3], [0.0f64; 3]);
        let dt = 0.01;
        let mut cmd = Kin2 {
            pos: [0.0, 0.0],
            vel: [2.0, 0.0],
            acc: [0.0, 0.0],
        };
        for _ in 0..1000 {
            psc.input_pos_vel_accel_xy(&mut cmd, 10.0, 2.5, 5.0, dt);
            let a = psc.update(&g, pos, vel, dt);
            for i in 0..3 {
                vel[i] += a[i] * dt;
                pos[i] += vel[i] * dt;
            }
        }
        assert!(
            (pos[0] - cmd.pos[0]).abs() < 0.05,
            "{pos:?} vs {:?}",
            cmd.pos
        );
    }
}
