//! `LinkSettings`: everything the MAVLink layer needs from the configuration
//! (the `[link]` section), with defaults, documented units and validation.
//!
//! Depends on serde and the link's own error/endpoint types.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::endpoint::EndpointSpec;
use super::frame::Msg;
use crate::exit::{self, Coded};
use mavlink::Message;

/// An invalid `[link]` setting.
#[derive(Debug, thiserror::Error)]
#[error("link.{field}: {detail}")]
pub struct SettingsError {
    pub field: String,
    pub detail: String,
}

impl Coded for SettingsError {
    fn exit_code(&self) -> u8 {
        exit::BAD_INPUT
    }
}

/// Mission transfer timing, with QGroundControl-like defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionTransferSettings {
    /// Seconds to wait for the vehicle's next message during an upload (a
    /// request or the final ACK) before re-sending what we sent last
    /// (QGroundControl: 1.5 s).
    pub ack_timeout_s: f64,
    /// Seconds to wait for one item during a download before requesting it
    /// again (QGroundControl: 0.25 s).
    pub item_timeout_s: f64,
    /// Re-sends without progress before giving up (QGroundControl: 5).
    pub retries: u32,
    /// Whole-upload attempts when the vehicle cancels the transfer (its own
    /// timeout, e.g. ArduPilot's 8 s) or a lost final ACK cannot be
    /// confirmed by downloading the mission. 1 = no second attempt.
    pub upload_attempts: u32,
    /// Re-send after a timeout measured from the link's round trip
    /// (smoothed round trip + 4 deviations, at least 20 ms, times 1 + the
    /// unanswered re-sends, at most the fixed timeouts above) instead of
    /// the fixed timeouts. Giving up still waits the fixed budget: no
    /// answer for (retries + 1) fixed timeouts.
    pub adaptive_timeouts: bool,
}

impl Default for MissionTransferSettings {
    fn default() -> Self {
        Self {
            ack_timeout_s: 1.5,
            item_timeout_s: 0.25,
            retries: 5,
            upload_attempts: 3,
            adaptive_timeouts: true,
        }
    }
}

impl MissionTransferSettings {
    pub fn ack_timeout(&self) -> Duration {
        crate::timing::secs(self.ack_timeout_s)
    }
    pub fn item_timeout(&self) -> Duration {
        crate::timing::secs(self.item_timeout_s)
    }
}

/// Command (COMMAND_LONG/COMMAND_INT) timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandSettings {
    /// Seconds to wait for COMMAND_ACK before re-sending (MAVSDK: 0.5 s).
    pub ack_timeout_s: f64,
    /// Seconds to wait after an IN_PROGRESS ack for the next ack.
    pub in_progress_timeout_s: f64,
    /// Re-sends (confirmation 1, 2, ...) before giving up (MAVSDK: 3).
    pub retries: u32,
}

impl Default for CommandSettings {
    fn default() -> Self {
        Self {
            ack_timeout_s: 0.5,
            in_progress_timeout_s: 5.0,
            retries: 3,
        }
    }
}

/// What a flight needs from every vehicle, requested on its first
/// HEARTBEAT (message name, Hz): positions, the GPS fix, the health bits
/// (pre-arm), the landed state, the UTC clock, home and the EKF origin.
pub const STANDARD_RATES_HZ: [(&str, f64); 8] = [
    ("GLOBAL_POSITION_INT", 10.0),
    ("LOCAL_POSITION_NED", 10.0),
    ("GPS_RAW_INT", 2.0),
    ("SYS_STATUS", 1.0),
    ("EXTENDED_SYS_STATE", 1.0),
    ("SYSTEM_TIME", 2.0),
    ("HOME_POSITION", 0.5),
    ("GPS_GLOBAL_ORIGIN", 0.5),
];

/// The `[link]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkSettings {
    /// Connection strings: `udpin:HOST:PORT`, `udpout:HOST:PORT`,
    /// `tcpout:HOST:PORT`, `tcpin:HOST:PORT`, `serial:DEVICE:BAUD`.
    pub endpoints: Vec<String>,
    /// Our MAVLink system id (ground stations use 255).
    pub system_id: u8,
    /// Our component id (190 = MAV_COMP_ID_MISSIONPLANNER).
    pub component_id: u8,
    /// Seconds between our HEARTBEATs to every endpoint.
    pub heartbeat_period_s: f64,
    /// Seconds of silence after which a vehicle is reported as lost.
    pub stale_after_s: f64,
    /// Messages to request from each vehicle (SET_MESSAGE_INTERVAL), by
    /// MAVLink name, in Hz: added to [`STANDARD_RATES_HZ`] (a rate given
    /// here replaces the standard one; 0 stops it).
    pub message_rates_hz: BTreeMap<String, f64>,
    /// Optional MAVLink 2 signing secret, 64 hex digits. When set, outgoing
    /// frames are signed and unsigned or wrongly signed frames are dropped.
    pub signing_key: Option<String>,
    /// Signature link id of our outgoing frames.
    pub signing_link_id: u8,
    pub mission: MissionTransferSettings,
    pub command: CommandSettings,
}

impl Default for LinkSettings {
    fn default() -> Self {
        Self {
            endpoints: vec!["udpin:127.0.0.1:14550".into()],
            system_id: 255,
            component_id: 190,
            heartbeat_period_s: 1.0,
            stale_after_s: 3.0,
            message_rates_hz: BTreeMap::new(),
            signing_key: None,
            signing_link_id: 0,
            mission: MissionTransferSettings::default(),
            command: CommandSettings::default(),
        }
    }
}

fn positive(field: &str, v: f64) -> Result<(), SettingsError> {
    crate::timing::checked_secs(field, v, false)
        .map(|_| ())
        .map_err(|_| SettingsError {
            field: field.into(),
            detail: if v > crate::timing::MAX_SECS {
                format!(
                    "must be at most {:e} seconds, got {v:e}",
                    crate::timing::MAX_SECS
                )
            } else {
                format!("must be > 0 seconds, got {}", crate::num::show(v))
            },
        })
}

impl LinkSettings {
    /// Checks every field; the first problem names the field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        for (i, e) in self.endpoints.iter().enumerate() {
            EndpointSpec::parse(e).map_err(|err| SettingsError {
                field: format!("endpoints[{i}]"),
                detail: err.to_string(),
            })?;
        }
        if self.system_id == 0 {
            return Err(SettingsError {
                field: "system_id".into(),
                detail: "must be 1..=255 (0 is broadcast), got 0".into(),
            });
        }
        positive("heartbeat_period_s", self.heartbeat_period_s)?;
        positive("stale_after_s", self.stale_after_s)?;
        positive("mission.ack_timeout_s", self.mission.ack_timeout_s)?;
        positive("mission.item_timeout_s", self.mission.item_timeout_s)?;
        positive("command.ack_timeout_s", self.command.ack_timeout_s)?;
        if self.mission.upload_attempts == 0 {
            return Err(SettingsError {
                field: "mission.upload_attempts".into(),
                detail: "must be >= 1, got 0".into(),
            });
        }
        positive(
            "command.in_progress_timeout_s",
            self.command.in_progress_timeout_s,
        )?;
        for (name, hz) in &self.message_rates_hz {
            if Msg::message_id_from_name(name).is_none() {
                return Err(SettingsError {
                    field: format!("message_rates_hz.{name}"),
                    detail: "not a MAVLink message name of the ardupilotmega dialect".into(),
                });
            }
            if !(hz.is_finite() && *hz >= 0.0) {
                return Err(SettingsError {
                    field: format!("message_rates_hz.{name}"),
                    detail: format!("must be >= 0 Hz (0 stops it), got {hz}"),
                });
            }
        }
        if let Some(key) = &self.signing_key {
            super::signing::parse_key(key).map_err(|e| SettingsError {
                field: "signing_key".into(),
                detail: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// The parsed signing key, if one is set (call after [`Self::validate`]).
    pub fn signing_key_bytes(&self) -> Result<Option<[u8; 32]>, SettingsError> {
        self.signing_key
            .as_deref()
            .map(super::signing::parse_key)
            .transpose()
            .map_err(|e| SettingsError {
                field: "signing_key".into(),
                detail: e.to_string(),
            })
    }

    /// The streams to keep flowing, (message id, Hz): the standard set
    /// with the configured rates laid over it (call after [`Self::validate`]).
    pub fn wanted_streams(&self) -> Vec<(u32, f64)> {
        let mut rates: BTreeMap<&str, f64> = STANDARD_RATES_HZ.iter().copied().collect();
        for (name, hz) in &self.message_rates_hz {
            rates.insert(name, *hz);
        }
        rates
            .into_iter()
            .filter_map(|(name, hz)| Msg::message_id_from_name(name).map(|id| (id, hz)))
            .collect()
    }

    pub fn stale_after(&self) -> Duration {
        crate::timing::secs(self.stale_after_s)
    }
    pub fn heartbeat_period(&self) -> Duration {
        crate::timing::secs(self.heartbeat_period_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_qgc_like() {
        let s = LinkSettings::default();
        s.validate().unwrap();
        assert_eq!((s.system_id, s.component_id), (255, 190));
        assert_eq!(s.mission.ack_timeout_s, 1.5);
        assert_eq!(s.mission.retries, 5);
    }

    #[test]
    fn configured_rates_are_laid_over_the_standard_streams() {
        let mut s = LinkSettings::default();
        let ids = |s: &LinkSettings| s.wanted_streams();
        assert_eq!(ids(&s).len(), STANDARD_RATES_HZ.len());
        assert!(
            ids(&s).contains(&(2, 2.0)),
            "SYSTEM_TIME is always asked for"
        );
        s.message_rates_hz.insert("SYSTEM_TIME".into(), 5.0);
        s.message_rates_hz.insert("ATTITUDE".into(), 4.0);
        s.message_rates_hz.insert("GPS_RAW_INT".into(), 0.0);
        let w = ids(&s);
        assert!(w.contains(&(2, 5.0)));
        assert!(w.contains(&(30, 4.0)));
        assert!(
            w.contains(&(24, 0.0)),
            "0 = stop, kept for the keeper to skip"
        );
        assert_eq!(w.len(), STANDARD_RATES_HZ.len() + 1);
    }

    #[test]
    fn toml_with_partial_fields_fills_defaults_and_rejects_unknown() {
        let s: LinkSettings = toml::from_str(
            "endpoints = [\"udpin:0.0.0.0:14550\", \"tcpout:127.0.0.1:5760\"]\n\
             stale_after_s = 5\n[mission]\nretries = 8\n",
        )
        .unwrap();
        s.validate().unwrap();
        assert_eq!(s.stale_after_s, 5.0);
        assert_eq!(s.mission.retries, 8);
        assert_eq!(s.mission.ack_timeout_s, 1.5);
        assert!(toml::from_str::<LinkSettings>("stale_after = 5").is_err());
    }

    #[test]
    fn validation_names_the_field() {
        let mut s = LinkSettings {
            stale_after_s: -3.0,
            ..Default::default()
        };
        let e = s.validate().unwrap_err().to_string();
        assert_eq!(e, "link.stale_after_s: must be > 0 seconds, got -3");
        s.stale_after_s = 3.0;
        s.endpoints = vec!["udp:foo".into()];
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .starts_with("link.endpoints[0]")
        );
        s.endpoints.clear();
        s.message_rates_hz.insert("NOT_A_MESSAGE".into(), 1.0);
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("NOT_A_MESSAGE")
        );
        s.message_rates_hz.clear();
        s.signing_key = Some("zz".into());
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .starts_with("link.signing_key")
        );
    }
}
