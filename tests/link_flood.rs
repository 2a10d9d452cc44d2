//! A flood of HEARTBEATs from thousands of source addresses at a listening
//! `udpin:` costs bounded memory and CPU and is not amplified: the hub's
//! broadcasts (its 1 Hz heartbeat) go to at most `MAX_UDP_PEERS` recent
//! peers, not to every address ever heard (issue 15, item 4: 200,000
//! sources left the process above one core, sending ~70,000 datagrams/s).
//! Bounded: 4,000 sources, then 2 s of measurement, on 127.0.0.1 only.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use mavdock::link::frame::encode_with_header;
use mavdock::link::peers::MAX_UDP_PEERS;
use mavdock::link::{Hub, LinkSettings, Msg};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkVersion};

fn heartbeat(sysid: u8, seq: u8) -> Vec<u8> {
    encode_with_header(
        MavHeader {
            system_id: u32::from(sysid),
            component_id: 1,
            sequence: seq,
        },
        MavlinkVersion::V2,
        &Msg::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        }),
    )
}

fn cpu_s() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct it is given.
    unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut u);
        let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
        t(u.ru_utime) + t(u.ru_stime)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_sources_is_bounded_and_not_amplified() {
    let hub = Hub::open(LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        heartbeat_period_s: 0.1,
        ..LinkSettings::default()
    })
    .await
    .expect("hub");
    let to = hub.local_addr(0).expect("bound");
    // The real vehicle first; it keeps talking.
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle.set_nonblocking(true).unwrap();
    vehicle.send_to(&heartbeat(1, 0), to).unwrap();
    // 200 sources that stay open (so their share of broadcasts can be
    // counted), then 3,800 that send once and close.
    let kept: Vec<UdpSocket> = (0..200)
        .map(|_| {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            s.set_nonblocking(true).unwrap();
            s
        })
        .collect();
    for (k, s) in kept.iter().enumerate() {
        s.send_to(&heartbeat(2 + (k % 200) as u8, 0), to).unwrap();
    }
    for k in 0..3_800u32 {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        let _ = s.send_to(&heartbeat(2 + (k % 250) as u8, k as u8), to);
        if k % 500 == 0 {
            vehicle.send_to(&heartbeat(1, k as u8), to).unwrap();
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    vehicle.send_to(&heartbeat(1, 1), to).unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Drain what arrived during the flood, then count 2 s of broadcasts.
    let mut buf = [0u8; 512];
    for s in &kept {
        while s.recv_from(&mut buf).is_ok() {}
    }
    let (cpu0, t0) = (cpu_s(), Instant::now());
    let mut to_kept = 0u64;
    let mut to_vehicle = 0u64;
    while t0.elapsed() < Duration::from_secs(2) {
        while vehicle.recv_from(&mut buf).is_ok() {
            to_vehicle += 1;
        }
        for s in &kept {
            while s.recv_from(&mut buf).is_ok() {
                to_kept += 1;
            }
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let cpu = cpu_s() - cpu0;
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "after the flood: {to_vehicle} heartbeats to the vehicle, {to_kept} to 200 flood sources in {secs:.1} s; process CPU {cpu:.2} s"
    );
    // 20 heartbeats in 2 s at 10 Hz: the vehicle gets (nearly) all of them.
    assert!(to_vehicle >= 10, "the vehicle was pushed out: {to_vehicle}");
    // At most MAX_UDP_PEERS destinations per heartbeat, 10 per second.
    let cap = (MAX_UDP_PEERS as f64 * 10.0 * secs * 1.2) as u64;
    assert!(
        to_kept <= cap,
        "{to_kept} datagrams to flood sources > {cap}"
    );
    // Bounded CPU: the hub idles between heartbeats (it used to take more
    // than a core sending to every address ever heard).
    assert!(cpu < 0.5 * secs, "CPU {cpu:.2} s in {secs:.1} s");
}
