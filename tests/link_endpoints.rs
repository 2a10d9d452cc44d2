//! Endpoints over loopback: one `udpin` socket shared by several vehicles
//! routes each reply to the sender of that system id; `udpout`, `tcpout` and
//! `tcpin` carry frames both ways; silent vehicles are reported lost.

use std::time::Duration;

use mavdock::link::frame::{Encoder, FrameSplitter, Pulled};
use mavdock::link::{Hub, LinkSettings, Msg};
use mavlink::dialects::ardupilotmega::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};

fn heartbeat() -> Msg {
    Msg::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

fn ping(n: u32) -> Msg {
    Msg::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec: u64::from(n),
        time_boot_ms: n,
    })
}

fn settings(endpoint: String) -> LinkSettings {
    LinkSettings {
        endpoints: vec![endpoint],
        heartbeat_period_s: 0.05,
        stale_after_s: 0.3,
        ..LinkSettings::default()
    }
}

/// Collects decoded messages from a UDP socket for `wait`.
async fn drain(sock: &UdpSocket, wait: Duration) -> Vec<Msg> {
    let mut out = Vec::new();
    let mut buf = vec![0u8; 4096];
    let end = tokio::time::Instant::now() + wait;
    while let Ok(Ok((n, _))) = tokio::time::timeout_at(end, sock.recv_from(&mut buf)).await {
        let mut sp = FrameSplitter::new();
        sp.push(&buf[..n]);
        while let Pulled::Frame(slot) = sp.pull() {
            out.push(slot.decode().unwrap());
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpin_routes_replies_to_each_system_ids_own_address() {
    let hub = Hub::open(settings("udpin:127.0.0.1:0".into()))
        .await
        .unwrap();
    let addr = hub.local_addr(0).unwrap();
    let mut vehicles = Vec::new();
    for sys in 1..=3u8 {
        let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut enc = Encoder::new(sys, 1, None);
        s.send_to(enc.encode(&heartbeat()).raw_bytes(), addr)
            .await
            .unwrap();
        vehicles.push(s);
    }
    for sys in 1..=3u8 {
        hub.wait_for_vehicle(sys, Duration::from_secs(5))
            .await
            .unwrap();
    }
    for sys in 1..=3u8 {
        assert!(hub.send_to(sys, &ping(u32::from(sys) * 100)).await);
    }
    assert!(!hub.send_to(9, &ping(9)).await, "unknown vehicle");
    for (i, s) in vehicles.iter().enumerate() {
        let got = drain(s, Duration::from_millis(300)).await;
        let pings: Vec<u32> = got
            .iter()
            .filter_map(|m| match m {
                Msg::SYSTEM_TIME(t) => Some(t.time_boot_ms),
                _ => None,
            })
            .collect();
        assert_eq!(
            pings,
            vec![(i as u32 + 1) * 100],
            "vehicle {} gets only its own",
            i + 1
        );
        assert!(
            got.iter()
                .any(|m| matches!(m, Msg::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_GCS)),
            "every vehicle hears our heartbeat"
        );
    }
    // Nobody talks any more: all three go stale.
    tokio::time::sleep(Duration::from_millis(400)).await;
    let view = hub.fleet_view();
    assert_eq!(view.len(), 3);
    assert!(view.iter().all(|v| v.lost));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpout_sends_first_and_hears_the_answer() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hub = Hub::open(settings(format!(
        "udpout:{}",
        vehicle.local_addr().unwrap()
    )))
    .await
    .unwrap();
    // Our heartbeat reaches the vehicle without it having spoken first.
    let mut buf = vec![0u8; 2048];
    let (n, from) = tokio::time::timeout(Duration::from_secs(5), vehicle.recv_from(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let mut sp = FrameSplitter::new();
    sp.push(&buf[..n]);
    assert!(matches!(sp.pull(), Pulled::Frame(_)));
    let mut enc = Encoder::new(4, 1, None);
    vehicle
        .send_to(enc.encode(&heartbeat()).raw_bytes(), from)
        .await
        .unwrap();
    hub.wait_for_vehicle(4, Duration::from_secs(5))
        .await
        .unwrap();
}

async fn stream_exchange(mut stream: TcpStream, hub: &Hub, sys: u8) {
    let mut enc = Encoder::new(sys, 1, None);
    // Split one frame across two writes to exercise stream reassembly.
    let frame = enc.encode(&heartbeat());
    let bytes = frame.raw_bytes();
    stream.write_all(&bytes[..5]).await.unwrap();
    stream.flush().await.unwrap();
    tokio::time::sleep(Duration::from_millis(20)).await;
    stream.write_all(&bytes[5..]).await.unwrap();
    hub.wait_for_vehicle(sys, Duration::from_secs(5))
        .await
        .unwrap();
    assert!(hub.send_to(sys, &ping(77)).await);
    let mut sp = FrameSplitter::new();
    let mut buf = vec![0u8; 2048];
    let end = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        let n = tokio::time::timeout_at(end, stream.read(&mut buf))
            .await
            .expect("ping arrives")
            .unwrap();
        sp.push(&buf[..n]);
        while let Pulled::Frame(slot) = sp.pull() {
            if let Ok(Msg::SYSTEM_TIME(t)) = slot.decode() {
                assert_eq!(t.time_boot_ms, 77);
                return;
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcpout_and_tcpin_carry_frames_both_ways() {
    // tcpout: the vehicle listens, the hub connects.
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let hub = Hub::open(settings(format!(
        "tcpout:{}",
        listener.local_addr().unwrap()
    )))
    .await
    .unwrap();
    let (stream, _) = listener.accept().await.unwrap();
    stream_exchange(stream, &hub, 5).await;

    // tcpin: the hub listens, the vehicle connects.
    let hub = Hub::open(settings("tcpin:127.0.0.1:0".into()))
        .await
        .unwrap();
    let stream = TcpStream::connect(hub.local_addr(0).unwrap())
        .await
        .unwrap();
    stream_exchange(stream, &hub, 6).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_endpoint_is_a_clear_error() {
    let e = Hub::open(settings("udp:127.0.0.1:1".into()))
        .await
        .err()
        .unwrap();
    assert!(e.to_string().contains("no known scheme"), "{e}");
    let e = Hub::open(settings("serial:/nonexistent/tty:57600".into()))
        .await
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("cannot open serial:/nonexistent/tty:57600"),
        "{e}"
    );
}
