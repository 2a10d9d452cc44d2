//! Waypoint legs as ArduCopter's waypoint navigator (AC_WPNav) flies them:
//! each straight leg is a jerk-limited S-curve from rest to rest (jerk
//! WP_JERK, acceleration WP_ACC, speed WP_SPD or the mission's
//! DO_CHANGE_SPEED), and a fly-through waypoint hands over to the next leg
//! when the current one begins to brake: the two curves then run at once
//! and their motions add, which rounds corners and, on legs too short to
//! reach the set speed, leaves the vehicle slow at every waypoint.
//!
//! Pure: a time-parameterised path. Frame ENU (east, north), metres.

use crate::psc::Kin2;

/// A rest-to-rest jerk-limited 1-D profile over `length` metres: seven
/// segments of constant jerk (+J, 0, −J, cruise, −J, 0, +J).
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// (duration s, jerk m/s³) per segment.
    segs: Vec<(f64, f64)>,
    pub length: f64,
}

/// Distance to accelerate from rest to `v` (and back to zero acceleration)
/// under jerk `j` and acceleration `a`.
fn accel_distance(v: f64, a: f64, j: f64) -> f64 {
    if v * j >= a * a {
        v * (v / a + a / j) / 2.0
    } else {
        v * (v / j).sqrt()
    }
}

fn accel_segments(v: f64, a: f64, j: f64) -> [(f64, f64); 3] {
    if v * j >= a * a {
        let tj = a / j;
        [(tj, j), (v / a - tj, 0.0), (tj, -j)]
    } else {
        let tj = (v / j).sqrt();
        [(tj, j), (0.0, 0.0), (tj, -j)]
    }
}

impl Profile {
    pub fn new(length: f64, speed: f64, accel: f64, jerk: f64) -> Profile {
        let length = length.max(0.0);
        if length <= 1e-6 || speed <= 0.0 || accel <= 0.0 || jerk <= 0.0 {
            return Profile {
                segs: Vec::new(),
                length,
            };
        }
        // Peak speed: the set speed, or less on a leg too short for it.
        let mut v = speed;
        if 2.0 * accel_distance(v, accel, jerk) > length {
            let (mut lo, mut hi) = (0.0, speed);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if 2.0 * accel_distance(mid, accel, jerk) > length {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            v = lo;
        }
        let cruise = (length - 2.0 * accel_distance(v, accel, jerk)).max(0.0) / v.max(1e-9);
        let up = accel_segments(v, accel, jerk);
        let mut segs = up.to_vec();
        segs.push((cruise, 0.0));
        segs.extend(up.iter().map(|(t, j)| (*t, -*j)));
        Profile { segs, length }
    }

    pub fn duration(&self) -> f64 {
        self.segs.iter().map(|s| s.0).sum()
    }

    /// When braking begins (the start of the deceleration segments).
    pub fn braking_at(&self) -> f64 {
        self.segs.iter().take(4).map(|s| s.0).sum()
    }

    /// (distance, speed, acceleration) at time `t` from the start.
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        if self.segs.is_empty() {
            return (if t > 0.0 { self.length } else { 0.0 }, 0.0, 0.0);
        }
        let (mut s, mut v, mut a) = (0.0, 0.0, 0.0);
        let mut left = t.max(0.0);
        for &(d, j) in &self.segs {
            let h = left.min(d);
            s += v * h + a * h * h / 2.0 + j * h * h * h / 6.0;
            v += a * h + j * h * h / 2.0;
            a += j * h;
            left -= h;
            if left <= 0.0 {
                break;
            }
        }
        if t >= self.duration() {
            return (self.length, 0.0, 0.0);
        }
        (s.min(self.length), v.max(0.0), a)
    }
}

/// One leg: a profile along the straight line `from` → `to`.
#[derive(Debug, Clone, PartialEq)]
pub struct Leg {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub profile: Profile,
    /// Simulation time the leg's curve starts, s.
    pub t0: f64,
}

impl Leg {
    pub fn new(from: [f64; 2], to: [f64; 2], speed: f64, accel: f64, jerk: f64, t0: f64) -> Leg {
        let d = [to[0] - from[0], to[1] - from[1]];
        let length = (d[0] * d[0] + d[1] * d[1]).sqrt();
        Leg {
            from,
            to,
            profile: Profile::new(length, speed, accel, jerk),
            t0,
        }
    }

    fn unit(&self) -> [f64; 2] {
        let l = self.profile.length;
        if l > 1e-9 {
            [
                (self.to[0] - self.from[0]) / l,
                (self.to[1] - self.from[1]) / l,
            ]
        } else {
            [0.0, 0.0]
        }
    }

    /// Displacement from `from`, velocity and acceleration at time `t`.
    pub fn offset(&self, t: f64) -> Kin2 {
        let (s, v, a) = self.profile.eval(t - self.t0);
        let u = self.unit();
        Kin2 {
            pos: [u[0] * s, u[1] * s],
            vel: [u[0] * v, u[1] * v],
            acc: [u[0] * a, u[1] * a],
        }
    }

    pub fn braking(&self, t: f64) -> bool {
        t - self.t0 >= self.profile.braking_at()
    }

    pub fn finished(&self, t: f64) -> bool {
        t - self.t0 >= self.profile.duration()
    }
}

/// The navigator: the leg being flown and the one it handed over from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WpNav {
    pub prev: Option<Leg>,
    pub this: Option<Leg>,
}

impl WpNav {
    /// Starts a leg to `to` at time `t`. With a leg still braking (a
    /// fly-through hand-over) the new one starts from its destination and
    /// both run; otherwise it starts from `here`.
    pub fn start(
        &mut self,
        here: [f64; 2],
        to: [f64; 2],
        speed: f64,
        accel: f64,
        jerk: f64,
        t: f64,
    ) {
        let prev = self.this.take().filter(|l| !l.finished(t));
        let from = prev.as_ref().map_or(here, |l| l.to);
        self.prev = prev;
        self.this = Some(Leg::new(from, to, speed, accel, jerk, t));
    }

    pub fn clear(&mut self) {
        self.prev = None;
        self.this = None;
    }

    /// The path's target at time `t`: the current leg's point plus what
    /// the previous leg still has to move (it ends where this one begins).
    pub fn target(&mut self, t: f64) -> Option<Kin2> {
        if self.prev.as_ref().is_some_and(|l| l.finished(t)) {
            self.prev = None;
        }
        let this = self.this.as_ref()?;
        let mut k = this.offset(t);
        k.pos = [this.from[0] + k.pos[0], this.from[1] + k.pos[1]];
        if let Some(p) = &self.prev {
            let o = p.offset(t);
            let rest = [
                p.to[0] - (p.from[0] + o.pos[0]),
                p.to[1] - (p.from[1] + o.pos[1]),
            ];
            k.pos = [k.pos[0] - rest[0], k.pos[1] - rest[1]];
            k.vel = [k.vel[0] + o.vel[0], k.vel[1] + o.vel[1]];
            k.acc = [k.acc[0] + o.acc[0], k.acc[1] + o.acc[1]];
        }
        Some(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_leg_reaches_its_speed_and_ends_at_rest_at_its_length() {
        let p = Profile::new(100.0, 6.0, 2.5, 1.0);
        let (s, v, a) = p.eval(p.duration());
        assert_eq!((s, v, a), (100.0, 0.0, 0.0));
        let mid = p.eval(p.duration() / 2.0);
        assert!((mid.1 - 6.0).abs() < 1e-9, "{mid:?}");
        let (s_end, v_end, _) = p.eval(p.duration() - 1e-9);
        assert!((s_end - 100.0).abs() < 1e-6 && v_end.abs() < 1e-6);
        // Jerk-limited start: after 1 s only J t³/6 travelled.
        assert!((p.eval(1.0).0 - 1.0 / 6.0).abs() < 1e-9);
    }

    #[test]
    fn a_short_leg_never_reaches_its_speed() {
        let p = Profile::new(2.0, 3.0, 2.5, 1.0);
        let peak = (0..1000)
            .map(|i| p.eval(p.duration() * f64::from(i) / 1000.0).1)
            .fold(0.0, f64::max);
        assert!(peak < 1.5, "peak {peak}");
        assert!((p.eval(p.duration()).0 - 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_handover_keeps_the_path_continuous() {
        let mut nav = WpNav::default();
        nav.start([0.0, 0.0], [10.0, 0.0], 3.0, 2.5, 1.0, 0.0);
        let tb = nav.this.as_ref().unwrap().profile.braking_at();
        let before = nav.target(tb).unwrap();
        nav.start([0.0, 0.0], [10.0, 10.0], 3.0, 2.5, 1.0, tb);
        let after = nav.target(tb).unwrap();
        for i in 0..2 {
            assert!((before.pos[i] - after.pos[i]).abs() < 1e-9);
            assert!((before.vel[i] - after.vel[i]).abs() < 1e-9);
        }
        let end = nav.target(1000.0).unwrap();
        assert!((end.pos[0] - 10.0).abs() < 1e-9 && (end.pos[1] - 10.0).abs() < 1e-9);
    }
}
