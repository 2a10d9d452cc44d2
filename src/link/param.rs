//! Reading named parameters (PARAM_REQUEST_READ → PARAM_VALUE), for the
//! vehicles' own limits (ArduPilot WPNAV_SPEED, PX4 MPC_XY_VEL_MAX, ...).
//! Every name still unanswered is requested again after a timeout, up to
//! a bounded number of times; a name the vehicle does not have is simply
//! never answered (ArduPilot and PX4 stay silent), so it ends as absent.
//!
//! An I/O-free state machine like [`super::command`]; the hub drives it.
//! Depends on `mavlink` and [`super::transfer::Ids`].

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::PARAM_REQUEST_READ_DATA;

use super::frame::Msg;
use super::transfer::Ids;

/// One read of several parameters.
pub struct ParamRead {
    target: Ids,
    names: Vec<String>,
    values: Vec<Option<f32>>,
    timeout: Duration,
    retries: u32,
    sent: u32,
    deadline: Option<Duration>,
}

/// A parameter id as sent: at most 16 characters.
fn param_id(name: &str) -> mavlink::types::CharArray<16> {
    name.into()
}

impl ParamRead {
    pub fn new(target: Ids, names: &[&str], timeout: Duration, retries: u32) -> Self {
        ParamRead {
            target,
            names: names.iter().map(|n| n.to_string()).collect(),
            values: vec![None; names.len()],
            timeout,
            retries,
            sent: 0,
            deadline: None,
        }
    }

    fn requests(&mut self, now: Duration) -> Vec<Msg> {
        self.sent += 1;
        self.deadline = Some(now + self.timeout);
        self.names
            .iter()
            .zip(&self.values)
            .filter(|(_, v)| v.is_none())
            .map(|(n, _)| {
                Msg::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: self.target.system_id,
                    target_component: self.target.component_id,
                    param_id: param_id(n),
                })
            })
            .collect()
    }

    pub fn start(&mut self, now: Duration) -> Vec<Msg> {
        self.requests(now)
    }

    pub fn on_message(&mut self, header: &MavHeader, msg: &Msg, _now: Duration) -> Vec<Msg> {
        if header.system_id != u32::from(self.target.system_id) {
            return Vec::new();
        }
        if let Msg::PARAM_VALUE(p) = msg {
            let id = p.param_id.to_str().unwrap_or_default();
            for (n, v) in self.names.iter().zip(&mut self.values) {
                if n == id && p.param_value.is_finite() {
                    *v = Some(p.param_value);
                }
            }
        }
        if self.values.iter().all(Option::is_some) {
            self.deadline = None;
        }
        Vec::new()
    }

    pub fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
        if self.deadline.is_some_and(|d| now >= d) {
            if self.sent > self.retries {
                self.deadline = None;
                return Vec::new();
            }
            return self.requests(now);
        }
        Vec::new()
    }

    pub fn deadline(&self) -> Option<Duration> {
        self.deadline
    }

    /// Done: every value in, or no retry left.
    pub fn outcome(&self) -> Option<()> {
        (self.sent > 0 && self.deadline.is_none()).then_some(())
    }

    /// (name, value) for every name asked, `None` where none came.
    pub fn values(&self) -> Vec<(String, Option<f32>)> {
        self.names
            .iter()
            .cloned()
            .zip(self.values.iter().copied())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{MavParamType, PARAM_VALUE_DATA};

    fn value(name: &str, v: f32) -> Msg {
        Msg::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: v,
            param_count: 1,
            param_index: 0,
            param_id: param_id(name),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }
    fn from(sys: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(sys),
            component_id: 1,
            sequence: 0,
        }
    }

    #[test]
    fn asks_again_for_the_missing_names_only_and_ends_on_absence() {
        let t = Duration::from_millis;
        let mut r = ParamRead::new(Ids::new(2, 1), &["WPNAV_SPEED", "NO_SUCH"], t(500), 2);
        assert_eq!(r.start(t(0)).len(), 2);
        r.on_message(&from(3), &value("WPNAV_SPEED", 1.0), t(10));
        r.on_message(&from(2), &value("WPNAV_SPEED", 1000.0), t(10));
        assert!(r.on_tick(t(100)).is_empty());
        let again = r.on_tick(t(500));
        assert_eq!(again.len(), 1, "only the unanswered name");
        let Msg::PARAM_REQUEST_READ(q) = &again[0] else {
            panic!()
        };
        assert_eq!(q.param_id.to_str().unwrap(), "NO_SUCH");
        assert_eq!(r.on_tick(t(1000)).len(), 1);
        assert!(r.outcome().is_none());
        assert!(r.on_tick(t(1500)).is_empty());
        assert!(r.outcome().is_some(), "gave up after 2 retries");
        assert_eq!(
            r.values(),
            vec![
                ("WPNAV_SPEED".into(), Some(1000.0)),
                ("NO_SUCH".into(), None)
            ]
        );
    }

    #[test]
    fn finishes_as_soon_as_every_value_is_in() {
        let t = Duration::from_millis;
        let mut r = ParamRead::new(Ids::new(1, 1), &["A", "B"], t(500), 3);
        r.start(t(0));
        r.on_message(&from(1), &value("B", 2.0), t(1));
        assert!(r.outcome().is_none());
        r.on_message(&from(1), &value("A", 1.0), t(2));
        assert!(r.outcome().is_some());
        assert_eq!(r.deadline(), None);
    }
}
