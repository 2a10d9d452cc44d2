//! Telemetry stream scheduling, as ArduPilot does it: HEARTBEAT at 1 Hz from
//! boot and nothing else until a ground station asks, per message with
//! MAV_CMD_SET_MESSAGE_INTERVAL or per group with REQUEST_DATA_STREAM.
//! With `streams_on` every stream starts at its default rate instead (for
//! tools that never ask).
//!
//! Pure: which message ids are due when. Whether a due message can be sent
//! (LOCAL_POSITION_NED needs the EKF origin, HOME_POSITION a home) is the
//! vehicle's business.
// REQUEST_DATA_STREAM is deprecated in the XML but ArduPilot still serves it.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::MavDataStream;

/// HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE,
/// LOCAL_POSITION_NED, GLOBAL_POSITION_INT, MISSION_CURRENT,
/// GPS_GLOBAL_ORIGIN, VFR_HUD, HOME_POSITION, EXTENDED_SYS_STATE.
pub const STREAM_IDS: [u32; 12] = [0, 1, 2, 24, 30, 32, 33, 42, 49, 74, 242, 245];

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    default_us: u64,
    interval_us: u64,
    next_us: u64,
}

/// The schedule of one vehicle's streams.
#[derive(Debug, Clone)]
pub struct Streams {
    streams: Vec<Stream>,
}

/// The message ids ArduCopter groups under a REQUEST_DATA_STREAM stream id.
pub fn data_stream_ids(s: MavDataStream) -> &'static [u32] {
    match s {
        MavDataStream::MAV_DATA_STREAM_ALL => &[1, 2, 24, 30, 32, 33, 42, 74, 245],
        MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => &[1, 24, 42, 245],
        MavDataStream::MAV_DATA_STREAM_POSITION => &[32, 33],
        MavDataStream::MAV_DATA_STREAM_EXTRA1 => &[30],
        MavDataStream::MAV_DATA_STREAM_EXTRA2 => &[74],
        MavDataStream::MAV_DATA_STREAM_EXTRA3 => &[2],
        _ => &[],
    }
}

impl Streams {
    /// `telemetry_us`: the default interval of the position and status
    /// streams; `on`: start every stream at its default (else HEARTBEAT only).
    pub fn new(telemetry_us: u64, on: bool) -> Self {
        let streams = STREAM_IDS
            .iter()
            .map(|&id| {
                let default_us = match id {
                    0 | 2 | 42 | 242 | 245 => 1_000_000,
                    30 => 250_000,
                    49 => 0, // sent when the origin is set, and on request
                    _ => telemetry_us,
                };
                Stream {
                    id,
                    default_us,
                    interval_us: if on || id == 0 { default_us } else { 0 },
                    next_us: 0,
                }
            })
            .collect();
        Streams { streams }
    }

    pub fn known(id: u32) -> bool {
        STREAM_IDS.contains(&id)
    }

    /// The interval now (0 = off), None for a message this vehicle never streams.
    pub fn interval_us(&self, id: u32) -> Option<u64> {
        self.streams
            .iter()
            .find(|s| s.id == id)
            .map(|s| s.interval_us)
    }

    pub fn default_us(&self, id: u32) -> Option<u64> {
        self.streams
            .iter()
            .find(|s| s.id == id)
            .map(|s| s.default_us)
    }

    /// Sets the interval of `id` (0 = off); the first one goes out at once.
    pub fn set(&mut self, id: u32, interval_us: u64, now_us: u64) -> bool {
        match self.streams.iter_mut().find(|s| s.id == id) {
            Some(s) => {
                s.interval_us = interval_us;
                s.next_us = now_us;
                true
            }
            None => false,
        }
    }

    /// The ids due at `now_us`, in table order; keeps each stream's cadence
    /// and skips missed slots instead of bursting.
    pub fn due(&mut self, now_us: u64) -> Vec<u32> {
        let mut ids = Vec::new();
        for s in &mut self.streams {
            if s.interval_us == 0 || now_us < s.next_us {
                continue;
            }
            let mut next = s.next_us.saturating_add(s.interval_us);
            if next <= now_us {
                next = now_us.saturating_add(s.interval_us);
            }
            s.next_us = next;
            ids.push(s.id);
        }
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_heartbeat_until_asked() {
        let mut s = Streams::new(100_000, false);
        let mut seen = Vec::new();
        for t in (0..3_000_000).step_by(20_000) {
            seen.extend(s.due(t));
        }
        assert!(seen.iter().all(|&id| id == 0));
        assert_eq!(seen.len(), 3);
        assert!(s.set(33, 100_000, 3_000_000));
        assert_eq!(s.due(3_000_000), vec![0, 33]);
        assert!(!s.set(77, 1, 0));
    }

    #[test]
    fn streams_on_starts_everything_at_its_default() {
        let mut s = Streams::new(100_000, true);
        let ids = s.due(0);
        assert!(ids.contains(&33) && ids.contains(&32) && ids.contains(&1));
        assert!(!ids.contains(&49));
    }
}
