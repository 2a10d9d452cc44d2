//! Table-driven tests against a scripted vehicle with fake time, after
//! MAVSDK's mavlink_mission_transfer_client tests.
use super::*;
use crate::link::test_support::{GCS, MT, Step, VEH, header, ms, play};
use mavlink::dialects::ardupilotmega::*;

fn items(n: usize) -> Vec<MissionItem> {
    (0..n)
        .map(|i| MissionItem::waypoint(47.0 + i as f64 * 1e-4, 8.0, 20.0))
        .collect()
}

fn settings() -> MissionTransferSettings {
    MissionTransferSettings {
        ack_timeout_s: 1.5,
        item_timeout_s: 0.25,
        retries: 5,
        upload_attempts: 1,
        // The table runs on QGroundControl's fixed timeouts; the
        // measured ones are tested against simulated vehicles below.
        adaptive_timeouts: false,
    }
}

fn req_int(seq: u16) -> Msg {
    Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: 255,
        target_component: 190,
        mission_type: MT,
    })
}

fn req_legacy(seq: u16) -> Msg {
    Msg::MISSION_REQUEST(MISSION_REQUEST_DATA {
        seq,
        target_system: 255,
        target_component: 190,
        mission_type: MT,
    })
}

fn ack_msg(r: MavMissionResult) -> Msg {
    ack(GCS, r, MT)
}

/// Runs a script, returning everything sent (as short names) and the
/// upload.
fn run(n: usize, script: &[Step]) -> (Vec<String>, Upload) {
    let mut up = Upload::new(GCS, VEH, &items(n), MT, settings()).unwrap();
    let sent = play(&mut up, script);
    (sent, up)
}

fn happy(n: u16) -> Vec<Step> {
    let mut s: Vec<Step> = (0..n)
        .map(|i| Step::Rx(10 * u64::from(i) + 10, req_int(i)))
        .collect();
    s.push(Step::Rx(
        1000,
        ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED),
    ));
    s
}

#[test]
fn happy_path_sends_each_item_once() {
    let (sent, up) = run(3, &happy(3));
    assert_eq!(sent, ["COUNT3", "ITEM0", "ITEM1", "ITEM2"]);
    let r = up.outcome().unwrap().as_ref().unwrap();
    assert_eq!((r.items, r.item_sends, r.resends), (3, 3, 0));
}

/// Each case: name, item count, script, expected sends, expected outcome
/// (Ok or the error's Debug prefix).
#[test]
fn table_of_protocol_situations() {
    use MavMissionResult::*;
    use Step::*;
    let accepted = || Rx(5000, ack_msg(MAV_MISSION_ACCEPTED));
    type Case = (
        &'static str,
        usize,
        Vec<Step>,
        Vec<&'static str>,
        &'static str,
    );
    let cases: Vec<Case> = vec![
        (
            "lost COUNT is re-sent after the ack timeout",
            2,
            vec![
                Tick(1499),
                Tick(1500),
                Rx(1600, req_int(0)),
                Rx(1700, req_int(1)),
                accepted(),
            ],
            vec!["COUNT2", "COUNT2", "ITEM0", "ITEM1"],
            "Ok",
        ),
        (
            "lost request: vehicle re-requests, we answer again",
            2,
            vec![
                Rx(10, req_int(0)),
                Rx(1010, req_int(0)),
                Rx(1020, req_int(1)),
                accepted(),
            ],
            vec!["COUNT2", "ITEM0", "ITEM0", "ITEM1"],
            "Ok",
        ),
        (
            "duplicate requests are answered each time",
            2,
            vec![
                Rx(10, req_int(0)),
                Rx(11, req_int(0)),
                Rx(12, req_int(1)),
                Rx(13, req_int(1)),
                accepted(),
            ],
            vec!["COUNT2", "ITEM0", "ITEM0", "ITEM1", "ITEM1"],
            "Ok",
        ),
        (
            "out-of-order requests are answered as asked",
            3,
            vec![
                Rx(10, req_int(1)),
                Rx(20, req_int(0)),
                Rx(30, req_int(2)),
                accepted(),
            ],
            vec!["COUNT3", "ITEM1", "ITEM0", "ITEM2"],
            "Ok",
        ),
        (
            "legacy MISSION_REQUEST is answered with MISSION_ITEM_INT",
            2,
            vec![Rx(10, req_legacy(0)), Rx(20, req_legacy(1)), accepted()],
            vec!["COUNT2", "ITEM0", "ITEM1"],
            "Ok",
        ),
        (
            "request beyond count is ignored",
            1,
            vec![Rx(10, req_int(5)), Rx(20, req_int(0)), accepted()],
            vec!["COUNT1", "ITEM0"],
            "Ok",
        ),
        (
            "stale ACCEPTED before the last item is ignored",
            2,
            vec![
                Rx(5, ack_msg(MAV_MISSION_ACCEPTED)),
                Rx(10, req_int(0)),
                Rx(11, ack_msg(MAV_MISSION_ACCEPTED)),
                Rx(20, req_int(1)),
                accepted(),
            ],
            vec!["COUNT2", "ITEM0", "ITEM1"],
            "Ok",
        ),
        (
            "foreign sysid and compid are ignored",
            1,
            vec![
                RxFrom(10, Ids::new(2, 1), req_int(0)),
                RxFrom(11, Ids::new(1, 190), req_int(0)),
                RxFrom(12, Ids::new(2, 1), ack_msg(MAV_MISSION_DENIED)),
                Rx(20, req_int(0)),
                accepted(),
            ],
            vec!["COUNT1", "ITEM0"],
            "Ok",
        ),
        (
            "request addressed to another GCS is ignored",
            1,
            vec![
                Rx(
                    10,
                    Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                        seq: 0,
                        target_system: 254,
                        target_component: 190,
                        mission_type: MT,
                    }),
                ),
                Rx(20, req_int(0)),
                accepted(),
            ],
            vec!["COUNT1", "ITEM0"],
            "Ok",
        ),
        (
            "other mission type is ignored",
            1,
            vec![
                Rx(
                    10,
                    Msg::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                        seq: 0,
                        target_system: 255,
                        target_component: 190,
                        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
                    }),
                ),
                Rx(
                    11,
                    ack(
                        GCS,
                        MAV_MISSION_DENIED,
                        MavMissionType::MAV_MISSION_TYPE_FENCE,
                    ),
                ),
                Rx(20, req_int(0)),
                accepted(),
            ],
            vec!["COUNT1", "ITEM0"],
            "Ok",
        ),
        (
            "lost last item: re-sent on our timeout, stored and ACKed",
            1,
            vec![
                Rx(10, req_int(0)),
                Tick(1510),
                Rx(1520, ack_msg(MAV_MISSION_ACCEPTED)),
            ],
            vec!["COUNT1", "ITEM0", "ITEM0"],
            "Ok",
        ),
        (
            "lost last item: the vehicle's own re-request is answered too",
            1,
            vec![
                Rx(10, req_int(0)),
                Rx(1010, req_int(0)),
                Rx(1020, ack_msg(MAV_MISSION_ACCEPTED)),
            ],
            vec!["COUNT1", "ITEM0", "ITEM0"],
            "Ok",
        ),
        (
            "lost final ACK: the last item re-sent; ERROR for it is unconfirmed (the hub downloads)",
            2,
            vec![
                Rx(10, req_int(0)),
                Rx(20, req_int(1)),
                Tick(1520),
                Rx(1530, ack_msg(MAV_MISSION_ERROR)),
            ],
            vec!["COUNT2", "ITEM0", "ITEM1", "ITEM1"],
            "Unconfirmed { system_id: 1, nack: Error",
        ),
        (
            "no final ACK at all: the last item re-sent, then a final-ACK timeout",
            2,
            vec![
                Rx(10, req_int(0)),
                Rx(20, req_int(1)),
                Tick(1520),
                Tick(3020),
                Tick(4520),
                Tick(6020),
                Tick(7520),
                Tick(9020),
            ],
            vec![
                "COUNT2", "ITEM0", "ITEM1", "ITEM1", "ITEM1", "ITEM1", "ITEM1", "ITEM1",
            ],
            "Timeout { system_id: 1, phase: \"the final acknowledgement\", retries: 5, timeout_s: 1.5, may_hold_partial: true",
        ),
        (
            "ERROR once every item went out (ArduPilot, after storing it): unconfirmed",
            1,
            vec![
                Rx(10, req_int(0)),
                Rx(11, req_int(0)),
                Rx(20, ack_msg(MAV_MISSION_ERROR)),
            ],
            vec!["COUNT1", "ITEM0", "ITEM0"],
            "Unconfirmed { system_id: 1, nack: Error",
        ),
        (
            "ERROR before every item went out is a refusal",
            2,
            vec![Rx(10, req_int(0)), Rx(20, ack_msg(MAV_MISSION_ERROR))],
            vec!["COUNT2", "ITEM0"],
            "Rejected { system_id: 1, nack: Error, may_hold_partial: true",
        ),
        (
            "empty mission completes on ACCEPTED",
            0,
            vec![Rx(10, ack_msg(MAV_MISSION_ACCEPTED))],
            vec!["COUNT0"],
            "Ok",
        ),
        (
            "no answer at all: timeout after 5 re-sends, old mission kept",
            1,
            (1..=6).map(|k| Tick(1500 * k)).collect(),
            vec!["COUNT1"; 6],
            "Timeout { system_id: 1, phase: \"the mission count (no item requested)\", retries: 5, timeout_s: 1.5, may_hold_partial: false",
        ),
        (
            "vehicle stops mid-upload: timeout, may hold partial",
            3,
            vec![
                Rx(10, req_int(0)),
                Tick(1510),
                Tick(3010),
                Tick(4510),
                Tick(6010),
                Tick(7510),
                Tick(9010),
            ],
            vec![
                "COUNT3", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0",
            ],
            "Timeout { system_id: 1, phase: \"the item requests\", retries: 5, timeout_s: 1.5, may_hold_partial: true",
        ),
        (
            "progress resets the retry budget",
            3,
            vec![
                Tick(1500),
                Tick(3000),
                Tick(4500),
                Tick(6000),
                Tick(7500),
                Rx(7600, req_int(0)),
                Tick(9100),
                Tick(10600),
                Tick(12100),
                Tick(13600),
                Rx(13700, req_int(1)),
                Rx(13710, req_int(2)),
                Rx(13720, ack_msg(MAV_MISSION_ACCEPTED)),
            ],
            vec![
                "COUNT3", "COUNT3", "COUNT3", "COUNT3", "COUNT3", "COUNT3", "ITEM0", "ITEM0",
                "ITEM0", "ITEM0", "ITEM0", "ITEM1", "ITEM2",
            ],
            "Ok",
        ),
        (
            "cancellation tells the vehicle and fails",
            2,
            vec![Rx(10, req_int(0)), Cancel, Rx(20, req_int(1))],
            vec!["COUNT2", "ITEM0", "ACK15"],
            "Cancelled { system_id: 1, may_hold_partial: true",
        ),
        (
            "INVALID_SEQUENCE for our re-sent item: the next item goes out unasked",
            3,
            vec![
                Rx(10, req_int(0)),
                Tick(1510),
                Rx(1520, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                Rx(1530, req_int(2)),
                accepted(),
            ],
            vec!["COUNT3", "ITEM0", "ITEM0", "ITEM1", "ITEM2"],
            "Ok",
        ),
        (
            "unasked last item ACCEPTED: every item went out, success",
            2,
            vec![
                Rx(10, req_int(0)),
                Tick(1510),
                Rx(1520, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                Rx(1530, ack_msg(MAV_MISSION_ACCEPTED)),
            ],
            vec!["COUNT2", "ITEM0", "ITEM0", "ITEM1"],
            "Ok",
        ),
        (
            "INVALID_SEQUENCE for a first send is not final, and sends nothing",
            2,
            vec![
                Rx(10, req_int(0)),
                Rx(15, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                Rx(20, req_int(1)),
                accepted(),
            ],
            vec!["COUNT2", "ITEM0", "ITEM1"],
            "Ok",
        ),
        (
            "INVALID_SEQUENCE followed by silence is a typed refusal",
            2,
            vec![
                Rx(10, req_int(0)),
                Rx(20, ack_msg(MAV_MISSION_INVALID_SEQUENCE)),
                Tick(1520),
                Tick(3020),
                Tick(4520),
                Tick(6020),
                Tick(7520),
                Tick(9020),
            ],
            vec![
                "COUNT2", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0", "ITEM0",
            ],
            "Rejected { system_id: 1, nack: InvalidSequence, may_hold_partial: true",
        ),
        (
            "ERROR before any request is stale while requests follow",
            1,
            vec![
                Rx(5, ack_msg(MAV_MISSION_ERROR)),
                Rx(10, req_int(0)),
                accepted(),
            ],
            vec!["COUNT1", "ITEM0"],
            "Ok",
        ),
        (
            "ERROR before any request, then silence: a refusal, old mission kept",
            1,
            std::iter::once(Rx(5, ack_msg(MAV_MISSION_ERROR)))
                .chain((1..=6).map(|k| Tick(1500 * k)))
                .collect(),
            vec!["COUNT1"; 6],
            "Rejected { system_id: 1, nack: Error, may_hold_partial: false",
        ),
        (
            "NACK before any item: old mission kept",
            2,
            vec![Rx(10, ack_msg(MAV_MISSION_NO_SPACE))],
            vec!["COUNT2"],
            "Rejected { system_id: 1, nack: NoSpace, may_hold_partial: false",
        ),
    ];
    for (name, n, script, want_sent, want) in cases {
        let (sent, up) = run(n, &script);
        assert_eq!(sent, want_sent, "{name}: sends");
        let got = match up.outcome() {
            Some(Ok(_)) => "Ok".to_string(),
            Some(Err(e)) => format!("{e:?}"),
            None => "unfinished".to_string(),
        };
        assert!(got.starts_with(want), "{name}: got {got}, want {want}");
    }
}

#[test]
fn every_nack_in_the_final_ack_maps_to_a_typed_error() {
    for v in 1..=15u32 {
        let r: MavMissionResult = num_traits::FromPrimitive::from_u32(v).unwrap();
        let mut script = vec![
            Step::Rx(10, req_int(0)),
            Step::Rx(20, req_int(1)),
            Step::Rx(30, ack_msg(r)),
        ];
        // INVALID_SEQUENCE becomes final once the vehicle stops asking.
        script.extend((1..=6).map(|k| Step::Tick(30 + 1500 * k)));
        let (_, up) = run(2, &script);
        match up.outcome() {
            Some(Err(MissionError::Rejected {
                nack,
                may_hold_partial: true,
                system_id: 1,
            })) if r != MavMissionResult::MAV_MISSION_ERROR => {
                assert_eq!(Some(*nack), MissionNack::from_result(r))
            }
            // After every item: maybe the answer to a stray item.
            Some(Err(MissionError::Unconfirmed {
                nack: MissionNack::Error,
                system_id: 1,
            })) if r == MavMissionResult::MAV_MISSION_ERROR => {}
            other => panic!("result {v}: {other:?}"),
        }
    }
}

#[test]
fn nothing_happens_after_finishing_and_ticks_before_deadline_are_quiet() {
    let (_, mut up) = run(1, &happy(1));
    assert!(
        up.on_message(&header(VEH), &req_int(0), ms(2000))
            .is_empty()
    );
    assert!(up.on_tick(ms(100_000)).is_empty());
    assert!(up.cancel().is_empty());
    assert!(up.outcome().unwrap().is_ok());
    let mut fresh = Upload::new(GCS, VEH, &items(1), MT, settings()).unwrap();
    fresh.start(ms(0));
    assert!(fresh.on_tick(ms(1499)).is_empty());
    assert_eq!(fresh.deadline(), Some(ms(1500)));
}

#[test]
fn progress_counts_distinct_items() {
    let mut up = Upload::new(GCS, VEH, &items(4), MT, settings()).unwrap();
    up.start(ms(0));
    for seq in [0, 0, 1] {
        up.on_message(&header(VEH), &req_int(seq), ms(1));
    }
    assert_eq!(up.progress(), Progress { done: 2, total: 4 });
}

/// Runs an upload of `n` items against a scripted ArduPilot-like
/// vehicle (re-requests after 1 s, aborts after 8 s without progress,
/// INVALID_SEQUENCE for duplicates, MAV_MISSION_ERROR for an item once
/// complete) over a
/// link that drops and duplicates messages both ways. Returns the
/// outcome and whether the vehicle stored every item in order.
fn simulate(
    n: usize,
    loss: f64,
    dup: f64,
    seed: u64,
    adaptive: bool,
) -> (Result<UploadReport, MissionError>, bool, u64) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let s = MissionTransferSettings {
        adaptive_timeouts: adaptive,
        ..settings()
    };
    let mut up = Upload::new(GCS, VEH, &items(n), MT, s).unwrap();
    let mut end_ms = 0;
    let mut to_vehicle = up.start(ms(0));
    let mut receiving: Option<usize> = None; // next expected seq
    let (mut last_req, mut last_progress) = (0u64, 0u64);
    let mut stored = 0usize;
    for t in (0..600_000u64).step_by(10) {
        let mut to_gcs = Vec::new();
        let mut inbox = Vec::new();
        for m in to_vehicle.drain(..) {
            if rng.random_bool(loss) {
                continue;
            }
            if rng.random_bool(dup) {
                inbox.push(m.clone());
            }
            inbox.push(m);
        }
        for m in inbox {
            match m {
                Msg::MISSION_COUNT(c) => {
                    receiving = Some(0);
                    stored = 0;
                    (last_req, last_progress) = (t, t);
                    if c.count == 0 {
                        receiving = None;
                        to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED));
                    } else {
                        to_gcs.push(req_int(0));
                    }
                }
                Msg::MISSION_ITEM_INT(i) => {
                    assert!(usize::from(i.seq) < n, "item beyond the count");
                    let Some(next) = receiving else {
                        to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ERROR));
                        continue;
                    };
                    if usize::from(i.seq) != next {
                        to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE));
                        continue;
                    }
                    stored = next + 1;
                    (last_req, last_progress) = (t, t);
                    if stored == n {
                        receiving = None;
                        to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED));
                    } else {
                        receiving = Some(stored);
                        to_gcs.push(req_int(stored as u16));
                    }
                }
                _ => {}
            }
        }
        if let Some(next) = receiving {
            if t - last_progress >= 8000 {
                receiving = None;
                to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_OPERATION_CANCELLED));
            } else if t - last_req >= 1000 {
                last_req = t;
                to_gcs.push(req_int(next as u16));
            }
        }
        for m in to_gcs {
            if rng.random_bool(loss) {
                continue;
            }
            to_vehicle.extend(up.on_message(&header(VEH), &m, ms(t)));
        }
        to_vehicle.extend(up.on_tick(ms(t)));
        end_ms = t;
        if up.outcome().is_some() {
            break;
        }
    }
    let all_sent = up.all_items_sent();
    let outcome = up.take_outcome().expect("an upload always finishes");
    if matches!(outcome, Err(MissionError::Unconfirmed { .. })) {
        assert!(all_sent, "unconfirmed before every item went out");
    }
    (outcome, stored == n && receiving.is_none(), end_ms)
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 64, ..Default::default() })]
    /// Whatever the loss and duplication, an upload ends; success means
    /// the vehicle really stored every item; failure is a typed error.
    #[test]
    fn any_lossy_duplicating_link_ends_truthfully(
        n in 0usize..40, loss in 0.0f64..0.6, dup in 0.0f64..0.3, seed in 0u64..1_000_000,
        adaptive: bool
    ) {
        let (outcome, complete, _) = simulate(n, loss, dup, seed, adaptive);
        match outcome {
            Ok(r) => {
                proptest::prop_assert!(complete, "success claimed but the vehicle holds {:?}", r);
                proptest::prop_assert_eq!(r.items, n);
            }
            Err(e) => proptest::prop_assert!(matches!(
                e,
                MissionError::Timeout { .. }
                    | MissionError::Rejected { .. }
                    | MissionError::Unconfirmed { .. }
            ), "{:?}", e),
        }
    }
}

/// A lossy-link system test: a scripted ArduPilot-like vehicle, both
/// directions dropping 30 % of messages (seeded), must still complete.
#[test]
fn lossy_link_completes_with_a_retrying_vehicle() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let n = 50usize;
    let mut up = Upload::new(GCS, VEH, &items(n), MT, settings()).unwrap();
    let mut to_vehicle = up.start(ms(0));
    // The vehicle: next expected seq, time of last request, done.
    let mut expect: Option<u16> = None;
    let mut last_req = 0u64;
    let mut got = vec![false; n];
    for t in (0..600_000u64).step_by(10) {
        let mut to_gcs = Vec::new();
        for m in to_vehicle.drain(..) {
            if rng.random_bool(0.3) {
                continue;
            }
            match m {
                Msg::MISSION_COUNT(_) => {
                    expect = Some(0);
                    last_req = t;
                    to_gcs.push(req_int(0));
                }
                Msg::MISSION_ITEM_INT(i) => {
                    if Some(i.seq) == expect {
                        got[usize::from(i.seq)] = true;
                        let next = i.seq + 1;
                        last_req = t;
                        if usize::from(next) == n {
                            expect = None;
                            to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ACCEPTED));
                        } else {
                            expect = Some(next);
                            to_gcs.push(req_int(next));
                        }
                    } else if expect.is_none() {
                        // Already complete: ArduPilot answers a stray item
                        // with MAV_MISSION_ERROR.
                        to_gcs.push(ack_msg(MavMissionResult::MAV_MISSION_ERROR));
                    }
                }
                _ => {}
            }
        }
        // ArduPilot re-requests after 1 s of silence.
        if let Some(e) = expect
            && t - last_req >= 1000
        {
            last_req = t;
            to_gcs.push(req_int(e));
        }
        for m in to_gcs {
            if rng.random_bool(0.3) {
                continue;
            }
            to_vehicle.extend(up.on_message(&header(VEH), &m, ms(t)));
        }
        to_vehicle.extend(up.on_tick(ms(t)));
        if up.outcome().is_some() {
            break;
        }
    }
    let r = up.outcome().expect("finished").as_ref().expect("success");
    assert_eq!(r.items, n);
    assert!(r.item_sends > n, "loss forced re-sends");
    assert!(got.iter().all(|g| *g));
}

/// At 30 % loss each way, re-sending on the measured round trip (10 ms
/// steps here) instead of waiting for the vehicle's 1 s re-request
/// finishes 100 items in a fraction of the simulated time: stored and
/// acknowledged, or stored with the ACK lost (unconfirmed).
#[test]
fn measured_timeouts_recover_from_loss_without_the_vehicles_second() {
    for seed in 0..8 {
        let (fixed, ok_fixed, fixed_ms) = simulate(100, 0.3, 0.0, seed, false);
        let (adaptive, ok_adaptive, adaptive_ms) = simulate(100, 0.3, 0.0, seed, true);
        match adaptive {
            Ok(r) => assert!(r.resends > 0 && r.srtt.is_some(), "seed {seed}: {r:?}"),
            // The final ACK lost: the hub then downloads to confirm.
            Err(MissionError::Unconfirmed { .. }) => {}
            Err(e) => panic!("seed {seed}: {e}"),
        }
        assert!(ok_adaptive, "seed {seed}: vehicle incomplete");
        if fixed.is_ok() {
            assert!(ok_fixed);
        }
        // The fixed timeouts wait ~1 s per lost message (about 100 of
        // them); the measured ones some tens of milliseconds.
        assert!(
            adaptive_ms * 5 < fixed_ms,
            "seed {seed}: adaptive {adaptive_ms} ms, fixed {fixed_ms} ms"
        );
    }
}
