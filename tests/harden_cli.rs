//! Damaged copies of the real ArduCopter recording through `mavdock
//! replay`: the audit fails closed on data it cannot use (a frozen,
//! constant or maximal time_boot_ms; a plan that leaves the log's vehicle
//! out), one damaged timestamp does not collapse the log, a log without a
//! usable clock is not planned from, and positions no vehicle could have
//! are refused (issue 15, items 1, 2 and 5).

mod cli_common;

use std::path::{Path, PathBuf};

use cli_common::{TempDir, mavdock, text};

use mavdock::link::Msg;
use mavdock::link::tlog::{TlogEvent, TlogReader, TlogWriter};

fn recording() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/arducopter_single_flight.tlog")
}

/// A copy of the recording with every record passed through `f` (its
/// index, timestamp and decoded message, changed in place); undecodable
/// frames are copied byte for byte.
fn rewrite(dst: &Path, mut f: impl FnMut(usize, &mut u64, &mut Msg)) {
    let mut r = TlogReader::open(&recording()).unwrap();
    let mut w = TlogWriter::create(dst).unwrap();
    let mut i = 0;
    while let Some(ev) = r.next_event().unwrap() {
        let TlogEvent::Record(rec) = ev else { continue };
        let mut ts = rec.timestamp_us;
        match rec.message {
            Ok(mut m) => {
                f(i, &mut ts, &mut m);
                w.write_message(ts, rec.header, rec.version, &m).unwrap();
            }
            Err(_) => {
                let mut dummy = Msg::HEARTBEAT(Default::default());
                f(i, &mut ts, &mut dummy);
                w.write_frame(ts, r.last_frame()).unwrap();
            }
        }
        i += 1;
    }
    w.flush().unwrap();
}

fn replay(log: &Path, args: &[&str]) -> (Option<i32>, String, String) {
    let o = mavdock()
        .arg("replay")
        .arg(log)
        .args(args)
        .output()
        .unwrap();
    let t = text(&o);
    assert!(!t.contains("panicked"), "{t}");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        t,
    )
}

/// The vehicle's GLOBAL_POSITION_INT time_boot_ms mapped by `f`.
fn boot_clock(dst: &Path, f: impl Fn(u32) -> u32) {
    rewrite(dst, |_, _, m| {
        if let Msg::GLOBAL_POSITION_INT(p) = m {
            p.time_boot_ms = f(p.time_boot_ms);
        }
    });
}

#[test]
fn an_unusable_vehicle_clock_fails_the_audit() {
    let dir = TempDir::new("clock");
    let (code, _, t) = replay(&recording(), &["--verify"]);
    assert!(!t.contains("unusable data"), "{t}");
    let sound = code;
    for (name, f) in [
        ("frozen", (|b: u32| b.min(60_000)) as fn(u32) -> u32),
        ("constant", |_| 5_000),
        ("zero", |_| 0),
        ("maximal", |_| u32::MAX),
    ] {
        let log = dir.join(&format!("{name}.tlog"));
        boot_clock(&log, f);
        let (code, _, t) = replay(&log, &["--verify"]);
        assert_eq!(code, Some(4), "{name}: {t}");
        assert!(
            t.contains("VIOLATION unusable data: vehicle 1:") && t.contains("P0 FAILS"),
            "{name}: {t}"
        );
    }
    // The sound log's verdict is its own (not the damage's).
    assert!(sound.is_some());
}

#[test]
fn a_plan_without_the_logs_vehicle_is_no_pass() {
    let dir = TempDir::new("empty-plan");
    let plan = dir.join("plan.json");
    std::fs::write(&plan, r#"{"cell_m": 10.0, "step_s": 4.0, "vehicles": []}"#).unwrap();
    let p = plan.to_str().unwrap();
    let (code, _, t) = replay(&recording(), &["--verify", "--plan", p, "--t0", "60"]);
    assert_eq!(code, Some(4), "{t}");
    assert!(t.contains("the plan has no vehicle"), "{t}");
    assert!(
        t.contains("vehicle 1 is in the log but not in the plan"),
        "{t}"
    );
    // A --t0 after the log's end is bad input.
    let (code, _, t) = replay(&recording(), &["--verify", "--plan", p, "--t0", "1e9"]);
    assert_eq!(code, Some(2), "{t}");
}

#[test]
fn one_damaged_first_timestamp_changes_nothing() {
    let dir = TempDir::new("first-ts");
    let log = dir.join("first.tlog");
    rewrite(&log, |i, ts, _| {
        if i == 0 {
            *ts = 0xFDFD_FDA4_EE7E_4DEA;
        }
    });
    // The same re-encoding without the damage is the reference.
    let clean = dir.join("clean.tlog");
    rewrite(&clean, |_, _, _| {});
    let (c0, out0, _) = replay(&clean, &[]);
    let (c1, out1, t1) = replay(&log, &[]);
    // The log now starts at its second record (the first one's true time
    // is unknown): the moment planned from moves by that gap, nothing else.
    let at = |s: &str| -> f64 {
        s.split("fleet state at ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let rest = |s: &str| s.lines().skip(1).collect::<Vec<_>>().join("\n");
    assert_eq!(c0, c1, "{t1}");
    assert!((at(&out0) - at(&out1)).abs() < 1.0, "{out0}\n{out1}");
    assert_eq!(rest(&out0), rest(&out1), "{t1}");
    assert_eq!(t1.matches("damaged timestamp").count(), 1, "{t1}");
    let (v0, vout0, _) = replay(&clean, &["--verify"]);
    let (v1, vout1, t) = replay(&log, &["--verify"]);
    assert_eq!(v0, v1, "{t}");
    assert_eq!(
        vout0.matches("VIOLATION").count(),
        vout1.matches("VIOLATION").count(),
        "{t}"
    );
    assert!(!vout1.contains(" -"), "a negative time: {vout1}");
    let span = |s: &str| -> f64 {
        s.split(" records, ")
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(
        (span(&vout0) - span(&vout1)).abs() < 1.0,
        "{vout0}\n{vout1}"
    );
}

#[test]
fn a_log_without_a_clock_is_not_planned_from_nor_passed() {
    let dir = TempDir::new("no-clock");
    for (name, f) in [
        (
            "equal",
            (|_: usize, _: u64| 1_700_000_000_000_000) as fn(usize, u64) -> u64,
        ),
        ("reversed", |i, t| t - 2 * 20_000 * i as u64),
    ] {
        let log = dir.join(&format!("{name}.tlog"));
        rewrite(&log, |i, ts, _| *ts = f(i, *ts));
        let (code, _, t) = replay(&log, &[]);
        assert_eq!(code, Some(2), "{name}: {t}");
        assert!(t.contains("cannot be planned from"), "{name}: {t}");
        let (code, _, t) = replay(&log, &["--verify"]);
        assert_eq!(code, Some(4), "{name}: {t}");
        assert!(t.contains("VIOLATION unusable data"), "{name}: {t}");
    }
}

/// A spoofed GLOBAL_POSITION_INT (lat = i32::MAX, lon = i32::MIN) is
/// dropped and named; a position 42 km out is refused with its distance.
#[test]
fn impossible_and_far_positions_are_refused() {
    let dir = TempDir::new("far");
    let spoof = dir.join("spoof.tlog");
    let mut n = 0;
    rewrite(&spoof, |_, _, m| {
        if let Msg::GLOBAL_POSITION_INT(p) = m
            && p.lat != 0
        {
            n += 1;
            if n == 100 {
                (p.lat, p.lon) = (i32::MAX, i32::MIN);
            }
        }
    });
    let (code, _, t) = replay(&spoof, &["--verify"]);
    assert_eq!(code, Some(4), "{t}");
    assert!(
        t.contains("1 GLOBAL_POSITION_INT with an impossible latitude"),
        "{t}"
    );
    let far = dir.join("far.tlog");
    rewrite(&far, |_, _, m| {
        if let Msg::GLOBAL_POSITION_INT(p) = m
            && p.lat != 0
        {
            p.lat += 3_800_000; // 0.38° north: about 42 km
        }
    });
    let (code, _, t) = replay(&far, &[]);
    assert_eq!(code, Some(2), "{t}");
    assert!(
        t.contains("vehicle 1: its recorded position is 42") && t.contains("max_range_m = 2000 m"),
        "{t}"
    );
}

/// Bad input is exit 2, said before anything waits, flies or opens a
/// socket (issue 15, item 9); huge numbers are printed short.
#[test]
fn bad_input_is_exit_2_before_anything_starts() {
    let dir = TempDir::new("bad-input");
    let mission = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_corpus/mission/two.plan");
    let m = mission.to_str().unwrap();
    let no_endpoints = dir.join("no-endpoints.toml");
    std::fs::write(
        &no_endpoints,
        "[terminal]\nlat_deg = 47.0\nlon_deg = 8.0\nalt_m = 400.0\n[grid]\ncell_m = 10.0\nstep_s = 4.0\n\
         [safety]\nepsilon_cells = 0.1\nrho_cells = 0.2\n[link]\nendpoints = []\n[[vehicle]]\nsysid = 1\ncell = [2, 0]\n",
    )
    .unwrap();
    let unwritable = dir.join("no-such-dir/out.plan");
    let missing = dir.join("missing.json");
    let url = "udpin:127.0.0.1:0";
    let rec = recording();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["demo", "--loss", "2"],
            "--loss must be in [0, 0.95], got 2",
        ),
        (
            vec!["demo", "--wind=-5"],
            "--wind must be in [0, 50] m/s, got -5",
        ),
        (vec!["demo", "--speedup", "0"], "--speedup"),
        (vec!["demo", "--speedup", "1e-300"], "got 1e-300"),
        (
            vec!["telemetry", "--url", url, "--duration", "NaN"],
            "--duration",
        ),
        (
            vec!["telemetry", "--url", url, "--duration", "0"],
            "--duration",
        ),
        (
            vec!["telemetry", "--url", url, "--duration", "1e19"],
            "got 1e19",
        ),
        (
            vec!["telemetry", "--url", url, "--wait-s", "1e300"],
            "--wait-s",
        ),
        (vec!["upload", "--url", url, "--sysid", "0", m], "sysid"),
        (
            vec!["upload", "--url", "udpout:256.1.1.1:5", "--sysid", "1", m],
            "not an IPv4 address",
        ),
        (
            vec![
                "upload",
                "--url",
                "serial:/dev/null:12345",
                "--sysid",
                "1",
                m,
            ],
            "not a standard rate",
        ),
        (
            vec![
                "download",
                "--url",
                url,
                "--sysid",
                "1",
                unwritable.to_str().unwrap(),
            ],
            "cannot be written",
        ),
        (vec!["spline", "--waypoints=-5,-3,-4,-1,0"], "monotonically"),
        (
            vec!["run", "--config", no_endpoints.to_str().unwrap()],
            "endpoints",
        ),
        (
            vec![
                "replay",
                rec.to_str().unwrap(),
                "--verify",
                "--plan",
                missing.to_str().unwrap(),
            ],
            "cannot read",
        ),
    ];
    for (args, says) in cases {
        let t0 = std::time::Instant::now();
        let o = mavdock().args(&args).output().unwrap();
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {t}");
        assert!(t.contains(says), "{args:?}: {t}");
        assert!(!t.contains("panicked"), "{t}");
        // Refused at once, not after a wait for a vehicle (--wait-s 10).
        assert!(
            t0.elapsed().as_secs_f64() < 5.0,
            "{args:?} took {:?}",
            t0.elapsed()
        );
    }
}
