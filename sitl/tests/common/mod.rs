//! A minimal ground-station client for the SITL tests, written here on
//! purpose (not shared with mavdock): loopback UDP, sysid 255 / compid 190.
#![allow(dead_code, deprecated)]

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkReader};
use tokio::net::UdpSocket;

/// COMMAND_LONG `cmd` with params `p` to system 1, component 1.
pub fn command_long(cmd: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

pub struct Gcs {
    pub sock: UdpSocket,
    pub to: SocketAddr,
    pub sysid: u8,
    seq: u8,
}

impl Gcs {
    pub async fn new(to: SocketAddr) -> Gcs {
        Self::with_id(to, 255).await
    }

    pub async fn with_id(to: SocketAddr, sysid: u8) -> Gcs {
        let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        Gcs {
            sock,
            to,
            sysid,
            seq: 0,
        }
    }

    /// Drops everything already received. A test that paused reading (while
    /// the vehicles stream at a high speed-up) has a full socket buffer, in
    /// which the reply to its next request would be lost.
    pub fn drain(&self) {
        let mut buf = [0u8; 2048];
        while self.sock.try_recv_from(&mut buf).is_ok() {}
    }

    /// Sends `msg` after draining stale input, so replies find room.
    pub async fn send(&mut self, msg: &MavMessage) {
        self.drain();
        let mut buf = Vec::new();
        let h = MavHeader {
            system_id: u32::from(self.sysid),
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        mavlink::write_v2_msg(&mut buf, h, msg).unwrap();
        self.sock.send_to(&buf, self.to).await.unwrap();
    }

    /// Sends a MAVLink 1 frame (the vehicle must accept v1 in).
    pub async fn send_v1(&mut self, msg: &MavMessage) {
        let mut buf = Vec::new();
        let h = MavHeader {
            system_id: u32::from(self.sysid),
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        mavlink::write_v1_msg(&mut buf, h, msg).unwrap();
        self.sock.send_to(&buf, self.to).await.unwrap();
    }

    pub async fn heartbeat(&mut self) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
        .await;
    }

    /// Next message (any), with its header, or None after `wall` of silence.
    pub async fn recv(&self, wall: Duration) -> Option<(MavHeader, MavMessage)> {
        let mut buf = [0u8; 2048];
        let deadline = tokio::time::Instant::now() + wall;
        loop {
            let r = tokio::time::timeout_at(deadline, self.sock.recv_from(&mut buf))
                .await
                .ok()?;
            let Ok((n, _)) = r else { continue };
            let mut rd = MavlinkReader::new(&buf[..n]);
            if let Ok((h, m)) = rd.read_any_message::<MavMessage>() {
                return Some((h, m));
            }
        }
    }

    /// Waits (up to `wall`) for the first message `f` maps to Some.
    pub async fn expect<T>(
        &self,
        wall: Duration,
        mut f: impl FnMut(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        let deadline = tokio::time::Instant::now() + wall;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            let (_, m) = self.recv(left).await?;
            if let Some(t) = f(&m) {
                return Some(t);
            }
        }
    }

    pub async fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> Option<MavResult> {
        self.send(&command_long(cmd, p)).await;
        self.expect(Duration::from_secs(3), |m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
            _ => None,
        })
        .await
    }
}

pub fn count(n: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    })
}

pub fn item_int(
    seq: u16,
    cmd: MavCmd,
    frame: MavFrame,
    p: [f32; 4],
    x: i32,
    y: i32,
    z: f32,
) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        x,
        y,
        z,
        seq,
        command: cmd,
        target_system: 1,
        target_component: 1,
        frame,
        current: 0,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

pub fn request_int(seq: u16) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

pub fn mission_ack(m: &MavMessage) -> Option<MavMissionResult> {
    match m {
        MavMessage::MISSION_ACK(a) => Some(a.mavtype),
        _ => None,
    }
}

pub fn mission_request(m: &MavMessage) -> Option<u16> {
    match m {
        MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
        MavMessage::MISSION_REQUEST(r) => Some(r.seq),
        _ => None,
    }
}
