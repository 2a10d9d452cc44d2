//! MAVLink 2 signing over loopback UDP: with a key set, a signed vehicle is
//! heard and answered with signed frames (a command round trip works), while
//! unsigned and wrongly signed vehicles are dropped and counted.

use std::time::Duration;

use mavdock::link::command::arm;
use mavdock::link::frame::{Encoder, FrameSplitter, Pulled};
use mavdock::link::signing::{Signer, Verifier, parse_key};
use mavdock::link::{Hub, LinkSettings, Msg};
use mavlink::dialects::ardupilotmega::*;
use tokio::net::UdpSocket;

const KEY: &str = "5b9d2a3c0f41e8d7a6b5c4d3e2f1a0b9c8d7e6f5a4b3c2d1e0f9a8b7c6d5e4f3";

fn heartbeat() -> Msg {
    Msg::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 4,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn signed_exchange_works_and_unsigned_frames_are_rejected() {
    let key = parse_key(KEY).unwrap();
    let settings = LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        signing_key: Some(KEY.into()),
        heartbeat_period_s: 0.05,
        ..LinkSettings::default()
    };
    let hub = Hub::open(settings).await.unwrap();
    let hub_addr = hub.local_addr(0).unwrap();

    let signed = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let unsigned = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let wrong = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut enc_signed = Encoder::new(1, 1, Some(Signer::new(key, 1)));
    let mut enc_unsigned = Encoder::new(2, 1, None);
    let mut enc_wrong = Encoder::new(3, 1, Some(Signer::new([9u8; 32], 1)));
    for _ in 0..3 {
        signed
            .send_to(enc_signed.encode(&heartbeat()).raw_bytes(), hub_addr)
            .await
            .unwrap();
        unsigned
            .send_to(enc_unsigned.encode(&heartbeat()).raw_bytes(), hub_addr)
            .await
            .unwrap();
        wrong
            .send_to(enc_wrong.encode(&heartbeat()).raw_bytes(), hub_addr)
            .await
            .unwrap();
    }
    hub.wait_for_vehicle(1, Duration::from_secs(5))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(hub.vehicle(2).is_none(), "unsigned vehicle must be dropped");
    assert!(
        hub.vehicle(3).is_none(),
        "wrongly signed vehicle must be dropped"
    );
    assert_eq!(hub.signing_dropped(), (3, 3));

    // The signed vehicle answers the hub's command with a signed ACK; every
    // frame it gets from the hub must verify with the key.
    let verifier = Verifier::new(key);
    let vehicle = tokio::spawn(async move {
        let mut buf = vec![0u8; 2048];
        let mut split = FrameSplitter::new();
        let mut verified = 0;
        loop {
            let (n, from) = signed.recv_from(&mut buf).await.unwrap();
            split.push(&buf[..n]);
            let mut replies = Vec::new();
            while let Pulled::Frame(slot) = split.pull() {
                verifier.check(slot.v2()).expect("hub frames are signed");
                verified += 1;
                if let Ok(Msg::COMMAND_LONG(c)) = slot.decode() {
                    replies.push(Msg::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                        progress: 0,
                        result_param2: 0,
                        target_system: 255,
                        target_component: 190,
                    }));
                }
            }
            split.discard_partial();
            if let Some(r) = replies.first() {
                signed
                    .send_to(enc_signed.encode(r).raw_bytes(), from)
                    .await
                    .unwrap();
                return verified;
            }
        }
    });
    let ok = hub
        .command(1, arm(true))
        .await
        .expect("signed command round trip");
    assert_eq!(ok.attempts, 1);
    let verified = vehicle.await.unwrap();
    assert!(verified >= 1);
}
