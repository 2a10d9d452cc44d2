//! The `plan --json` document (a plain struct so later levels can add
//! fields: objective, pieces, min_separation_cells, ...) and the discrete
//! plan's print-out ([`render`]), which `plan`, `replay` and `run` share.

use serde::{Deserialize, Serialize};

use crate::hierarchy::discrete::hold::holds_lower_bound;
use crate::hierarchy::discrete::{DiscretePlan, HoldMethod, P2Report, Vehicle, VehiclePath};
use crate::hierarchy::grid::Cell;
use crate::hierarchy::spline::Piece;

/// The whole `plan --json` output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanJson {
    /// True when every vehicle docks with no holds.
    pub feasible: bool,
    /// `"refuse"` or `"hold"`.
    pub policy: String,
    /// Every Assumption 3.1 violation of the input fleet (under `hold` they
    /// were resolved by holds).
    pub blocked: Vec<BlockedJson>,
    /// One entry per planned vehicle, by start level then sysid.
    pub vehicles: Vec<VehicleJson>,
    /// Sysids of vehicles already in the terminal cell (not planned).
    pub docked: Vec<u32>,
    /// Sysids of vehicles left unplanned (blocked levels under `refuse`).
    pub unplanned: Vec<u32>,
    /// The P2 verdict on the plan.
    pub p2: P2Json,
    /// Grid step and cell size, so the steps and cells can be read in
    /// seconds and metres.
    pub step_s: f64,
    pub cell_m: f64,
    /// Level 1: the certified closest approach of the fleet's splines.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub separation: Option<crate::report::level1::SeparationJson>,
    /// From where the vehicles really were: who settles, why, the settle
    /// phase's length, the hazards ([`crate::report::level1::start_json`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<crate::report::level1::StartJson>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockedJson {
    pub level: u32,
    /// `quadrant`, `adjacent_quadrants` or `level`.
    pub rule: String,
    /// The region the rule counts in: `NE`, `NE+NW`, ..., `all`.
    pub region: String,
    pub vehicles: Vec<u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleJson {
    pub sysid: u32,
    pub start_cell: Cell,
    /// Start level (Manhattan distance to the terminal, cells).
    pub level: u32,
    /// The cell at every step from 0 to docking (a hold repeats the cell).
    pub cells: Vec<Cell>,
    /// Number of hold steps.
    pub holds: u32,
    /// The steps k at which the vehicle holds (cell k = cell k − 1).
    pub hold_steps: Vec<u32>,
    /// The step at which the vehicle reaches the terminal.
    pub dock_step: u32,
    /// Level 1: objective, max speed and acceleration, Hermite pieces.
    #[serde(default, skip_serializing_if = "Option::is_none", flatten)]
    pub level1: Option<crate::report::level1::Level1VehicleJson>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct P2Json {
    pub ok: bool,
    pub verdict: String,
    pub total_holds: u64,
    /// `"exact"` (minimum total holds) or `"heuristic"`, when holds were planned.
    pub hold_method: Option<String>,
    /// A lower bound on the total holds of any plan (at most four vehicles
    /// dock per step); equal to `total_holds` proves a heuristic optimal.
    pub holds_lower_bound: u64,
    pub violations: Vec<String>,
}

impl PlanJson {
    pub fn new(plan: &DiscretePlan, p2: &P2Report, cell_m: f64, step_s: f64) -> Self {
        let mut json = PlanJson::without_vehicles(plan, p2, cell_m, step_s);
        json.vehicles = plan.paths.iter().map(vehicle_json).collect();
        json
    }

    /// Everything but the per-vehicle entries (for [`Streamed`]).
    pub fn without_vehicles(plan: &DiscretePlan, p2: &P2Report, cell_m: f64, step_s: f64) -> Self {
        let starts: Vec<Vehicle> = plan
            .paths
            .iter()
            .map(|p| Vehicle {
                sysid: p.sysid,
                cell: p.start,
            })
            .chain(plan.unplanned.iter().copied())
            .collect();
        PlanJson {
            feasible: plan.feasible(),
            policy: plan.policy.to_string(),
            blocked: plan
                .blocked
                .iter()
                .map(|b| BlockedJson {
                    level: b.level,
                    rule: b.rule.as_str().to_string(),
                    region: b.region.clone(),
                    vehicles: b.vehicles.clone(),
                })
                .collect(),
            vehicles: Vec::new(),
            docked: plan.docked.iter().map(|v| v.sysid).collect(),
            unplanned: plan.unplanned.iter().map(|v| v.sysid).collect(),
            p2: P2Json {
                ok: p2.ok(),
                verdict: p2.verdict(),
                total_holds: p2.total_holds,
                hold_method: plan.hold_method.map(|m| {
                    match m {
                        crate::hierarchy::discrete::HoldMethod::Exact => "exact",
                        crate::hierarchy::discrete::HoldMethod::Heuristic => "heuristic",
                    }
                    .to_string()
                }),
                holds_lower_bound: holds_lower_bound(&starts),
                violations: p2.violations.iter().map(|v| v.to_string()).collect(),
            },
            step_s,
            cell_m,
            separation: None,
            start: None,
        }
    }
}

fn vehicle_json(p: &VehiclePath) -> VehicleJson {
    VehicleJson {
        sysid: p.sysid,
        start_cell: p.start,
        level: p.start.level(),
        cells: p.cells().collect(),
        holds: p.holds(),
        hold_steps: p.hold_steps(),
        dock_step: p.dock_step(),
        level1: None,
    }
}

/// One vehicle's Level 1 fields, borrowed: serialised as
/// [`crate::report::level1::Level1VehicleJson`] is.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Level1Fields<'a> {
    pub objective: f64,
    pub max_speed_mps: f64,
    pub max_accel_mps2: f64,
    pub pieces: &'a [Piece],
}

/// The `plan --json` document written vehicle by vehicle straight from the
/// plan, never held in memory: the same bytes as serialising the
/// [`PlanJson`] `head` with its `vehicles` filled in as [`PlanJson::new`]
/// and `report::level1::add_to_json` fill them. `level1(i)` gives the
/// Level 1 fields of `paths[i]`, if any.
pub struct Streamed<'a, F> {
    /// The document without its vehicles ([`PlanJson::without_vehicles`]).
    pub head: &'a PlanJson,
    pub paths: &'a [VehiclePath],
    pub level1: F,
}

impl<'a, F: Fn(usize) -> Option<Level1Fields<'a>>> Serialize for Streamed<'a, F> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let h = self.head;
        let mut st = s.serialize_struct("PlanJson", 11)?;
        st.serialize_field("feasible", &h.feasible)?;
        st.serialize_field("policy", &h.policy)?;
        st.serialize_field("blocked", &h.blocked)?;
        st.serialize_field(
            "vehicles",
            &Vehicles {
                paths: self.paths,
                level1: &self.level1,
            },
        )?;
        st.serialize_field("docked", &h.docked)?;
        st.serialize_field("unplanned", &h.unplanned)?;
        st.serialize_field("p2", &h.p2)?;
        st.serialize_field("step_s", &h.step_s)?;
        st.serialize_field("cell_m", &h.cell_m)?;
        match &h.separation {
            Some(sep) => st.serialize_field("separation", sep)?,
            None => st.skip_field("separation")?,
        }
        match &h.start {
            Some(start) => st.serialize_field("start", start)?,
            None => st.skip_field("start")?,
        }
        st.end()
    }
}

struct Vehicles<'a, 'f, F> {
    paths: &'a [VehiclePath],
    level1: &'f F,
}

impl<'a, F: Fn(usize) -> Option<Level1Fields<'a>>> Serialize for Vehicles<'a, '_, F> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((0..self.paths.len()).map(|i| vehicle_ref(self.paths, self.level1, i)))
    }
}

/// Vehicle `i`'s entry.
fn vehicle_ref<'a, F: Fn(usize) -> Option<Level1Fields<'a>>>(
    paths: &'a [VehiclePath],
    level1: &F,
    i: usize,
) -> VehicleRef<'a> {
    let p = &paths[i];
    VehicleRef {
        sysid: p.sysid,
        start_cell: p.start,
        level: p.start.level(),
        cells: Cells(p),
        holds: p.holds(),
        hold_steps: HoldSteps(p),
        dock_step: p.dock_step(),
        level1: level1(i),
    }
}

/// Vehicles serialised at once, in parallel, by [`Streamed::write_to`]:
/// a bound on the bytes held (a vehicle of a 10,000 fleet is up to half a
/// megabyte).
const VEHICLES_PER_BATCH: usize = 64;

impl<'a, F: Fn(usize) -> Option<Level1Fields<'a>> + Sync> Streamed<'a, F> {
    /// Writes the document to `w` as `serde_json::to_writer` writes it
    /// (compact, the same bytes), the vehicles serialised in parallel a
    /// batch at a time and written in order.
    pub fn write_to(&self, w: &mut impl std::io::Write) -> serde_json::Result<()> {
        use rayon::prelude::*;
        fn raw(w: &mut impl std::io::Write, b: &[u8]) -> serde_json::Result<()> {
            w.write_all(b).map_err(serde_json::Error::io)
        }
        // A key (with what precedes it) and its value.
        fn field(
            w: &mut impl std::io::Write,
            key: &[u8],
            value: &impl Serialize,
        ) -> serde_json::Result<()> {
            raw(w, key)?;
            serde_json::to_writer(w, value)
        }
        let h = self.head;
        field(w, b"{\"feasible\":", &h.feasible)?;
        field(w, b",\"policy\":", &h.policy)?;
        field(w, b",\"blocked\":", &h.blocked)?;
        raw(w, b",\"vehicles\":[")?;
        let n = self.paths.len();
        for from in (0..n).step_by(VEHICLES_PER_BATCH) {
            let batch: Vec<Vec<u8>> = (from..(from + VEHICLES_PER_BATCH).min(n))
                .into_par_iter()
                .map(|i| serde_json::to_vec(&vehicle_ref(self.paths, &self.level1, i)))
                .collect::<serde_json::Result<_>>()?;
            for (k, bytes) in batch.iter().enumerate() {
                if from + k > 0 {
                    raw(w, b",")?;
                }
                raw(w, bytes)?;
            }
        }
        field(w, b"],\"docked\":", &h.docked)?;
        field(w, b",\"unplanned\":", &h.unplanned)?;
        field(w, b",\"p2\":", &h.p2)?;
        field(w, b",\"step_s\":", &h.step_s)?;
        field(w, b",\"cell_m\":", &h.cell_m)?;
        if let Some(sep) = &h.separation {
            field(w, b",\"separation\":", sep)?;
        }
        if let Some(start) = &h.start {
            field(w, b",\"start\":", start)?;
        }
        raw(w, b"}")
    }
}

/// A [`VehicleJson`] borrowing its path.
#[derive(Serialize)]
struct VehicleRef<'a> {
    sysid: u32,
    start_cell: Cell,
    level: u32,
    cells: Cells<'a>,
    holds: u32,
    hold_steps: HoldSteps<'a>,
    dock_step: u32,
    #[serde(skip_serializing_if = "Option::is_none", flatten)]
    level1: Option<Level1Fields<'a>>,
}

/// A path's cells at every step, expanded as they are written.
struct Cells<'a>(&'a VehiclePath);

impl Serialize for Cells<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.cells())
    }
}

/// [`VehiclePath::hold_steps`], expanded as they are written.
struct HoldSteps<'a>(&'a VehiclePath);

impl Serialize for HoldSteps<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut k = 0;
        s.collect_seq(self.0.runs.iter().flat_map(|r| {
            let from = k;
            k += r.len;
            let held = if r.is_hold() { r.len } else { 0 };
            from + 1..=from + held
        }))
    }
}

/// The human-readable plan (`plan`'s print-out, `run --progress`): per
/// level, each vehicle's cells and holds; the blocked levels; one line with
/// the P2 verdict.
pub fn render(plan: &DiscretePlan, p2: &P2Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "policy {}: {} planned, {} docked at start, {} unplanned",
        plan.policy,
        plan.paths.len(),
        plan.docked.len(),
        plan.unplanned.len()
    );
    for v in &plan.docked {
        let _ = writeln!(s, "  vehicle {} is in the terminal cell: docked", v.sysid);
    }
    let mut levels: Vec<u32> = plan
        .paths
        .iter()
        .map(|p| p.start.level())
        .chain(plan.unplanned.iter().map(|v| v.cell.level()))
        .collect();
    levels.sort_unstable();
    levels.dedup();
    for level in levels {
        let _ = writeln!(s, "level {level}:");
        for b in plan.blocked.iter().filter(|b| b.level == level) {
            let _ = writeln!(s, "  BLOCKED {b}");
        }
        for p in plan.paths.iter().filter(|p| p.start.level() == level) {
            // A cell held for n steps prints once as `(x, y)×n`.
            let all: Vec<_> = p.cells().collect();
            let cells: Vec<String> = all
                .chunk_by(|a, b| a == b)
                .map(|run| match run.len() {
                    1 => run[0].to_string(),
                    n => format!("{}×{n}", run[0]),
                })
                .collect();
            let holds = match p.holds() {
                0 => String::new(),
                h => format!(" [holds {h} at steps {}]", ranges(&p.hold_steps())),
            };
            let _ = writeln!(
                s,
                "  vehicle {} dock step {}{}: {}",
                p.sysid,
                p.dock_step(),
                holds,
                cells.join(" ")
            );
        }
        for v in plan.unplanned.iter().filter(|v| v.cell.level() == level) {
            let _ = writeln!(
                s,
                "  vehicle {} at {}: not planned (level blocked)",
                v.sysid, v.cell
            );
        }
    }
    if let Some(m) = plan.hold_method {
        let starts: Vec<Vehicle> = plan
            .paths
            .iter()
            .map(|p| Vehicle {
                sysid: p.sysid,
                cell: p.start,
            })
            .collect();
        let bound = holds_lower_bound(&starts);
        let total = plan.total_holds();
        let how = match m {
            HoldMethod::Exact => "the exact minimum",
            HoldMethod::Heuristic if total == bound => "heuristic, minimal: equals the lower bound",
            HoldMethod::Heuristic => "heuristic, not proven minimal",
        };
        let _ = writeln!(
            s,
            "holds: {total} step(s) in total ({how}; lower bound {bound}: at most 4 dock per step)"
        );
    }
    let _ = writeln!(s, "{}", p2.verdict());
    s
}

/// `1-3, 7, 9-10` for the sorted steps [1, 2, 3, 7, 9, 10].
fn ranges(steps: &[u32]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < steps.len() {
        let mut j = i;
        while j + 1 < steps.len() && steps[j + 1] == steps[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            steps[i].to_string()
        } else {
            format!("{}-{}", steps[i], steps[j])
        });
        i = j + 1;
    }
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hierarchy::discrete::{self, Policy, fleets};
    use crate::hierarchy::spline::Piece;

    #[test]
    fn ranges_compress_runs() {
        assert_eq!(ranges(&[1, 2, 3, 7, 9, 10]), "1-3, 7, 9-10");
        assert_eq!(ranges(&[]), "");
    }

    #[test]
    fn parallel_writer_writes_what_serde_json_writes() {
        // More vehicles than a batch, with and without Level 1 fields and
        // the optional fields, so batch boundaries and separators are met.
        let vehicles = fleets::random_fleet(3, 3 * VEHICLES_PER_BATCH + 5, 14);
        let plan = discrete::plan(&vehicles, Policy::Hold).unwrap();
        let p2 = discrete::p2_for_fleet(&plan, &vehicles);
        let piece = Piece {
            t0: 0.0,
            t1: 0.5,
            p0: [-1.25, 3.0],
            v0: [0.1, -0.0],
            p1: [1e-17, 2.0],
            v1: [0.0, 1.0 / 3.0],
        };
        let pieces = vec![piece; 3];
        for with_level1 in [false, true] {
            let mut head = PlanJson::without_vehicles(&plan, &p2, 5.0, 1.5);
            if with_level1 {
                head.separation = Some(crate::report::level1::SeparationJson {
                    min_separation_cells: 0.75,
                    pair: [3, 9],
                    t_steps: 2.5,
                    required_cells: 0.4,
                    separation_rounds: 1,
                });
            }
            let level1 = |i: usize| {
                (with_level1 && i % 3 != 1).then(|| Level1Fields {
                    objective: i as f64 / 7.0,
                    max_speed_mps: 2.0,
                    max_accel_mps2: 0.1 * i as f64,
                    pieces: &pieces[..i % 4],
                })
            };
            let streamed = Streamed {
                head: &head,
                paths: &plan.paths,
                level1,
            };
            let mut written = Vec::new();
            streamed.write_to(&mut written).unwrap();
            assert_eq!(
                String::from_utf8(written).unwrap(),
                serde_json::to_string(&streamed).unwrap()
            );
        }
    }
}
