//! One `mavdock demo` flight (CLI), shared by the tests of this file, then
//! the audits of its outputs:
//! - `verify` on the SITL's ground truth passes P0; a truth file doctored to
//!   put two vehicles too close fails with exit 4, naming the pair;
//! - `replay --verify` on its tlog (against the report's plan, and from the
//!   grid alone) and `verify --tlog` find no violation; a tlog whose
//!   GLOBAL_POSITION_INT frames of one vehicle are rewritten (CRC
//!   recomputed) to fly it next to another fails with exit 4 naming the pair
//!   and the time; a damaged copy is still audited, with a warning;
//! - `replay` plans from the logged fleet state the plan the flight flew.

mod cli_common;

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

use cli_common::{mavdock, text};

use mavdock::link::Msg;
use mavdock::link::tlog::{TlogEvent, TlogReader, TlogWriter};

/// The demo's output folder, flown once for every test here.
fn flight() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = cli_common::shared_dir("flight");
        let out = mavdock()
            .args(["demo", "--quiet", "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0), "{}", text(&out));
        assert!(String::from_utf8_lossy(&out.stdout).contains("sysid"));
        dir
    })
}

#[test]
fn demo_outputs_verify_and_a_doctored_truth_is_caught() {
    let dir = flight();
    for f in ["report.json", "flight.tlog", "flight.svg", "truth.csv"] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    for k in [
        "config",
        "plan",
        "vehicles",
        "min_separation_m",
        "violations",
    ] {
        assert!(report.get(k).is_some(), "report has {k}");
    }

    let verify = |truth: &Path| {
        mavdock()
            .args(["verify", "--report"])
            .arg(dir.join("report.json"))
            .arg("--truth")
            .arg(truth)
            .output()
            .unwrap()
    };
    let ok = verify(&dir.join("truth.csv"));
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stdout)
    );

    // Doctor: vehicle 16 (starts at (3, 3), 42 m out) is moved onto vehicle
    // 8's true position (3, 1) at every instant both are in the record.
    let csv = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    let mut of8 = std::collections::HashMap::new();
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if f[1] == "8" {
            of8.insert(f[0].to_string(), (f[2].to_string(), f[3].to_string()));
        }
    }
    let doctored: Vec<String> = csv
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
            if f.get(1).map(String::as_str) == Some("16")
                && let Some((e, n)) = of8.get(&f[0])
            {
                f[2] = format!("{}", e.parse::<f64>().unwrap() + 0.5);
                f[3] = n.clone();
            }
            f.join(",")
        })
        .collect();
    let bad = dir.join("doctored.csv");
    std::fs::write(&bad, doctored.join("\n")).unwrap();
    let caught = verify(&bad);
    let text = String::from_utf8_lossy(&caught.stdout);
    assert_eq!(caught.status.code(), Some(4), "{text}");
    assert!(text.contains("vehicles 8 and 16"), "{text}");
}

fn replay(args: &[&str], log: &Path) -> Output {
    mavdock()
        .arg("replay")
        .arg(log)
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn replay_verify_passes_the_flown_tlog_against_the_plan_and_the_grid() {
    let dir = flight();
    let report = dir.join("report.json");
    let log = dir.join("flight.tlog");
    let planned = replay(&["--verify", "--plan", report.to_str().unwrap()], &log);
    let t = text(&planned);
    assert_eq!(planned.status.code(), Some(0), "{t}");
    assert!(t.contains("P0 holds") && !t.contains("VIOLATION"), "{t}");
    // Every planned vehicle was audited (16 in the default fleet).
    assert!(t.contains("vehicle 16: docked at step 6"), "{t}");
    let grid = replay(&["--verify"], &log);
    assert_eq!(grid.status.code(), Some(0), "{}", text(&grid));
    let v = mavdock()
        .args(["verify", "--report"])
        .arg(&report)
        .arg("--tlog")
        .arg(&log)
        .output()
        .unwrap();
    assert_eq!(v.status.code(), Some(0), "{}", text(&v));
}

/// Rewrites every GLOBAL_POSITION_INT of vehicle `moved` to vehicle
/// `onto`'s latest position plus 0.5 m east (re-encoded: a fresh CRC);
/// returns how many frames were rewritten.
fn doctor(src: &Path, dst: &Path, moved: u32, onto: u32) -> usize {
    let mut r = TlogReader::open(src).unwrap();
    let mut w = TlogWriter::create(dst).unwrap();
    let mut latest: Option<(i32, i32)> = None;
    let mut n = 0;
    while let Some(ev) = r.next_event().unwrap() {
        let TlogEvent::Record(rec) = ev else { continue };
        if let Ok(Msg::GLOBAL_POSITION_INT(p)) = &rec.message {
            if rec.header.system_id == onto && (p.lat, p.lon) != (0, 0) {
                latest = Some((p.lat, p.lon));
            }
            if rec.header.system_id == moved
                && let Some((lat, lon)) = latest
            {
                let mut q = p.clone();
                // 0.5 m east at this latitude, in 1e-7 degrees.
                let m_per_e7 = 0.011_132 * (f64::from(lat) * 1e-7).to_radians().cos();
                q.lat = lat;
                q.lon = lon + (0.5 / m_per_e7).round() as i32;
                w.write_message(
                    rec.timestamp_us,
                    rec.header,
                    rec.version,
                    &Msg::GLOBAL_POSITION_INT(q),
                )
                .unwrap();
                n += 1;
                continue;
            }
        }
        w.write_frame(rec.timestamp_us, r.last_frame()).unwrap();
    }
    w.flush().unwrap();
    n
}

#[test]
fn replay_verify_catches_a_doctored_tlog_with_pair_and_time() {
    let dir = flight();
    let report = dir.join("report.json");
    let bad = dir.join("doctored.tlog");
    // Vehicle 16 (starts at (3, 3)) moved onto vehicle 8 (starts at (3, 1)).
    let n = doctor(&dir.join("flight.tlog"), &bad, 16, 8);
    assert!(n > 100, "{n} frames rewritten");
    for args in [
        vec!["--verify", "--plan", report.to_str().unwrap()],
        vec!["--verify"],
    ] {
        let o = replay(&args, &bad);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(4), "{args:?}: {t}");
        let line = t
            .lines()
            .find(|l| l.starts_with("VIOLATION vehicles 8 and 16"))
            .unwrap_or_else(|| panic!("{args:?}: no separation violation of 8 and 16: {t}"));
        // The distance, and the moment on the log's clock and on both
        // vehicles' own clocks.
        assert!(line.contains(" m)"), "{line}");
        assert!(line.contains("s since log start"), "{line}");
        assert!(
            line.contains("vehicle 8 clock") && line.contains("vehicle 16 clock"),
            "{line}"
        );
        let t_s: f64 = line
            .split("[at ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("a time in {line}"));
        let end_s: f64 = t
            .lines()
            .find(|l| l.starts_with("audit of"))
            .and_then(|l| l.split(" records, ").nth(1))
            .and_then(|r| r.split(' ').next())
            .and_then(|x| x.parse().ok())
            .unwrap();
        assert!(t_s > 0.0 && t_s < end_s, "{t_s} within the log's {end_s} s");
    }
    let v = mavdock()
        .args(["verify", "--report"])
        .arg(&report)
        .arg("--tlog")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(v.status.code(), Some(4), "{}", text(&v));
    assert!(text(&v).contains("VIOLATION vehicles 8 and 16"));
}

#[test]
fn a_damaged_tlog_is_still_audited_with_a_warning_naming_the_bytes() {
    let dir = flight();
    let mut bytes = std::fs::read(dir.join("flight.tlog")).unwrap();
    let at = bytes.len() / 2;
    bytes.splice(at..at + 40, [0xFDu8; 25]);
    let damaged = dir.join("damaged.tlog");
    std::fs::write(&damaged, &bytes).unwrap();
    let report = dir.join("report.json");
    let o = replay(&["--verify", "--plan", report.to_str().unwrap()], &damaged);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let warning = err
        .lines()
        .find(|l| l.starts_with("warning:") && l.contains("skipped bytes"))
        .unwrap_or_else(|| panic!("a warning: {err}"));
    // The skipped range covers the start of the damage; resynchronisation
    // may pick up a frame inside it whose timestamp bytes were hit, which
    // is said and must not stretch the log's time.
    let range = warning.split("skipped bytes ").nth(1).unwrap();
    let (from, rest) = range.split_once("..").unwrap();
    let to: usize = rest.split(' ').next().unwrap().parse().unwrap();
    let from: usize = from.parse().unwrap();
    assert!(from <= at && to > at, "{warning}");
    let span = |o: &Output| -> (u64, f64) {
        let t = text(o);
        let l = t
            .lines()
            .find(|l| l.starts_with("audit of"))
            .unwrap()
            .to_string();
        let rest = l.split("): ").nth(1).unwrap();
        let (n, rest) = rest.split_once(" records, ").unwrap();
        (
            n.parse().unwrap(),
            rest.split(' ').next().unwrap().parse().unwrap(),
        )
    };
    let clean = replay(
        &["--verify", "--plan", report.to_str().unwrap()],
        &dir.join("flight.tlog"),
    );
    let (n_clean, s_clean) = span(&clean);
    let (n_damaged, s_damaged) = span(&o);
    assert!(
        n_damaged < n_clean && n_damaged + 3 >= n_clean,
        "{n_damaged} of {n_clean} records"
    );
    assert_eq!(s_damaged, s_clean, "the log's duration");
}

#[test]
fn replay_plans_from_the_logged_fleet_the_plan_that_was_flown() {
    let dir = flight();
    let json = dir.join("replay-plan.json");
    let o = replay(
        &["--json", json.to_str().unwrap()],
        &dir.join("flight.tlog"),
    );
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(
        t.contains("sysids used: 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16"),
        "{t}"
    );
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let flown = report["plan"]["vehicles"].as_array().unwrap();
    let replanned = plan["vehicles"].as_array().unwrap();
    assert_eq!(replanned.len(), flown.len());
    for f in flown {
        let r = replanned
            .iter()
            .find(|r| r["sysid"] == f["sysid"])
            .unwrap_or_else(|| panic!("vehicle {} has a plan", f["sysid"]));
        assert_eq!(r["cells"], f["cells"], "vehicle {}", f["sysid"]);
        assert!(!r["pieces"].as_array().unwrap().is_empty());
    }
    // An explicit --at a little later (still on the ground): the moment is
    // the one asked for, and the plan the same.
    let default_at: f64 = t
        .split("fleet state at ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap();
    let at = format!("{:.3}", default_at + 0.05);
    let json2 = dir.join("replay-plan-at.json");
    let o = replay(
        &["--at", &at, "--json", json2.to_str().unwrap()],
        &dir.join("flight.tlog"),
    );
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.contains(&format!("fleet state at {at} s")), "{t}");
    let plan2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json2).unwrap()).unwrap();
    let cells = |p: &serde_json::Value| {
        p["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| (v["sysid"].clone(), v["cells"].clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(cells(&plan2), cells(&plan));
}

/// Seconds since the log's first record at which vehicle `sysid` first
/// reported a time_boot_ms of at least `boot_ms`: read straight from the
/// tlog's receive stamps, not through the audit's clock fits.
fn log_time_of(log: &Path, sysid: u32, boot_ms: f64) -> f64 {
    let mut r = TlogReader::open(log).unwrap();
    let mut first = None;
    while let Some(ev) = r.next_event().unwrap() {
        let TlogEvent::Record(rec) = ev else { continue };
        let first_us = *first.get_or_insert(rec.timestamp_us);
        if let Ok(Msg::GLOBAL_POSITION_INT(p)) = &rec.message
            && rec.header.system_id == sysid
            && f64::from(p.time_boot_ms) >= boot_ms
        {
            return (rec.timestamp_us - first_us) as f64 / 1e6;
        }
    }
    panic!("vehicle {sysid} never reached {boot_ms} ms");
}

#[test]
fn replay_verify_passes_against_a_plan_json_given_plan_time_0_and_fails_off_it() {
    let dir = flight();
    let log = dir.join("flight.tlog");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    // The report's `plan` is a `plan --json` document.
    let plan = dir.join("plan-only.json");
    std::fs::write(&plan, report["plan"].to_string()).unwrap();
    let t0_boot_ms = report["vehicles"][0]["mission_start_time_boot_ms"]
        .as_f64()
        .unwrap();
    let sysid = report["vehicles"][0]["sysid"].as_u64().unwrap() as u32;
    let t0 = log_time_of(&log, sysid, t0_boot_ms);
    let run = |t0: Option<f64>, plan: &Path| {
        let mut c = mavdock();
        c.arg("replay")
            .arg(&log)
            .args(["--verify", "--plan"])
            .arg(plan);
        if let Some(t0) = t0 {
            c.args(["--t0", &format!("{t0:.3}")]);
        }
        c.output().unwrap()
    };
    let ok = run(Some(t0), &plan);
    let t = text(&ok);
    assert_eq!(ok.status.code(), Some(0), "t0 {t0}: {t}");
    assert!(
        t.contains("P0 holds") && t.contains("vehicle 16: docked at step 6"),
        "{t}"
    );
    // One step late (at 10x, a step of vehicle time is a tenth in the
    // log): vehicles are a cell off their plan at every step.
    let step_log_s = report["config"]["step_s"].as_f64().unwrap() / 10.0;
    let late = run(Some(t0 + step_log_s), &plan);
    let t = text(&late);
    assert_eq!(late.status.code(), Some(4), "{t}");
    assert!(t.contains("VIOLATION"), "{t}");
    // Without --t0 a plan --json has no start; --t0 with a run report is
    // refused too: both bad input naming the file.
    for (t0, file) in [(None, &plan), (Some(t0), &dir.join("report.json"))] {
        let o = run(t0, file);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "{t}");
        assert!(
            t.contains(&file.display().to_string()) && t.contains("--t0"),
            "{t}"
        );
    }
}
