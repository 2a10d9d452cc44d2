//! Commands (COMMAND_LONG / COMMAND_INT) as an I/O-free state machine, and
//! helpers for the commands mavdock uses: arm/disarm, set mode (ArduPilot and
//! PX4 custom modes), takeoff, mission start, change speed, message interval.
//!
//! A COMMAND_ACK matches when it comes from the target and names the same
//! command (and, if it carries one, targets us). On timeout the command is
//! re-sent with `confirmation` incremented (COMMAND_LONG); IN_PROGRESS extends
//! the wait without re-sending. Depends on `mavlink` and [`super::transfer`].

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_INT_DATA, COMMAND_LONG_DATA, MavCmd, MavFrame, MavModeFlag, MavResult,
};

use super::frame::Msg;
use super::settings::CommandSettings;
use super::transfer::Ids;
use crate::exit::{self, Coded};

/// A command that did not succeed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("vehicle {system_id} refused {command:?}: {result:?}")]
    Refused {
        system_id: u8,
        command: MavCmd,
        result: MavResult,
    },
    #[error("vehicle {system_id} did not acknowledge {command:?} after {attempts} attempts")]
    Timeout {
        system_id: u8,
        command: MavCmd,
        attempts: u32,
    },
    #[error(
        "cannot send {command:?}: vehicle {system_id} is not known on any endpoint, or the link closed"
    )]
    NotConnected { system_id: u8, command: MavCmd },
    #[error("{command:?} to vehicle {system_id} cancelled")]
    Cancelled { system_id: u8, command: MavCmd },
    #[error("unknown flight mode {name:?} for {autopilot}; known: {known}")]
    UnknownMode {
        name: String,
        autopilot: &'static str,
        known: String,
    },
}

impl Coded for CommandError {
    fn exit_code(&self) -> u8 {
        match self {
            Self::Refused { .. } => exit::REJECTED,
            Self::Timeout { .. } | Self::NotConnected { .. } => exit::LINK,
            Self::Cancelled { .. } => exit::FAILURE,
            Self::UnknownMode { .. } => exit::BAD_INPUT,
        }
    }
}

/// A command to send, in either encoding.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandSpec {
    /// COMMAND_LONG with param1..7.
    Long { command: MavCmd, params: [f32; 7] },
    /// COMMAND_INT: param1..4, x/y (degE7 or as the frame says), z.
    Int {
        command: MavCmd,
        frame: MavFrame,
        params: [f32; 4],
        x: i32,
        y: i32,
        z: f32,
    },
}

impl CommandSpec {
    pub fn command(&self) -> MavCmd {
        match self {
            Self::Long { command, .. } | Self::Int { command, .. } => *command,
        }
    }

    fn to_msg(&self, target: Ids, confirmation: u8) -> Msg {
        match self {
            Self::Long { command, params } => Msg::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command: *command,
                target_system: target.system_id,
                target_component: target.component_id,
                confirmation,
            }),
            // COMMAND_INT has no confirmation field: re-sends are identical.
            Self::Int {
                command,
                frame,
                params,
                x,
                y,
                z,
            } => Msg::COMMAND_INT(COMMAND_INT_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                x: *x,
                y: *y,
                z: *z,
                command: *command,
                target_system: target.system_id,
                target_component: target.component_id,
                frame: *frame,
                current: 0,
                autocontinue: 0,
            }),
        }
    }
}

/// The accepted outcome (with the last progress value for IN_PROGRESS ones).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandOk {
    pub attempts: u32,
}

/// One command exchange.
pub struct CommandExchange {
    own: Ids,
    target: Ids,
    spec: CommandSpec,
    settings: CommandSettings,
    attempts: u32,
    /// Progress percentage reported by IN_PROGRESS acks.
    progress: Option<u8>,
    deadline: Option<Duration>,
    outcome: Option<Result<CommandOk, CommandError>>,
}

impl CommandExchange {
    pub fn new(own: Ids, target: Ids, spec: CommandSpec, settings: CommandSettings) -> Self {
        Self {
            own,
            target,
            spec,
            settings,
            attempts: 0,
            progress: None,
            deadline: None,
            outcome: None,
        }
    }

    fn send(&mut self, now: Duration) -> Vec<Msg> {
        let confirmation = self.attempts.min(255) as u8;
        self.attempts += 1;
        self.deadline = Some(now.saturating_add(crate::timing::secs(self.settings.ack_timeout_s)));
        vec![self.spec.to_msg(self.target, confirmation)]
    }

    pub fn start(&mut self, now: Duration) -> Vec<Msg> {
        self.send(now)
    }

    fn finish(&mut self, r: Result<CommandOk, CommandError>) {
        self.deadline = None;
        self.outcome = Some(r);
    }

    pub fn on_message(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> Vec<Msg> {
        if self.outcome.is_some() || !self.target.sent(header) {
            return Vec::new();
        }
        let Msg::COMMAND_ACK(a) = msg else {
            return Vec::new();
        };
        if a.command != self.spec.command() {
            return Vec::new();
        }
        // Old autopilots leave the target fields 0; newer ones address us.
        let addressed = (a.target_system == 0 && a.target_component == 0)
            || self.own.addressed_by(a.target_system, a.target_component);
        if !addressed {
            return Vec::new();
        }
        match a.result {
            MavResult::MAV_RESULT_ACCEPTED => self.finish(Ok(CommandOk {
                attempts: self.attempts,
            })),
            MavResult::MAV_RESULT_IN_PROGRESS => {
                self.progress = Some(a.progress);
                self.deadline = Some(
                    now.saturating_add(crate::timing::secs(self.settings.in_progress_timeout_s)),
                );
            }
            result => self.finish(Err(CommandError::Refused {
                system_id: self.target.system_id,
                command: self.spec.command(),
                result,
            })),
        }
        Vec::new()
    }

    pub fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
        match self.deadline {
            Some(d) if now >= d => {}
            _ => return Vec::new(),
        }
        if self.attempts > self.settings.retries {
            self.finish(Err(CommandError::Timeout {
                system_id: self.target.system_id,
                command: self.spec.command(),
                attempts: self.attempts,
            }));
            return Vec::new();
        }
        self.send(now)
    }

    /// Gives up without telling the vehicle (there is COMMAND_CANCEL, but
    /// few autopilots implement it).
    pub fn cancel(&mut self) {
        if self.outcome.is_none() {
            self.finish(Err(CommandError::Cancelled {
                system_id: self.target.system_id,
                command: self.spec.command(),
            }));
        }
    }

    pub fn deadline(&self) -> Option<Duration> {
        self.deadline
    }

    pub fn progress(&self) -> Option<u8> {
        self.progress
    }

    pub fn outcome(&self) -> Option<&Result<CommandOk, CommandError>> {
        self.outcome.as_ref()
    }

    pub fn take_outcome(&mut self) -> Option<Result<CommandOk, CommandError>> {
        self.outcome.take()
    }
}

fn long(command: MavCmd, params: [f32; 7]) -> CommandSpec {
    CommandSpec::Long { command, params }
}

/// MAV_CMD_COMPONENT_ARM_DISARM.
pub fn arm(armed: bool) -> CommandSpec {
    long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [f32::from(u8::from(armed)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// MAV_CMD_NAV_TAKEOFF to `alt_m` above home (ArduCopter: in GUIDED, armed).
pub fn takeoff(alt_m: f32) -> CommandSpec {
    long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, alt_m],
    )
}

/// MAV_CMD_MISSION_START from the first item to the last (p1 = p2 = 0, as
/// in the reference recording).
pub fn mission_start() -> CommandSpec {
    long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7])
}

/// MAV_CMD_DO_CHANGE_SPEED: ground speed in m/s, throttle unchanged.
pub fn change_speed(speed_mps: f32) -> CommandSpec {
    long(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1.0, speed_mps, -1.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// MAV_CMD_SET_MESSAGE_INTERVAL for message `id` at `rate_hz` (0 stops it).
pub fn message_interval(id: u32, rate_hz: f64) -> CommandSpec {
    let interval_us = if rate_hz > 0.0 {
        (1e6 / rate_hz) as f32
    } else {
        -1.0
    };
    long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// The autopilot family, for mode numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeFamily {
    ArduCopter,
    Px4,
}

/// ArduCopter custom mode numbers.
const ARDUCOPTER_MODES: [(&str, u32); 14] = [
    ("STABILIZE", 0),
    ("ACRO", 1),
    ("ALT_HOLD", 2),
    ("AUTO", 3),
    ("GUIDED", 4),
    ("LOITER", 5),
    ("RTL", 6),
    ("CIRCLE", 7),
    ("LAND", 9),
    ("DRIFT", 11),
    ("SPORT", 13),
    ("POSHOLD", 16),
    ("BRAKE", 17),
    ("SMART_RTL", 21),
];

/// PX4 modes as (name, main mode, sub mode); custom_mode =
/// main << 16 | sub << 24.
const PX4_MODES: [(&str, u32, u32); 11] = [
    ("MANUAL", 1, 0),
    ("ALTCTL", 2, 0),
    ("POSCTL", 3, 0),
    ("AUTO.READY", 4, 1),
    ("AUTO.TAKEOFF", 4, 2),
    ("AUTO.LOITER", 4, 3),
    ("AUTO.MISSION", 4, 4),
    ("AUTO.RTL", 4, 5),
    ("AUTO.LAND", 4, 6),
    ("OFFBOARD", 6, 0),
    ("STABILIZED", 7, 0),
];

fn px4_custom(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

/// The custom_mode number of a named mode.
pub fn mode_number(family: ModeFamily, name: &str) -> Result<u32, CommandError> {
    let upper = name.to_ascii_uppercase();
    let found = match family {
        ModeFamily::ArduCopter => ARDUCOPTER_MODES
            .iter()
            .find(|(n, _)| *n == upper)
            .map(|(_, v)| *v),
        ModeFamily::Px4 => PX4_MODES
            .iter()
            .find(|(n, _, _)| *n == upper)
            .map(|(_, m, s)| px4_custom(*m, *s)),
    };
    found.ok_or_else(|| {
        let (autopilot, known): (&str, Vec<&str>) = match family {
            ModeFamily::ArduCopter => {
                ("ArduCopter", ARDUCOPTER_MODES.iter().map(|m| m.0).collect())
            }
            ModeFamily::Px4 => ("PX4", PX4_MODES.iter().map(|m| m.0).collect()),
        };
        CommandError::UnknownMode {
            name: name.into(),
            autopilot,
            known: known.join(", "),
        }
    })
}

/// The name of a custom_mode number, if known.
pub fn mode_name(family: ModeFamily, custom_mode: u32) -> Option<&'static str> {
    match family {
        ModeFamily::ArduCopter => ARDUCOPTER_MODES
            .iter()
            .find(|(_, v)| *v == custom_mode)
            .map(|(n, _)| *n),
        ModeFamily::Px4 => PX4_MODES
            .iter()
            .find(|(_, m, s)| px4_custom(*m, *s) == custom_mode)
            .map(|(n, _, _)| *n),
    }
}

/// MAV_CMD_DO_SET_MODE with a custom mode number.
pub fn set_mode(custom_mode: u32) -> CommandSpec {
    // PX4 reads main/sub mode from param2/param3; ArduPilot reads param2.
    let main = ((custom_mode >> 16) & 0xFF) as f32;
    let sub = ((custom_mode >> 24) & 0xFF) as f32;
    let p2 = if custom_mode > 0xFFFF {
        main
    } else {
        custom_mode as f32
    };
    let p3 = if custom_mode > 0xFFFF { sub } else { 0.0 };
    long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [
            f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits()),
            p2,
            p3,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA;

    const GCS: Ids = Ids::new(255, 190);
    const VEH: Ids = Ids::new(3, 1);

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn hdr(ids: Ids) -> MavHeader {
        MavHeader {
            system_id: u32::from(ids.system_id),
            component_id: ids.component_id,
            sequence: 0,
        }
    }

    fn ack(command: MavCmd, result: MavResult) -> Msg {
        Msg::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 50,
            result_param2: 0,
            target_system: 255,
            target_component: 190,
        })
    }

    fn confirmations(out: &[Msg]) -> Vec<u8> {
        out.iter()
            .filter_map(|m| match m {
                Msg::COMMAND_LONG(c) => Some(c.confirmation),
                _ => None,
            })
            .collect()
    }

    fn settings() -> CommandSettings {
        CommandSettings {
            ack_timeout_s: 0.5,
            in_progress_timeout_s: 5.0,
            retries: 3,
        }
    }

    #[test]
    fn retries_increment_confirmation_then_time_out() {
        let mut c = CommandExchange::new(GCS, VEH, arm(true), settings());
        let mut conf = confirmations(&c.start(ms(0)));
        for t in [500, 1000, 1500, 2000] {
            conf.extend(confirmations(&c.on_tick(ms(t))));
        }
        assert_eq!(conf, vec![0, 1, 2, 3]);
        assert!(matches!(
            c.outcome(),
            Some(Err(CommandError::Timeout { attempts: 4, .. }))
        ));
    }

    #[test]
    fn ack_matching_by_command_and_target() {
        let cmd = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
        let mut c = CommandExchange::new(GCS, VEH, arm(true), settings());
        c.start(ms(0));
        // Wrong command, wrong sender, addressed to someone else: ignored.
        c.on_message(
            &hdr(VEH),
            &ack(MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED),
            ms(1),
        );
        c.on_message(
            &hdr(Ids::new(4, 1)),
            &ack(cmd, MavResult::MAV_RESULT_ACCEPTED),
            ms(2),
        );
        let mut other = ack(cmd, MavResult::MAV_RESULT_ACCEPTED);
        if let Msg::COMMAND_ACK(a) = &mut other {
            a.target_system = 254;
        }
        c.on_message(&hdr(VEH), &other, ms(3));
        assert!(c.outcome().is_none());
        c.on_message(&hdr(VEH), &ack(cmd, MavResult::MAV_RESULT_ACCEPTED), ms(4));
        assert_eq!(c.outcome(), Some(&Ok(CommandOk { attempts: 1 })));
    }

    #[test]
    fn in_progress_extends_the_wait_without_resending() {
        let cmd = MavCmd::MAV_CMD_NAV_TAKEOFF;
        let mut c = CommandExchange::new(GCS, VEH, takeoff(20.0), settings());
        c.start(ms(0));
        c.on_message(
            &hdr(VEH),
            &ack(cmd, MavResult::MAV_RESULT_IN_PROGRESS),
            ms(100),
        );
        assert_eq!(c.progress(), Some(50));
        assert!(
            c.on_tick(ms(4000)).is_empty(),
            "no re-send while in progress"
        );
        c.on_message(
            &hdr(VEH),
            &ack(cmd, MavResult::MAV_RESULT_ACCEPTED),
            ms(4500),
        );
        assert!(matches!(c.outcome(), Some(Ok(_))));
    }

    #[test]
    fn every_refusal_is_typed() {
        use MavResult::*;
        for r in [
            MAV_RESULT_TEMPORARILY_REJECTED,
            MAV_RESULT_DENIED,
            MAV_RESULT_UNSUPPORTED,
            MAV_RESULT_FAILED,
            MAV_RESULT_CANCELLED,
            MAV_RESULT_COMMAND_LONG_ONLY,
            MAV_RESULT_COMMAND_INT_ONLY,
            MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME,
            MAV_RESULT_NOT_IN_CONTROL,
        ] {
            let mut c = CommandExchange::new(GCS, VEH, mission_start(), settings());
            c.start(ms(0));
            c.on_message(&hdr(VEH), &ack(MavCmd::MAV_CMD_MISSION_START, r), ms(1));
            assert_eq!(
                c.outcome(),
                Some(&Err(CommandError::Refused {
                    system_id: 3,
                    command: MavCmd::MAV_CMD_MISSION_START,
                    result: r
                }))
            );
        }
    }

    #[test]
    fn modes_map_both_ways() {
        assert_eq!(mode_number(ModeFamily::ArduCopter, "guided").unwrap(), 4);
        assert_eq!(mode_name(ModeFamily::ArduCopter, 3), Some("AUTO"));
        let m = mode_number(ModeFamily::Px4, "AUTO.MISSION").unwrap();
        assert_eq!(m, (4 << 16) | (4 << 24));
        assert_eq!(mode_name(ModeFamily::Px4, m), Some("AUTO.MISSION"));
        let e = mode_number(ModeFamily::ArduCopter, "WARP")
            .unwrap_err()
            .to_string();
        assert!(e.contains("WARP") && e.contains("GUIDED"), "{e}");
        match set_mode(m) {
            CommandSpec::Long { params, .. } => assert_eq!((params[1], params[2]), (4.0, 4.0)),
            _ => unreachable!(),
        }
        match set_mode(4) {
            CommandSpec::Long { params, .. } => assert_eq!((params[0], params[1]), (1.0, 4.0)),
            _ => unreachable!(),
        }
    }

    #[test]
    fn command_int_is_encoded_with_its_frame() {
        let spec = CommandSpec::Int {
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            params: [-1.0, 1.0, 0.0, f32::NAN],
            x: 473_977_000,
            y: 85_455_000,
            z: 20.0,
        };
        let mut c = CommandExchange::new(GCS, VEH, spec, settings());
        match &c.start(ms(0))[0] {
            Msg::COMMAND_INT(ci) => {
                assert_eq!((ci.x, ci.target_system), (473_977_000, 3));
            }
            other => panic!("{other:?}"),
        }
    }
}
