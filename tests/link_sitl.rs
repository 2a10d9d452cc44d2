//! The link layer against the SITL (an independent vehicle implementation)
//! over loopback UDP: 100-item missions to 1 and to 20 vehicles through one
//! `udpin` socket at 0 %, 10 % and 30 % packet loss each way, each verified
//! by download; and a vehicle that stops answering mid-upload gives a clear
//! timeout error; a vehicle-side abort whose cancel is lost is retried.

use std::time::Duration;

use mavdock::link::settings::MissionTransferSettings;
use mavdock::link::{Hub, LinkSettings, MissionError, Progress, UploadOptions};
use mavdock::mission::{Mission, MissionItem};
use mavdock_sitl::{Fleet, FleetConfig, LinkFaults};
use tokio::sync::watch;

const ITEMS: usize = 100;

fn settings(mission: MissionTransferSettings) -> LinkSettings {
    LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        heartbeat_period_s: 0.2,
        stale_after_s: 0.5,
        message_rates_hz: [("GLOBAL_POSITION_INT".to_string(), 4.0)]
            .into_iter()
            .collect(),
        mission,
        ..LinkSettings::default()
    }
}

/// Timeouts scaled for the SITL's speed-up; generous retries for 30 % loss.
fn lossy_transfer() -> MissionTransferSettings {
    // At speed-up 20 the vehicle re-requests every 50 ms of wall time and
    // aborts after 400 ms without progress.
    MissionTransferSettings {
        ack_timeout_s: 0.05,
        item_timeout_s: 0.02,
        retries: 60,
        upload_attempts: 3,
        adaptive_timeouts: true,
    }
}

fn mission(origin_lat: f64, origin_lon: f64) -> Mission {
    Mission {
        home: None,
        items: (0..ITEMS)
            .map(|i| {
                MissionItem::waypoint(
                    origin_lat + (i as f64) * 2e-6,
                    origin_lon - (i as f64) * 1e-6,
                    10.0 + (i % 7) as f32,
                )
            })
            .collect(),
    }
}

async fn start(
    n: usize,
    loss: f64,
    seed: u64,
    transfer: MissionTransferSettings,
) -> (Hub, Fleet, Mission) {
    let hub = Hub::open(settings(transfer)).await.expect("hub");
    let mut cfg = FleetConfig::grid(n, 5.0).simplified();
    cfg.gcs = hub.local_addr(0);
    cfg.speedup = 20.0;
    cfg.seed = seed;
    cfg.telemetry_hz = 1.0;
    // Nothing here flies: a coarse physics step keeps 20 vehicles at 20x
    // cheap on a shared 2-core machine.
    cfg.physics_hz = 10.0;
    cfg.faults = LinkFaults {
        loss,
        ..LinkFaults::default()
    };
    let origin = cfg.origin;
    let fleet = Fleet::start(cfg).await.expect("sitl");
    for v in 1..=n as u8 {
        hub.wait_for_vehicle(v, Duration::from_secs(10))
            .await
            .unwrap_or_else(|e| panic!("vehicle {v}: {e}"));
    }
    (hub, fleet, mission(origin.lat_deg, origin.lon_deg))
}

async fn upload_to_all(n: usize, loss: f64, seed: u64) {
    let (hub, fleet, mission) = start(n, loss, seed, lossy_transfer()).await;
    let opts = UploadOptions {
        verify: true,
        ..UploadOptions::default()
    };
    let jobs = (1..=n as u8).map(|v| (v, mission.clone())).collect();
    let run = hub.upload_fleet(jobs, opts);
    let progress = run.progress.clone();
    let results = run.finish().await;
    assert_eq!(results.len(), n);
    for (v, r) in results {
        let report = r.unwrap_or_else(|e| panic!("vehicle {v} at {loss} loss: {e}"));
        // ArduPilot-like: home is item 0 of what is stored.
        assert_eq!(report.items, ITEMS + 1, "vehicle {v}");
        let p = *progress[&v].borrow();
        assert_eq!(
            (p.done, p.total),
            (ITEMS + 1, ITEMS + 1),
            "vehicle {v} progress"
        );
    }
    // And an explicit download of one vehicle gives the mission back
    // without its home item.
    let back = hub
        .download(1, Duration::from_secs(5), None)
        .await
        .expect("download");
    assert_eq!(back.items.len(), ITEMS);
    for (a, b) in mission.items.iter().zip(&back.items) {
        assert!(a.same_on_vehicle(b), "{a:?} vs {b:?}");
    }
    fleet.shutdown().await.expect("sitl shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_vehicle_100_items_no_loss() {
    upload_to_all(1, 0.0, 1).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_vehicle_100_items_10_percent_loss() {
    upload_to_all(1, 0.10, 2).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_vehicle_100_items_30_percent_loss() {
    upload_to_all(1, 0.30, 3).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_vehicles_100_items_no_loss() {
    upload_to_all(20, 0.0, 4).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_vehicles_100_items_10_percent_loss() {
    upload_to_all(20, 0.10, 5).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_vehicles_100_items_30_percent_loss() {
    upload_to_all(20, 0.30, 6).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vehicle_silent_mid_upload_gives_a_clear_timeout() {
    let transfer = MissionTransferSettings {
        ack_timeout_s: 0.2,
        item_timeout_s: 0.08,
        retries: 3,
        upload_attempts: 1,
        adaptive_timeouts: true,
    };
    // Silent from its request for item 30 on: a relay drops everything
    // the vehicle sends from then (the upload itself is too quick for a
    // progress watcher to silence the SITL in time).
    let mut silent = false;
    #[allow(deprecated)] // ArduPilot requests items with the legacy MISSION_REQUEST.
    let from_item_30 = move |m: &mavdock::link::Msg| {
        silent |= matches!(m, mavdock::link::Msg::MISSION_REQUEST(r) if r.seq >= 30)
            || matches!(m, mavdock::link::Msg::MISSION_REQUEST_INT(r) if r.seq >= 30);
        silent
    };
    let (fleet, hub, mission, _) = one_vehicle_behind_a_relay(from_item_30, transfer).await;
    let (tx, rx) = watch::channel(Progress::default());
    let result = hub
        .upload(1, &mission, UploadOptions::default(), Some(&tx))
        .await;
    assert_eq!(rx.borrow().done, 30, "items 0..=29 handed over");
    let err = result.expect_err("a silent vehicle cannot complete an upload");
    match &err {
        MissionError::Timeout {
            system_id: 1,
            phase,
            may_hold_partial: true,
            ..
        } => assert_eq!(phase.to_string(), "the item requests"),
        other => panic!("expected a timeout, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("vehicle 1 stopped answering") && text.contains("partial mission"),
        "{text}"
    );
    assert_eq!(mavdock::exit::code_of(&err.into()), mavdock::exit::LINK);
    // And the fleet view reports it lost once stale.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while !hub
        .fleet_view()
        .iter()
        .any(|v| v.state.system_id == 1 && v.lost)
    {
        assert!(
            tokio::time::Instant::now() < deadline,
            "silent vehicle never reported lost"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    fleet.shutdown().await.expect("sitl shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commands_fly_the_uploaded_mission() {
    use mavdock::link::command::{arm, mission_start, takeoff};
    let (hub, fleet, mission) = start(1, 0.0, 8, lossy_transfer()).await;
    let log = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("{}-fly.tlog", std::process::id()));
    hub.record_tlog(&log).expect("tlog");
    for (name, r) in hub.request_rates(1).await {
        r.unwrap_or_else(|e| panic!("SET_MESSAGE_INTERVAL {name}: {e}"));
    }
    // Arm only with a position fix (the SITL, like ArduPilot, needs one).
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while hub.vehicle(1).and_then(|v| v.global).is_none() {
        assert!(tokio::time::Instant::now() < deadline, "no GPS fix");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    hub.upload(1, &mission, UploadOptions::default(), None)
        .await
        .expect("upload");
    hub.set_mode(1, "GUIDED").await.expect("GUIDED");
    hub.command(1, arm(true)).await.expect("arm");
    hub.command(1, takeoff(10.0)).await.expect("takeoff");
    hub.command(1, mission_start())
        .await
        .expect("mission start");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let hb = hub.vehicle(1).and_then(|v| v.heartbeat).expect("heartbeat");
        if hb.mode() == "AUTO" && hb.armed {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "still in {} after MISSION_START",
            hb.mode()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let e = hub.set_mode(1, "WARP").await.unwrap_err();
    assert!(e.to_string().contains("unknown flight mode"), "{e}");
    // The tlog holds both directions: the vehicle's frames and ours.
    hub.stop_tlog().expect("tlog flush");
    let mut senders = std::collections::BTreeSet::new();
    let mut n = 0;
    for r in mavdock::link::tlog::TlogReader::open(&log)
        .unwrap()
        .records()
    {
        senders.insert(r.unwrap().header.system_id);
        n += 1;
    }
    assert!(n > 200, "only {n} frames recorded");
    assert!(
        senders.contains(&1) && senders.contains(&255),
        "{senders:?}"
    );
    let _ = std::fs::remove_file(&log);
    fleet.shutdown().await.expect("sitl shutdown");
}

/// A UDP relay between the hub and one SITL vehicle: forwards everything
/// from the hub, and from the vehicle whatever `drop` does not claim (it
/// sees each decoded message). Returns its hub-side address and the
/// MISSION_ACK results it passed on, in order.
async fn relay(
    vehicle: std::net::SocketAddr,
    mut drop: impl FnMut(&mavdock::link::Msg) -> bool + Send + 'static,
) -> (
    std::net::SocketAddr,
    std::sync::Arc<std::sync::Mutex<Vec<u32>>>,
) {
    use mavdock::link::frame::{RawSlot, SlotCheck, check_frame_into};
    use tokio::net::UdpSocket;
    let hub_side = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let vehicle_side = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = hub_side.local_addr().unwrap();
    let passed = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let acks = passed.clone();
    tokio::spawn(async move {
        let mut hub = None;
        let (mut a, mut b) = ([0u8; 2048], [0u8; 2048]);
        loop {
            tokio::select! {
                Ok((n, from)) = hub_side.recv_from(&mut a) => {
                    hub = Some(from);
                    let _ = vehicle_side.send_to(&a[..n], vehicle).await;
                }
                Ok((n, _)) = vehicle_side.recv_from(&mut b) => {
                    let mut slot = RawSlot::default();
                    let msg = match check_frame_into(&b[..n], &mut slot) {
                        SlotCheck::Valid(_) => slot.decode().ok(),
                        _ => None,
                    };
                    if let Some(m) = &msg {
                        if drop(m) {
                            continue;
                        }
                        if let mavdock::link::Msg::MISSION_ACK(d) = m {
                            acks.lock().unwrap().push(d.mavtype as u32);
                        }
                    }
                    if let Some(h) = hub {
                        let _ = hub_side.send_to(&b[..n], h).await;
                    }
                }
            }
        }
    });
    (addr, passed)
}

/// One SITL vehicle behind a [`relay`] dropping what `drop` claims, and a
/// hub talking to it through the relay with `transfer`; returns them with
/// the test mission and the MISSION_ACK results the relay passed on.
async fn one_vehicle_behind_a_relay(
    drop: impl FnMut(&mavdock::link::Msg) -> bool + Send + 'static,
    transfer: MissionTransferSettings,
) -> (
    Fleet,
    Hub,
    Mission,
    std::sync::Arc<std::sync::Mutex<Vec<u32>>>,
) {
    let mut cfg = FleetConfig::grid(1, 5.0).simplified();
    cfg.speedup = 20.0;
    cfg.telemetry_hz = 1.0;
    cfg.physics_hz = 10.0;
    let origin = cfg.origin;
    let fleet = Fleet::start(cfg).await.expect("sitl");
    let (addr, passed) = relay(fleet.vehicles()[0].addr, drop).await;
    let hub = Hub::open(LinkSettings {
        endpoints: vec![format!("udpout:{addr}")],
        ..settings(transfer)
    })
    .await
    .expect("hub");
    hub.wait_for_vehicle(1, Duration::from_secs(10))
        .await
        .expect("vehicle 1");
    (fleet, hub, mission(origin.lat_deg, origin.lon_deg), passed)
}

/// The final MISSION_ACK of an upload is lost, the vehicle holds the whole
/// mission: the upload is confirmed by downloading it, not failed and not
/// repeated. With no ACK after the last item the uploader re-sends that
/// item after its (measured) timeout — a vehicle that missed it would
/// store it — and ArduPilot, no longer receiving, answers it with
/// MAV_MISSION_ERROR: not a refusal of a mission every item of which went
/// out, but the cue to download at once rather than wait out the retries.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_final_ack_is_confirmed_by_download() {
    // The vehicle's first MISSION_ACK: the final ACK of the first upload.
    let mut dropped = false;
    let lose_the_first_ack = move |m: &mavdock::link::Msg| {
        let first = matches!(m, mavdock::link::Msg::MISSION_ACK(_)) && !dropped;
        dropped |= first;
        first
    };
    let (fleet, hub, m, passed) = one_vehicle_behind_a_relay(
        lose_the_first_ack,
        MissionTransferSettings {
            ack_timeout_s: 0.2,
            item_timeout_s: 0.05,
            retries: 3,
            upload_attempts: 1,
            adaptive_timeouts: true,
        },
    )
    .await;
    for verify in [true, false] {
        passed.lock().unwrap().clear();
        let report = hub
            .upload(
                1,
                &m,
                UploadOptions {
                    verify,
                    ..UploadOptions::default()
                },
                None,
            )
            .await;
        if verify {
            // The first upload: its final ACK is the one the relay drops.
            let report = report.expect("confirmed by download");
            assert!(report.confirmed_by_download, "{report:?}");
            assert_eq!((report.items, report.attempts), (ITEMS + 1, 1));
            // The re-sent last item was answered MAV_MISSION_ERROR (1).
            assert!(
                passed.lock().unwrap().contains(&1),
                "{:?}",
                passed.lock().unwrap()
            );
            let rb = report.readback.expect("the confirming download");
            assert!(rb.attempts >= 1, "{rb:?}");
        } else {
            // The second one gets its ACK.
            assert!(!report.expect("acknowledged").confirmed_by_download);
        }
    }
    let back = hub
        .download(1, Duration::from_secs(5), None)
        .await
        .expect("download");
    assert_eq!(back.items.len(), ITEMS);
    for (a, b) in m.items.iter().zip(&back.items) {
        assert!(a.same_on_vehicle(b), "{a:?} vs {b:?}");
    }
    fleet.shutdown().await.expect("sitl shutdown");
}

/// The vehicle gives up on an upload half way (its 8 s without progress)
/// and its OPERATION_CANCELLED is lost: our next re-sent item is answered
/// MAV_MISSION_ERROR, ArduPilot's answer while not receiving. That is the
/// vehicle's abort, not a refusal: the hub starts a fresh attempt and the
/// mission lands. (Seen in CI at 30 % loss on a loaded machine.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_vehicle_side_abort_whose_cancel_is_lost_is_retried() {
    use mavdock::link::Msg;
    // From the vehicle's request for item 10 on, drop its mission traffic
    // (requests, INVALID_SEQUENCE answers) until its cancel has been
    // dropped too; then pass everything.
    let (mut blackout, mut over) = (false, false);
    let abort_unheard = move |m: &Msg| {
        if over {
            return false;
        }
        match m {
            Msg::MISSION_REQUEST_INT(r) if r.seq == 10 => blackout = true,
            Msg::MISSION_ACK(a)
                if blackout
                    && a.mavtype
                        == mavlink::dialects::ardupilotmega::MavMissionResult::MAV_MISSION_OPERATION_CANCELLED =>
            {
                over = true;
                return true;
            }
            _ => {}
        }
        blackout && matches!(m, Msg::MISSION_REQUEST_INT(_) | Msg::MISSION_ACK(_))
    };
    // Item re-sends for 2 s of wall time: well past the vehicle's abort
    // (8 s of simulated time, 0.4 s here).
    let (fleet, hub, m, passed) = one_vehicle_behind_a_relay(
        abort_unheard,
        MissionTransferSettings {
            ack_timeout_s: 0.2,
            item_timeout_s: 0.05,
            retries: 40,
            upload_attempts: 2,
            adaptive_timeouts: true,
        },
    )
    .await;
    let report = hub
        .upload(1, &m, UploadOptions::default(), None)
        .await
        .expect("a second attempt after the vehicle's abort");
    assert_eq!(
        (report.items, report.attempts),
        (ITEMS + 1, 2),
        "{report:?}"
    );
    // The abort really was answered with MAV_MISSION_ERROR (result 1).
    assert!(
        passed.lock().unwrap().contains(&1),
        "{:?}",
        passed.lock().unwrap()
    );
    let back = hub
        .download(1, Duration::from_secs(5), None)
        .await
        .expect("download");
    assert_eq!(back.items.len(), ITEMS);
    fleet.shutdown().await.expect("sitl shutdown");
}
