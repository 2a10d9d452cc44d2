//! A flown flight as one self-contained HTML file: the plan of a run report
//! and the flown tracks (the monitor's telemetry, a tlog or the SITL's
//! ground truth) embedded as JSON, played back by the live page's drawing
//! code with a time slider (`#t=STEPS` or `#t=end` in the URL opens it at
//! that moment).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, anyhow};
use serde::Serialize;

use crate::bridge::live::{PlanVehicle, PlanView};
use crate::bridge::monitor::FlightResult;
use crate::hierarchy::flight::Track;
use crate::report::plan::PlanJson;

/// Track points kept per vehicle: a point is dropped when it moved less
/// than this from the last one kept (cells), came less than [`KEEP_STEPS`]
/// after it, and is not the last.
const KEEP_CELLS: f64 = 0.01;
const KEEP_STEPS: f64 = 0.1;

/// One vehicle's flight.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecordedVehicle {
    pub sysid: u32,
    /// `[t_steps, x_cells, y_cells]`, by time.
    pub track: Vec<[f64; 3]>,
    pub held_at: Option<f64>,
    pub held_reason: Option<String>,
    pub lost_at: Option<f64>,
    pub lost_reason: Option<String>,
    /// The step P0 found it docked at.
    pub docked_step: Option<u32>,
    /// How its flight ended (docked, held, lost, flying).
    pub status: Option<String>,
    pub events: Vec<String>,
}

/// The flight for the player.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Recording {
    pub t_min: f64,
    pub t_max: f64,
    /// Where the tracks come from.
    pub source: String,
    pub verdict: Option<String>,
    pub vehicles: Vec<RecordedVehicle>,
}

/// The number in "... t = 2.35 steps ...".
fn event_t(e: &str) -> Option<f64> {
    let rest = &e[e.find("t = ")? + 4..];
    rest.split_whitespace().next()?.parse().ok()
}

/// The plan view of a run report (`run --report`, `demo`'s report.json).
pub fn plan_of_report(r: &serde_json::Value) -> anyhow::Result<PlanView> {
    let c = &r["config"];
    let num = |k: &str| {
        c[k].as_f64()
            .ok_or_else(|| anyhow!("report: missing or invalid `config.{k}`"))
    };
    let plan: PlanJson = serde_json::from_value(r["plan"].clone())
        .map_err(|e| anyhow!("report: invalid `plan`: {e}"))?;
    Ok(PlanView {
        cell_m: num("cell_m")?,
        step_s: num("step_s")?,
        epsilon_cells: num("epsilon_cells")?,
        rho_cells: num("rho_cells")?,
        vehicles: plan
            .vehicles
            .iter()
            .map(|v| PlanVehicle {
                sysid: v.sysid,
                cells: v.cells.clone(),
                dock_step: v.dock_step,
                holds: v.holds,
                pieces: v
                    .level1
                    .as_ref()
                    .map(|l| l.pieces.clone())
                    .unwrap_or_default(),
            })
            .collect(),
        docked: plan.docked.clone(),
        unplanned: plan.unplanned.clone(),
    })
}

/// The recording of `tracks` (plan time, cells) with what the report says
/// of each vehicle (statuses, holds, events, docking).
pub fn recording(r: &serde_json::Value, tracks: &[Track], source: &str) -> Recording {
    let mut by: BTreeMap<u32, RecordedVehicle> = BTreeMap::new();
    for v in r["vehicles"].as_array().into_iter().flatten() {
        let Some(sysid) = v["sysid"].as_u64() else {
            continue;
        };
        let events: Vec<String> = v["events"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|e| e.as_str().map(str::to_string))
            .collect();
        let held = events.iter().find(|e| e.starts_with("held at"));
        let lost = events.iter().find(|e| e.starts_with("link lost"));
        by.insert(
            sysid as u32,
            RecordedVehicle {
                sysid: sysid as u32,
                track: Vec::new(),
                held_at: held
                    .and_then(|e| event_t(e))
                    .or_else(|| v["abandoned"].as_str().and_then(event_t)),
                held_reason: held.cloned(),
                lost_at: lost.and_then(|e| event_t(e)),
                lost_reason: lost.cloned(),
                docked_step: v["docked_step"].as_u64().map(|d| d as u32),
                status: v["status"].as_str().map(str::to_string),
                events,
            },
        );
    }
    for t in tracks {
        let e = by.entry(t.sysid).or_insert_with(|| RecordedVehicle {
            sysid: t.sysid,
            track: Vec::new(),
            held_at: None,
            held_reason: None,
            lost_at: None,
            lost_reason: None,
            docked_step: None,
            status: None,
            events: Vec::new(),
        });
        let n = t.points.len();
        for (i, p) in t.points.iter().enumerate() {
            let keep = e.track.last().is_none_or(|q: &[f64; 3]| {
                i + 1 == n
                    || p.t_steps - q[0] >= KEEP_STEPS
                    || (q[1] - p.pos_cells[0]).hypot(q[2] - p.pos_cells[1]) >= KEEP_CELLS
            });
            if keep && e.track.last().is_none_or(|q| p.t_steps > q[0]) {
                e.track.push([p.t_steps, p.pos_cells[0], p.pos_cells[1]]);
            }
        }
    }
    let vehicles: Vec<RecordedVehicle> = by.into_values().collect();
    let times = vehicles.iter().flat_map(|v| v.track.iter().map(|p| p[0]));
    let (lo, hi) = times.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
        (a.min(t), b.max(t))
    });
    let (t_min, t_max) = if lo.is_finite() { (lo, hi) } else { (0.0, 0.0) };
    let docked = vehicles
        .iter()
        .filter(|v| v.status.as_deref() == Some("docked"))
        .count();
    let violations = r["violations"].as_array().map_or(0, Vec::len);
    let verdict = match r["stopped"].as_str() {
        Some(why) => Some(format!("not flown: {why}")),
        None => Some(format!(
            "{docked} of {} docked, {violations} violation(s), min separation {}",
            vehicles.len(),
            r["min_separation_m"]
                .as_f64()
                .map_or("-".to_string(), |m| format!("{m:.2} m"))
        )),
    };
    Recording {
        t_min,
        t_max,
        source: source.to_string(),
        verdict,
        vehicles,
    }
}

/// The monitor's tracks of a flight.
pub fn flight_tracks(flight: &FlightResult) -> Vec<Track> {
    flight.vehicles.iter().map(|v| v.track.clone()).collect()
}

/// The self-contained HTML of a recorded flight.
pub fn html(title: &str, plan: &PlanView, rec: &Recording) -> String {
    super::page(
        title,
        &serde_json::json!({
            "mode": "recorded",
            "title": title,
            "plan": plan,
            "state": null,
            "recording": rec,
        }),
    )
}

/// Tracks from the SITL's ground truth CSV, on each vehicle's plan clock
/// (the report's per-vehicle start time; vehicles without one are left out).
pub fn truth_tracks(
    path: &Path,
    t0_s: &BTreeMap<u32, f64>,
    cell_m: f64,
    step_s: f64,
) -> anyhow::Result<Vec<Track>> {
    let csv =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut tracks: BTreeMap<u32, Vec<crate::hierarchy::flight::TrackPoint>> = BTreeMap::new();
    for (n, line) in csv.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |i: usize| -> anyhow::Result<f64> {
            f.get(i)
                .and_then(|x| x.parse::<f64>().ok())
                .ok_or_else(|| anyhow!("{} line {}: bad field {i}", path.display(), n + 1))
        };
        let sysid = parse(1)? as u32;
        let Some(t0) = t0_s.get(&sysid) else { continue };
        tracks
            .entry(sysid)
            .or_default()
            .push(crate::hierarchy::flight::TrackPoint {
                t_steps: (parse(0)? - t0) / step_s,
                pos_cells: [parse(2)? / cell_m, parse(3)? / cell_m],
            });
    }
    Ok(tracks
        .into_iter()
        .map(|(sysid, points)| Track { sysid, points })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::flight::TrackPoint;

    #[test]
    fn event_times_are_read() {
        assert_eq!(
            event_t("held at t = 2.35 steps: tracking error"),
            Some(2.35)
        );
        assert_eq!(event_t("link lost at t = -0.50 steps"), Some(-0.5));
        assert_eq!(event_t("no time here"), None);
    }

    #[test]
    fn recording_takes_holds_docking_and_thins_tracks() {
        let r = serde_json::json!({
            "vehicles": [
                {"sysid": 2, "status": "held", "docked_step": null,
                 "events": ["held at t = 1.50 steps: its plan passes near vehicle 3"]},
                {"sysid": 3, "status": "docked", "docked_step": 4, "events": []}
            ],
            "violations": [],
            "min_separation_m": 7.5
        });
        let pts = |xs: &[(f64, f64)]| {
            xs.iter()
                .map(|&(t, x)| TrackPoint {
                    t_steps: t,
                    pos_cells: [x, 0.0],
                })
                .collect()
        };
        let tracks = vec![
            Track {
                sysid: 2,
                points: pts(&[
                    (-0.2, 2.0),
                    (-0.15, 2.0),
                    (-0.12, 2.001),
                    (1.0, 2.0),
                    (1.05, 1.5),
                    (2.0, 1.4),
                ]),
            },
            Track {
                sysid: 3,
                points: pts(&[(0.0, 4.0), (4.2, 0.0)]),
            },
        ];
        let rec = recording(&r, &tracks, "test");
        assert_eq!((rec.t_min, rec.t_max), (-0.2, 4.2));
        let v2 = &rec.vehicles[0];
        assert_eq!(v2.held_at, Some(1.5));
        // -0.15 and -0.12 moved less than KEEP_CELLS, less than KEEP_STEPS
        // after -0.2; 1.0 did not move but came KEEP_STEPS later.
        let times: Vec<f64> = v2.track.iter().map(|p| p[0]).collect();
        assert_eq!(times, [-0.2, 1.0, 1.05, 2.0]);
        assert_eq!(rec.vehicles[1].docked_step, Some(4));
        assert_eq!(
            rec.verdict.as_deref(),
            Some("1 of 2 docked, 0 violation(s), min separation 7.50 m")
        );
    }
}
