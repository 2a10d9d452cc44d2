//! Point-mass multirotor dynamics, wind and GPS-noise models.
//!
//! Pure and deterministic: state in, state out, randomness only from the
//! caller's seeded generator. Frame: ENU metres with the fleet origin, up
//! measured from the (flat) ground at the origin's altitude.

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Vehicle performance limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Largest horizontal ground speed the autopilot commands.
    pub max_speed_mps: f64,
    /// Largest horizontal acceleration.
    pub max_accel_mps2: f64,
    /// Largest climb rate.
    pub climb_mps: f64,
    /// Largest descent rate (positive number).
    pub descent_mps: f64,
    /// Final-descent speed below 10 m in LAND (ArduPilot LAND_SPEED).
    pub land_speed_mps: f64,
    /// Time constant of the first-order velocity response.
    pub velocity_tau_s: f64,
    /// Default waypoint speed until a DO_CHANGE_SPEED (ArduPilot WPNAV_SPEED).
    pub cruise_speed_mps: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_speed_mps: 15.0,
            max_accel_mps2: 4.0,
            climb_mps: 2.5,
            descent_mps: 1.5,
            land_speed_mps: 0.5,
            velocity_tau_s: 0.3,
            cruise_speed_mps: 5.0,
        }
    }
}

impl Limits {
    /// Checks every limit is finite and positive; `what` names the config location.
    pub fn validate(&self, what: &str) -> Result<(), String> {
        let fields = [
            ("max_speed_mps", self.max_speed_mps),
            ("max_accel_mps2", self.max_accel_mps2),
            ("climb_mps", self.climb_mps),
            ("descent_mps", self.descent_mps),
            ("land_speed_mps", self.land_speed_mps),
            ("velocity_tau_s", self.velocity_tau_s),
            ("cruise_speed_mps", self.cruise_speed_mps),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{what}.{name} must be > 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// True kinematic state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Body {
    pub pos_enu_m: [f64; 3],
    pub vel_enu_mps: [f64; 3],
}

/// Wind push per unit wind speed (1/s): the disturbance acceleration the wind
/// exerts before the autopilot's velocity loop corrects it. Still-air drag is
/// assumed compensated by the autopilot, so without wind the commanded
/// velocity is reached exactly.
const DRAG_PER_S: f64 = 0.08;

/// Advances `body` by `dt_s` towards the commanded ENU velocity.
///
/// First-order velocity response with time constant `velocity_tau_s`; the
/// horizontal acceleration is clipped to `max_accel_mps2` and the vertical one
/// to the same bound. Wind adds a drag disturbance. The ground stops descent.
pub fn step(
    body: &mut Body,
    cmd_vel_enu_mps: [f64; 3],
    wind_enu_mps: [f64; 2],
    limits: &Limits,
    on_ground: bool,
    dt_s: f64,
) {
    let tau = limits.velocity_tau_s;
    let mut ax = (cmd_vel_enu_mps[0] - body.vel_enu_mps[0]) / tau;
    let mut ay = (cmd_vel_enu_mps[1] - body.vel_enu_mps[1]) / tau;
    let h = (ax * ax + ay * ay).sqrt();
    if h > limits.max_accel_mps2 {
        ax *= limits.max_accel_mps2 / h;
        ay *= limits.max_accel_mps2 / h;
    }
    let az = ((cmd_vel_enu_mps[2] - body.vel_enu_mps[2]) / tau)
        .clamp(-limits.max_accel_mps2, limits.max_accel_mps2);
    if on_ground {
        // Resting on the ground: friction holds it, wind does not slide it.
        body.vel_enu_mps = [0.0, 0.0, 0.0];
        return;
    }
    ax += DRAG_PER_S * wind_enu_mps[0];
    ay += DRAG_PER_S * wind_enu_mps[1];
    let a = [ax, ay, az];
    for ((v, p), a) in body
        .vel_enu_mps
        .iter_mut()
        .zip(body.pos_enu_m.iter_mut())
        .zip(a)
    {
        *v += a * dt_s;
        *p += *v * dt_s;
    }
    if body.pos_enu_m[2] < 0.0 {
        body.pos_enu_m[2] = 0.0;
        body.vel_enu_mps[2] = body.vel_enu_mps[2].max(0.0);
    }
}

/// Quadratic drag of the ArduCopter model's airframe, 1/m: a = −k |v_air| v_air.
/// Calibrated against the reference recordings (the real SITL's tracking
/// error grows with the square of the speed: 0.3 m at 3.75 m/s, 1.8 m at
/// 7.5): at a 30° lean the airframe tops out at about 10.6 m/s.
pub const AIRFRAME_DRAG_PER_M: f64 = 0.05;

/// Advances `body` by `dt_s` under the ArduCopter model's airframe: the
/// produced thrust acceleration `acc` follows the controller's `demand`
/// with first-order lag `tau_s` (attitude and motor response), drag acts
/// on the velocity relative to the air (`wind_enu_mps`), the ground
/// stops descent. `acc` is the airframe's state, kept by the caller.
#[allow(clippy::too_many_arguments)]
pub fn step_airframe(
    body: &mut Body,
    acc: &mut [f64; 3],
    demand: [f64; 3],
    wind_enu_mps: [f64; 2],
    tau_s: f64,
    on_ground: bool,
    dt_s: f64,
) {
    let k = if tau_s > 0.0 {
        1.0 - (-dt_s / tau_s).exp()
    } else {
        1.0
    };
    for i in 0..3 {
        acc[i] += k * (demand[i] - acc[i]);
    }
    if on_ground {
        body.vel_enu_mps = [0.0; 3];
        *acc = [0.0; 3];
        return;
    }
    let air = [
        body.vel_enu_mps[0] - wind_enu_mps[0],
        body.vel_enu_mps[1] - wind_enu_mps[1],
    ];
    let speed = (air[0] * air[0] + air[1] * air[1]).sqrt();
    let kd = AIRFRAME_DRAG_PER_M;
    let a = [
        acc[0] - kd * speed * air[0],
        acc[1] - kd * speed * air[1],
        acc[2],
    ];
    for ((p, v), a) in body
        .pos_enu_m
        .iter_mut()
        .zip(body.vel_enu_mps.iter_mut())
        .zip(a)
    {
        *p += *v * dt_s + 0.5 * a * dt_s * dt_s;
        *v += a * dt_s;
    }
    if body.pos_enu_m[2] < 0.0 {
        body.pos_enu_m[2] = 0.0;
        body.vel_enu_mps[2] = body.vel_enu_mps[2].max(0.0);
    }
}

/// A standard normal sample (Box-Muller), so only `rand` is needed.
pub fn gaussian<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1], keeps ln finite
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A first-order Gauss-Markov process per axis: zero-mean, standard deviation
/// `sigma`, correlation time `tau_s`. Used for gusts and GPS error.
#[derive(Debug, Clone, Copy, Default)]
pub struct GaussMarkov2 {
    pub value: [f64; 2],
}

impl GaussMarkov2 {
    pub fn step<R: Rng + ?Sized>(&mut self, sigma: f64, tau_s: f64, dt_s: f64, rng: &mut R) {
        if sigma <= 0.0 {
            self.value = [0.0, 0.0];
            return;
        }
        let phi = (-dt_s / tau_s).exp();
        let q = sigma * (1.0 - phi * phi).sqrt();
        for v in &mut self.value {
            *v = phi * *v + q * gaussian(rng);
        }
    }
}

/// Wind: a constant part plus Gauss-Markov gusts.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Wind {
    /// Mean wind speed.
    pub speed_mps: f64,
    /// Direction the wind blows FROM, degrees clockwise from north (meteorological).
    pub from_deg: f64,
    /// Standard deviation of the gusts per horizontal axis.
    pub gust_mps: f64,
    /// Correlation time of the gusts.
    pub gust_tau_s: f64,
}

impl Wind {
    /// The mean wind as an ENU velocity.
    pub fn mean_enu_mps(&self) -> [f64; 2] {
        let to = (self.from_deg + 180.0).to_radians();
        [self.speed_mps * to.sin(), self.speed_mps * to.cos()]
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.speed_mps.is_finite() && self.speed_mps >= 0.0) {
            return Err(format!(
                "wind.speed_mps must be >= 0, got {}",
                self.speed_mps
            ));
        }
        if !self.from_deg.is_finite() {
            return Err(format!(
                "wind.from_deg must be finite, got {}",
                self.from_deg
            ));
        }
        if !(self.gust_mps.is_finite() && self.gust_mps >= 0.0) {
            return Err(format!("wind.gust_mps must be >= 0, got {}", self.gust_mps));
        }
        if self.gust_mps > 0.0 && !(self.gust_tau_s.is_finite() && self.gust_tau_s > 0.0) {
            return Err(format!(
                "wind.gust_tau_s must be > 0 when gusts are on, got {}",
                self.gust_tau_s
            ));
        }
        Ok(())
    }
}

/// GPS horizontal error model.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpsNoise {
    /// Standard deviation of the horizontal error per axis.
    pub sigma_m: f64,
    /// Correlation time of the error (GPS error wanders slowly).
    pub tau_s: f64,
}

impl GpsNoise {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.sigma_m.is_finite() && self.sigma_m >= 0.0) {
            return Err(format!(
                "gps_noise.sigma_m must be >= 0, got {}",
                self.sigma_m
            ));
        }
        if self.sigma_m > 0.0 && !(self.tau_s.is_finite() && self.tau_s > 0.0) {
            return Err(format!(
                "gps_noise.tau_s must be > 0 when noise is on, got {}",
                self.tau_s
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn velocity_converges_and_respects_accel_limit() {
        let lim = Limits::default();
        let mut b = Body::default();
        b.pos_enu_m[2] = 10.0;
        let dt = 0.02;
        let mut prev = b.vel_enu_mps;
        for _ in 0..500 {
            step(&mut b, [10.0, 0.0, 0.0], [0.0, 0.0], &lim, false, dt);
            let dv = ((b.vel_enu_mps[0] - prev[0]).powi(2) + (b.vel_enu_mps[1] - prev[1]).powi(2))
                .sqrt();
            assert!(dv / dt <= lim.max_accel_mps2 + 1e-9);
            prev = b.vel_enu_mps;
        }
        assert!((b.vel_enu_mps[0] - 10.0).abs() < 1e-3);
    }

    #[test]
    fn ground_stops_descent() {
        let lim = Limits::default();
        let mut b = Body::default();
        b.pos_enu_m[2] = 0.05;
        for _ in 0..100 {
            step(&mut b, [0.0, 0.0, -1.0], [0.0, 0.0], &lim, false, 0.02);
        }
        assert_eq!(b.pos_enu_m[2], 0.0);
    }

    #[test]
    fn gauss_markov_has_the_configured_spread() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut g = GaussMarkov2::default();
        let (mut s, mut n) = (0.0, 0);
        for k in 0..200_000 {
            g.step(2.0, 1.0, 0.02, &mut rng);
            if k > 1000 {
                s += g.value[0] * g.value[0];
                n += 1;
            }
        }
        let sd = (s / n as f64).sqrt();
        assert!((sd - 2.0).abs() < 0.2, "sd {sd}");
    }

    #[test]
    fn wind_from_north_blows_south() {
        let w = Wind {
            speed_mps: 5.0,
            from_deg: 0.0,
            ..Wind::default()
        };
        let v = w.mean_enu_mps();
        assert!(v[0].abs() < 1e-9 && (v[1] + 5.0).abs() < 1e-9);
    }
}
