//! Boot and health: when the simulated autopilot gets its GPS fix, its EKF
//! origin (and home), passes its pre-arm checks and has its EKF use GPS, and
//! the SYS_STATUS sensor bits that follow.
//!
//! Times are simulation (vehicle) seconds from boot, so they scale with the
//! speed-up like everything else. The ArduCopter timeline is the one the
//! reference binary shows at any speed-up (HEARTBEAT at once, 3-D fix ~10 s,
//! origin + HOME_POSITION ~19.5 s, armable ~23 s, "EKF3 IMU0 is using GPS"
//! ~35 s); `fast` compresses it for tests that do not care.
//!
//! Pure: no clock, no I/O.

/// Boot milestones, simulation seconds from boot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BootTimes {
    pub gps_fix_s: f64,
    pub origin_s: f64,
    pub armable_s: f64,
    pub ekf_gps_s: f64,
}

impl BootTimes {
    /// ArduCopter 4.8 SITL's timeline, with the fix at `gps_fix_s` and the
    /// later milestones at the offsets the reference binary shows after it.
    pub fn arducopter(gps_fix_s: f64) -> Self {
        BootTimes {
            gps_fix_s,
            origin_s: gps_fix_s + 9.5,
            armable_s: gps_fix_s + 13.0,
            ekf_gps_s: gps_fix_s + 25.0,
        }
    }

    /// Everything at the fix (the SITL's boot before it modelled ArduCopter's).
    pub fn fast(gps_fix_s: f64) -> Self {
        BootTimes {
            gps_fix_s,
            origin_s: gps_fix_s,
            armable_s: gps_fix_s,
            ekf_gps_s: gps_fix_s,
        }
    }

    /// All milestones passed at time 0 (a vehicle configured in the air).
    pub fn done() -> Self {
        Self::fast(0.0).shifted(-1.0)
    }

    fn shifted(self, dt: f64) -> Self {
        BootTimes {
            gps_fix_s: self.gps_fix_s + dt,
            origin_s: self.origin_s + dt,
            armable_s: self.armable_s + dt,
            ekf_gps_s: self.ekf_gps_s + dt,
        }
    }
}

/// A milestone just passed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BootEvent {
    GpsFix,
    Origin,
    Armable,
    EkfUsingGps,
}

/// Boot progress of one vehicle.
#[derive(Debug, Clone)]
pub struct Boot {
    times: BootTimes,
    pub gps_fix: bool,
    pub origin: bool,
    pub armable: bool,
    pub ekf_gps: bool,
}

impl Boot {
    pub fn new(times: BootTimes) -> Self {
        Boot {
            times,
            gps_fix: false,
            origin: false,
            armable: false,
            ekf_gps: false,
        }
    }

    /// Marks every milestone passed (no events).
    pub fn complete(&mut self) {
        self.gps_fix = true;
        self.origin = true;
        self.armable = true;
        self.ekf_gps = true;
    }

    /// Advances to `now_s`; returns the milestones passed, in order.
    pub fn update(&mut self, now_s: f64) -> Vec<BootEvent> {
        let mut ev = Vec::new();
        let t = self.times;
        let steps = [
            (t.gps_fix_s, BootEvent::GpsFix),
            (t.origin_s, BootEvent::Origin),
            (t.armable_s, BootEvent::Armable),
            (t.ekf_gps_s, BootEvent::EkfUsingGps),
        ];
        for (at, e) in steps {
            let flag = match e {
                BootEvent::GpsFix => &mut self.gps_fix,
                BootEvent::Origin => &mut self.origin,
                BootEvent::Armable => &mut self.armable,
                BootEvent::EkfUsingGps => &mut self.ekf_gps,
            };
            if !*flag && now_s >= at {
                *flag = true;
                ev.push(e);
            }
        }
        ev
    }

    /// The STATUSTEXT refusing an arm request now, or None when arming is allowed.
    /// `guided_like`: the mode needs a position estimate (GUIDED, AUTO, LOITER...).
    pub fn arm_refusal(&self, guided_like: bool) -> Option<&'static str> {
        if !self.gps_fix {
            Some("PreArm: GPS 1: Bad fix")
        } else if !self.origin {
            Some("PreArm: EKF3 waiting for GPS config data")
        } else if !self.armable {
            Some("PreArm: AHRS: waiting for home")
        } else if guided_like && !self.ekf_gps {
            Some("Arm: Need Position Estimate")
        } else {
            None
        }
    }

    /// SYS_STATUS (present, enabled, health) as the reference ArduCopter
    /// 4.8 SITL reports them: GPS present from the fix, AHRS healthy from
    /// the origin, the pre-arm bit only while armable, logging
    /// enabled only while armed, no fence bits (fence disabled).
    pub fn sys_status_bits(&self, armed: bool) -> (u32, u32, u32) {
        const GPS: u32 = 0x20;
        const AHRS: u32 = 0x0020_0000;
        const LOGGING: u32 = 0x0100_0000; // MAV_SYS_STATUS_LOGGING: logs while armed
        const PREARM: u32 = 0x1000_0000;
        let gps = if self.gps_fix { GPS } else { 0 };
        let present = 0x5371_fc0f | gps;
        let mut enabled = 0x5241_9c0f | gps;
        let mut health = 0x4751_9c0f | gps;
        if self.origin && self.armable {
            enabled |= AHRS;
            health |= AHRS;
        }
        if self.armable {
            health |= PREARM;
        }
        if armed {
            enabled |= LOGGING;
        }
        (present, enabled, health)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn milestones_come_in_order_once() {
        let mut b = Boot::new(BootTimes::arducopter(10.0));
        assert!(b.update(5.0).is_empty());
        assert_eq!(b.arm_refusal(false), Some("PreArm: GPS 1: Bad fix"));
        assert_eq!(b.update(10.0), vec![BootEvent::GpsFix]);
        assert_eq!(
            b.update(40.0),
            vec![
                BootEvent::Origin,
                BootEvent::Armable,
                BootEvent::EkfUsingGps
            ]
        );
        assert!(b.update(41.0).is_empty());
        assert_eq!(b.arm_refusal(true), None);
    }

    #[test]
    fn guided_arming_needs_the_ekf_on_gps_after_armable() {
        let mut b = Boot::new(BootTimes::arducopter(10.0));
        b.update(24.0);
        assert!(b.armable && !b.ekf_gps);
        assert_eq!(b.arm_refusal(false), None);
        assert_eq!(b.arm_refusal(true), Some("Arm: Need Position Estimate"));
    }

    #[test]
    fn health_bits_match_the_reference_binary() {
        let mut b = Boot::new(BootTimes::fast(0.0));
        assert_eq!(b.sys_status_bits(false).2, 0x4751_9c0f);
        b.update(1.0);
        assert_eq!(
            b.sys_status_bits(false),
            (0x5371_fc2f, 0x5261_9c2f, 0x5771_9c2f)
        );
        assert_eq!(b.sys_status_bits(true).1, 0x5361_9c2f);
    }
}
