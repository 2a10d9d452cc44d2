use super::*;

const GCS: Peer = Peer {
    sysid: 255,
    compid: 190,
};
const OTHER: Peer = Peer {
    sysid: 254,
    compid: 1,
};

fn count(n: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    })
}

fn item(seq: u16, it: MissionItem) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: it.params[0],
        param2: it.params[1],
        param3: it.params[2],
        param4: it.params[3],
        x: it.x,
        y: it.y,
        z: it.z,
        seq,
        command: it.command,
        target_system: 1,
        target_component: 1,
        frame: it.frame,
        current: 0,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

fn acked(out: &[MavMessage]) -> Option<MavMissionResult> {
    out.iter().find_map(|m| match m {
        MavMessage::MISSION_ACK(a) => Some(a.mavtype),
        _ => None,
    })
}

fn requested(out: &[MavMessage]) -> Option<u16> {
    out.iter().find_map(|m| match m {
        MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
        MavMessage::MISSION_REQUEST(r) => Some(r.seq),
        _ => None,
    })
}

fn home() -> MissionItem {
    MissionItem::waypoint(-35.0, 149.0, 0.0)
}

#[test]
fn upload_pulls_every_item_then_acks() {
    let mut s = MissionServer::new(false);
    let mut out = Vec::new();
    s.handle(GCS, &count(3), 0, home(), &mut out);
    assert_eq!(requested(&out), Some(0));
    let items = [
        home(),
        MissionItem::change_speed(6.0),
        MissionItem::waypoint(-35.1, 149.1, 20.0),
    ];
    for (k, it) in items.iter().enumerate() {
        out.clear();
        let ev = s.handle(GCS, &item(k as u16, *it), 10, home(), &mut out);
        if k < 2 {
            assert_eq!(requested(&out), Some(k as u16 + 1));
            assert_eq!(ev, None);
        } else {
            assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
            assert_eq!(ev, Some(MissionEvent::Replaced));
        }
    }
    assert_eq!(s.len(), 3);
    assert_eq!(s.item(2), Some(&items[2]));
}

#[test]
fn nan_params_are_refused_as_ardupilot_does_but_a_waypoint_s_yaw() {
    let mut wp = MissionItem::waypoint(-35.1, 149.1, 20.0);
    wp.params[3] = f32::NAN;
    assert_eq!(wp.check(), Ok(()), "yaw may be NaN on a waypoint");
    let mut loiter = wp;
    loiter.command = MavCmd::MAV_CMD_NAV_LOITER_TIME;
    loiter.params[0] = 2.0;
    assert_eq!(
        loiter.check(),
        Err(MavMissionResult::MAV_MISSION_INVALID_PARAM4),
        "the NACK a real ArduCopter sent for a NaN param4 on NAV_LOITER_TIME"
    );
    let mut speed = MissionItem::change_speed(3.0);
    speed.params[2] = f32::NAN;
    assert_eq!(
        speed.check(),
        Err(MavMissionResult::MAV_MISSION_INVALID_PARAM3)
    );
}

#[test]
fn an_item_after_the_upload_is_answered_with_error_and_the_mission_kept() {
    let mut s = MissionServer::new(false);
    let mut out = Vec::new();
    s.handle(GCS, &count(1), 0, home(), &mut out);
    s.handle(GCS, &item(0, home()), 10, home(), &mut out);
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
    out.clear();
    let ev = s.handle(GCS, &item(0, home()), 20, home(), &mut out);
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ERROR));
    assert_eq!(ev, None);
    assert_eq!((s.len(), s.uploading()), (1, false));
}

#[test]
fn out_of_order_item_is_flagged_without_aborting() {
    let mut s = MissionServer::new(false);
    let mut out = Vec::new();
    s.handle(GCS, &count(2), 0, home(), &mut out);
    out.clear();
    s.handle(GCS, &item(1, home()), 0, home(), &mut out);
    assert_eq!(
        acked(&out),
        Some(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
    );
    assert!(s.uploading());
}

#[test]
fn second_ground_station_is_denied_mid_upload() {
    let mut s = MissionServer::new(false);
    let mut out = Vec::new();
    s.handle(GCS, &count(2), 0, home(), &mut out);
    out.clear();
    s.handle(OTHER, &count(2), 0, home(), &mut out);
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_DENIED));
    out.clear();
    s.handle(OTHER, &item(0, home()), 0, home(), &mut out);
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_DENIED));
    assert!(s.uploading());
}

#[test]
fn unsupported_item_aborts_the_upload() {
    let mut s = MissionServer::new(false);
    let mut out = Vec::new();
    s.handle(GCS, &count(2), 0, home(), &mut out);
    let mut bad = home();
    bad.command = MavCmd::MAV_CMD_DO_SET_SERVO;
    s.handle(GCS, &item(0, home()), 0, home(), &mut out);
    out.clear();
    s.handle(GCS, &item(1, bad), 0, home(), &mut out);
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_UNSUPPORTED));
    assert!(!s.uploading());
}

#[test]
fn retries_then_cancels() {
    let mut s = MissionServer::new(true);
    let mut out = Vec::new();
    s.handle(GCS, &count(2), 0, home(), &mut out);
    assert!(matches!(out[0], MavMessage::MISSION_REQUEST(_)));
    out.clear();
    s.tick(UPLOAD_RETRY_US - 1, &mut out);
    assert!(out.is_empty());
    s.tick(UPLOAD_RETRY_US, &mut out);
    assert_eq!(requested(&out), Some(0));
    out.clear();
    s.tick(UPLOAD_ABORT_US, &mut out);
    assert_eq!(
        acked(&out),
        Some(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED)
    );
    assert!(!s.uploading());
}

#[test]
fn download_reports_real_home_and_plain_frames() {
    let mut s = MissionServer::new(false);
    let mut wp = MissionItem::waypoint(-35.1, 149.1, 20.0);
    wp.frame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    s.set_items(vec![MissionItem::waypoint(0.0, 0.0, 0.0), wp]);
    let real_home = home();
    let mut out = Vec::new();
    let req = |seq| {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    };
    s.handle(GCS, &req(0), 0, real_home, &mut out);
    s.handle(GCS, &req(1), 0, real_home, &mut out);
    s.handle(GCS, &req(2), 0, real_home, &mut out);
    match (&out[0], &out[1]) {
        (MavMessage::MISSION_ITEM_INT(h), MavMessage::MISSION_ITEM_INT(w)) => {
            assert_eq!(h.x, real_home.x);
            assert_eq!(w.frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT);
        }
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(
        acked(&out[2..]),
        Some(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
    );
}

#[test]
fn fence_and_rally_lists_are_stored_apart_from_the_mission() {
    use mavlink::dialects::ardupilotmega::{MISSION_CLEAR_ALL_DATA, MISSION_REQUEST_LIST_DATA};
    let mut m = MissionServer::new(true);
    let mut out = Vec::new();
    let fence = MavMissionType::MAV_MISSION_TYPE_FENCE;
    let typed = |msg: MavMessage, t: MavMissionType| match msg {
        MavMessage::MISSION_COUNT(mut d) => MavMessage::MISSION_COUNT({
            d.mission_type = t;
            d
        }),
        MavMessage::MISSION_ITEM_INT(mut d) => MavMessage::MISSION_ITEM_INT({
            d.mission_type = t;
            d
        }),
        m => m,
    };
    let circle = MissionItem {
        command: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        params: [150.0, 0.0, 0.0, 0.0],
        ..MissionItem::waypoint(47.0, 8.0, 0.0)
    };
    assert_eq!(
        m.handle(GCS, &typed(count(1), fence), 0, home(), &mut out),
        None
    );
    assert!(matches!(&out[0], MavMessage::MISSION_REQUEST(r) if r.mission_type == fence));
    out.clear();
    let ev = m.handle(GCS, &typed(item(0, circle), fence), 1, home(), &mut out);
    assert_eq!(ev, None, "a fence upload is not a new flight plan");
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
    assert_eq!(m.fence(), &[circle]);
    assert!(m.is_empty(), "the mission is untouched");
    // A waypoint is no fence item.
    out.clear();
    m.handle(GCS, &typed(count(1), fence), 2, home(), &mut out);
    out.clear();
    let wp = MissionItem::waypoint(47.0, 8.0, 10.0);
    m.handle(GCS, &typed(item(0, wp), fence), 3, home(), &mut out);
    assert_eq!(acked(&out), Some(MavMissionResult::MAV_MISSION_UNSUPPORTED));
    assert_eq!(m.fence().len(), 1);
    // Read back, then cleared with the rest.
    out.clear();
    let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: fence,
    });
    m.handle(GCS, &list, 4, home(), &mut out);
    assert!(matches!(&out[0], MavMessage::MISSION_COUNT(c) if c.count == 1));
    out.clear();
    let clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
    });
    m.handle(GCS, &clear, 5, home(), &mut out);
    assert!(m.fence().is_empty() && m.rally().is_empty());
}
