//! The real ArduCopter SITL recording (`tests/data/`, copied from
//! `../shared/data/`): every frame is read, nothing is skipped, and the mission
//! exchange DESIGN.md describes is there.

use std::collections::BTreeMap;
use std::path::Path;

use std::time::Duration;

use mavdock::link::Msg;
use mavdock::link::download::Download;
use mavdock::link::settings::MissionTransferSettings;
use mavdock::link::tlog::{TlogEvent, TlogReader};
use mavdock::link::transfer::{Ids, from_wire};
use mavdock::link::upload::Upload;
use mavdock::mission::MissionItem;
use mavlink::dialects::ardupilotmega::{MISSION_ITEM_INT_DATA, MavMissionType};
use mavlink::{MavHeader, Message};

fn recording() -> std::path::PathBuf {
    // A copy of ../shared/data/arducopter_single_flight.tlog, kept in the
    // repository so that a clone alone passes its tests.
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/arducopter_single_flight.tlog")
}

#[test]
fn reads_every_frame_of_the_arducopter_recording() {
    let mut r = TlogReader::open(&recording()).unwrap();
    let mut by_name: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut last_t = 0;
    let mut records = 0;
    while let Some(ev) = r.next_event().unwrap() {
        match ev {
            TlogEvent::Record(rec) => {
                records += 1;
                assert!(rec.timestamp_us >= last_t, "timestamps go forward");
                last_t = rec.timestamp_us;
                if let Ok(m) = &rec.message {
                    *by_name.entry(m.message_name()).or_default() += 1;
                }
            }
            TlogEvent::Skipped {
                offset,
                len,
                reason,
            } => {
                panic!("skipped {len} bytes at {offset} ({reason:?})")
            }
        }
    }
    let s = r.stats();
    assert_eq!(records, 18_711);
    assert_eq!(s.skipped_bytes, 0);
    assert_eq!(s.undecodable, 0);
    assert_eq!(
        by_name["MISSION_COUNT"], 2,
        "one upload, one download answer"
    );
    assert_eq!(
        by_name["MISSION_REQUEST"], 8,
        "ArduPilot asks with the legacy request"
    );
    assert_eq!(by_name["MISSION_ITEM_REACHED"], 7);
}

fn all_messages() -> Vec<(MavHeader, Msg)> {
    TlogReader::open(&recording())
        .unwrap()
        .records()
        .map(|r| {
            let r = r.unwrap();
            (r.header, r.message.unwrap())
        })
        .collect()
}

const GCS: Ids = Ids::new(255, 190);
const VEHICLE: Ids = Ids::new(1, 1);

/// Replays the vehicle's side of the recorded upload into mavdock's upload
/// state machine, built from the items the recorded ground station sent:
/// every recorded request is answered with the recorded item, and the
/// recorded ACK completes it.
#[test]
fn recorded_upload_replays_through_the_upload_state_machine() {
    let msgs = all_messages();
    let count_at = msgs
        .iter()
        .position(|(h, m)| h.system_id == 255 && matches!(m, Msg::MISSION_COUNT(_)))
        .expect("recorded MISSION_COUNT");
    let sent_items: Vec<MISSION_ITEM_INT_DATA> = msgs[count_at..]
        .iter()
        .filter_map(|(h, m)| match m {
            Msg::MISSION_ITEM_INT(i) if h.system_id == 255 => Some(i.clone()),
            _ => None,
        })
        .take(8)
        .collect();
    assert_eq!(sent_items.len(), 8);
    let items: Vec<MissionItem> = sent_items.iter().map(from_wire).collect();
    let mut up = Upload::new(
        GCS,
        VEHICLE,
        &items,
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MissionTransferSettings::default(),
    )
    .unwrap();
    let t = Duration::from_millis(1);
    assert!(matches!(&up.start(t)[0], Msg::MISSION_COUNT(c) if c.count == 8));
    let mut answered = 0;
    for (h, m) in &msgs[count_at..] {
        if h.system_id != 1 {
            continue;
        }
        for out in up.on_message(h, m, t) {
            let Msg::MISSION_ITEM_INT(mine) = out else {
                panic!("unexpected {out:?}")
            };
            let theirs = &sent_items[usize::from(mine.seq)];
            assert_eq!(
                (mine.x, mine.y, mine.command, mine.frame),
                (theirs.x, theirs.y, theirs.command, theirs.frame)
            );
            answered += 1;
        }
        if up.outcome().is_some() {
            break;
        }
    }
    assert_eq!(answered, 8);
    assert!(up.outcome().unwrap().is_ok(), "{:?}", up.outcome());
}

/// Replays the vehicle's side of the recorded download: 8 items come back,
/// item 0 is the real home, and the uploaded frame 6 reads back as 3.
#[test]
fn recorded_download_replays_through_the_download_state_machine() {
    let msgs = all_messages();
    let list_at = msgs
        .iter()
        .position(|(h, m)| h.system_id == 255 && matches!(m, Msg::MISSION_REQUEST_LIST(_)))
        .expect("recorded MISSION_REQUEST_LIST");
    let mut d = Download::new(
        GCS,
        VEHICLE,
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MissionTransferSettings::default(),
    );
    let t = Duration::from_millis(1);
    d.start(t);
    for (h, m) in &msgs[list_at..] {
        if h.system_id == 1 {
            d.on_message(h, m, t);
        }
        if d.outcome().is_some() {
            break;
        }
    }
    let items = d.take_outcome().expect("finished").expect("downloaded");
    assert_eq!(items.len(), 8);
    let home = &items[0];
    assert!(
        home.x != 0.0 && home.y != 0.0,
        "item 0 is the real home: {home:?}"
    );
    assert_eq!(items[1].command, 178, "DO_CHANGE_SPEED");
    assert!(items[2..].iter().all(|i| i.command == 16 && i.frame == 3));
}
