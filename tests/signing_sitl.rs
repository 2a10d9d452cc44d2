//! MAVLink 2 signing end to end against an independent peer: the SITL
//! signs with `signing_key` and accepts only frames signed with it. With
//! the same key on both sides the bridge hears the vehicle and reads its
//! mission; with another key (or none on the SITL) the bridge says how many
//! frames it dropped, from which system and address, and why — not just
//! that the vehicle was never heard (issue 15, item 8).

use std::time::Duration;

use mavdock::link::{Hub, LinkSettings, MissionError};
use mavdock_sitl::{Fleet, FleetConfig};

const KEY: &str = "0102030405060708091011121314151617181920212223242526272829303132";
const OTHER: &str = "ff02030405060708091011121314151617181920212223242526272829303132";

async fn pair(hub_key: Option<&str>, sitl_key: Option<&str>) -> (Hub, Fleet) {
    let hub = Hub::open(LinkSettings {
        endpoints: vec!["udpin:127.0.0.1:0".into()],
        heartbeat_period_s: 0.2,
        signing_key: hub_key.map(str::to_string),
        mission: mavdock::link::settings::MissionTransferSettings {
            ack_timeout_s: 0.3,
            ..Default::default()
        },
        ..LinkSettings::default()
    })
    .await
    .expect("hub");
    let mut cfg = FleetConfig::grid(1, 5.0);
    cfg.gcs = hub.local_addr(0);
    cfg.speedup = 5.0;
    cfg.telemetry_hz = 2.0;
    cfg.physics_hz = 10.0;
    cfg.signing_key = sitl_key.map(|k| mavdock_sitl::config::parse_signing_key(k).unwrap());
    let fleet = Fleet::start(cfg).await.expect("sitl");
    (hub, fleet)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_key_on_both_sides_talks() {
    let (hub, fleet) = pair(Some(KEY), Some(KEY)).await;
    let m = hub
        .download(1, Duration::from_secs(10), None)
        .await
        .expect("a signed vehicle answers a signed ground station");
    assert!(m.items.is_empty(), "{m:?}");
    assert_eq!(hub.signing_note(), "", "nothing dropped");
    fleet.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_key_mismatch_is_named_with_counts_and_source() {
    for (sitl_key, why) in [
        (Some(OTHER), "with a signature that does not verify"),
        (None, "unsigned"),
    ] {
        let (hub, fleet) = pair(Some(KEY), sitl_key).await;
        let e = hub
            .download(1, Duration::from_secs(2), None)
            .await
            .expect_err("no frame of the vehicle is accepted");
        assert!(matches!(e, MissionError::UnknownVehicle { .. }), "{e:?}");
        let t = e.to_string();
        assert!(
            t.contains("signing dropped")
                && t.contains("system 1 at 127.0.0.1:")
                && t.contains(why),
            "{t}"
        );
        fleet.shutdown().await.unwrap();
    }
}

/// The SITL with a key drops the bridge's unsigned frames: a download from
/// an unsigned ground station gets no answer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signing_sitl_ignores_an_unsigned_ground_station() {
    let (hub, fleet) = pair(None, Some(KEY)).await;
    // The vehicle's (signed) frames are accepted by an unsigned hub...
    hub.wait_for_vehicle(1, Duration::from_secs(10))
        .await
        .expect("heard");
    // ...but it does not answer unsigned requests.
    let e = hub
        .download(1, Duration::from_secs(2), None)
        .await
        .expect_err("unsigned requests are dropped by the vehicle");
    assert!(matches!(e, MissionError::Timeout { .. }), "{e:?}");
    fleet.shutdown().await.unwrap();
}
