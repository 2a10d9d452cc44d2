//! `replay`: a recorded flight (tlog) as data, and the tlog played back.
//!
//! - [`Recording`]: per vehicle its GLOBAL_POSITION_INT samples (never a
//!   lat = lon = 0 pre-fix sample), each on the vehicle's own clock
//!   (time_boot_ms) and on the log's common clock.
//! - [`Recording::state_at`]: the fleet state (position, velocity) at any
//!   moment, to plan from as if live.
//! - [`audit`]: Def. 2.2 on the recorded positions, against a run report's
//!   plan or from the grid alone ([`crate::hierarchy::flight`] does the
//!   checking).
//! - [`play`]: the recorded frames re-sent byte for byte with their original
//!   timing (scaled), like MAVProxy's mavplayback.
//!
//! Time bases. The tlog's receive timestamps are one clock for every vehicle
//! (the ground station's), but they carry the network's jitter; time_boot_ms
//! is smooth but each vehicle's own (real vehicles boot at different moments
//! and their clocks drift; a SITL at a speed-up runs faster than the log's
//! clock). So each vehicle's clock is mapped onto the log's by a
//! least-squares line `log_s = offset_s + rate · boot_s` fitted over all its
//! samples ([`ClockFit`]): positions of two vehicles are compared at the
//! same moment of the common clock, while the approach to the plan is
//! judged on each vehicle's own clock, where its plan time 0 (the run
//! report's per-vehicle start) lives. Between samples positions are linear,
//! as P0 interpolates them.
//!
//! Which systems are vehicles is [`crate::link::fleet::Fleet`]'s rule, as
//! live: an autopilot HEARTBEAT of a vehicle MAV_TYPE (not a GCS, tracker,
//! gimbal, camera, ...), from a system id that is not the bridge's own.
//!
//! Depends on config, geo, hierarchy, link (tlog, fleet, endpoint) and tokio
//! for [`play`] only.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::exit::{self, Coded};
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::{DiscretePlan, Vehicle};
use crate::hierarchy::flight::{
    P0Params, P0Report, P0Violation, Track, TrackPoint, grid_alone, lerp, p0_clocks,
};
use crate::hierarchy::grid::{TERMINAL, z_enu};
use crate::link::Msg;
use crate::link::endpoint::{self, EndpointSpec};
use crate::link::fleet::Fleet;
use crate::link::tlog::{SkipReason, TimeRepair, TlogError, TlogEvent, TlogReader, TlogRecord};
use crate::planner::StartState;

/// What replay cannot do with a log.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: {source}")]
    Tlog {
        path: PathBuf,
        #[source]
        source: TlogError,
    },
    #[error("{path}: no valid MAVLink record in {bytes} bytes (corrupt or not a tlog)")]
    NoRecords { path: PathBuf, bytes: u64 },
    #[error("{path}: no vehicle with a GPS position in the log (systems heard: {heard:?})")]
    NoVehicles { path: PathBuf, heard: Vec<u8> },
    #[error("--at {} s is outside the log (0 to {end_s:.3} s)", crate::num::show(*at_s))]
    AtOutside { at_s: f64, end_s: f64 },
    #[error("at t = {at_s:.3} s no vehicle has a position yet (first at {first_s:.3} s)")]
    NothingAt { at_s: f64, first_s: f64 },
    #[error("vehicle {sysid}: {what}")]
    Vehicle { sysid: u8, what: String },
    #[error("{path}: the log cannot be planned from: {}", faults.join("; "))]
    Unusable { path: PathBuf, faults: Vec<String> },
    #[error("--rate must be in [0.001, 1e6], got {}", crate::num::show(*.0))]
    Rate(f64),
    #[error(transparent)]
    Endpoint(#[from] crate::link::endpoint::EndpointError),
}

impl Coded for ReplayError {
    fn exit_code(&self) -> u8 {
        match self {
            ReplayError::Endpoint(e) => e.exit_code(),
            // An unreadable or empty log is bad input, like a corrupt file.
            _ => exit::BAD_INPUT,
        }
    }
}

/// One GLOBAL_POSITION_INT sample with a fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Receive time, seconds since the log's first record.
    pub recv_s: f64,
    /// The vehicle's own clock (time_boot_ms), seconds.
    pub boot_s: f64,
    /// Horizontal position in the terminal's ENU frame, metres.
    pub enu_m: [f64; 2],
    /// Horizontal velocity east, north, m/s.
    pub vel_enu_mps: [f64; 2],
}

/// A vehicle clock mapped onto the log's: `log_s = offset_s + rate · boot_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockFit {
    pub offset_s: f64,
    /// Log seconds per vehicle second (0.1 for a SITL at 10× speed-up).
    pub rate: f64,
    /// RMS of the receive times about the line, log seconds: the link's
    /// jitter, or a clock that did not run at one rate.
    pub rms_residual_s: f64,
}

impl ClockFit {
    /// The least-squares line through (boot_s, recv_s); with fewer than two
    /// distinct vehicle times, rate 1 through the mean.
    pub fn fit(samples: &[Sample]) -> ClockFit {
        let n = samples.len() as f64;
        if samples.is_empty() {
            return ClockFit {
                offset_s: 0.0,
                rate: 1.0,
                rms_residual_s: 0.0,
            };
        }
        let mb = samples.iter().map(|s| s.boot_s).sum::<f64>() / n;
        let mr = samples.iter().map(|s| s.recv_s).sum::<f64>() / n;
        let sbb: f64 = samples.iter().map(|s| (s.boot_s - mb).powi(2)).sum();
        let sbr: f64 = samples
            .iter()
            .map(|s| (s.boot_s - mb) * (s.recv_s - mr))
            .sum();
        let rate = if sbb > 1e-12 && sbr > 0.0 {
            sbr / sbb
        } else {
            1.0
        };
        let offset_s = mr - rate * mb;
        let ss: f64 = samples
            .iter()
            .map(|s| (s.recv_s - offset_s - rate * s.boot_s).powi(2))
            .sum();
        ClockFit {
            offset_s,
            rate,
            rms_residual_s: (ss / n).sqrt(),
        }
    }

    pub fn to_log(&self, boot_s: f64) -> f64 {
        self.offset_s + self.rate * boot_s
    }

    pub fn to_vehicle(&self, log_s: f64) -> f64 {
        (log_s - self.offset_s) / self.rate
    }
}

/// One vehicle's recorded positions.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleLog {
    pub sysid: u8,
    /// In the order of the vehicle's clock, one per time_boot_ms.
    pub samples: Vec<Sample>,
    pub clock: ClockFit,
    /// Samples dropped: a repeated time_boot_ms, or one going backwards.
    pub dropped: u64,
    /// Samples received more than [`COVER_S`] (log time) from every kept
    /// sample: dropped while the vehicle kept reporting (its time_boot_ms
    /// froze, or was damaged); their first and last receive times.
    pub uncovered: u64,
    pub uncovered_span_s: Option<[f64; 2]>,
    /// GLOBAL_POSITION_INT with an impossible latitude/longitude, dropped.
    pub bad_positions: u64,
    /// Times time_boot_ms went back by more than [`REBOOT_BACK_S`] (the
    /// vehicle rebooted): the samples before are kept, carried onto the
    /// last boot's clock through their receive times.
    pub reboots: u32,
    /// At the end of the log: armed (its last HEARTBEAT) and height above
    /// home (its last GLOBAL_POSITION_INT relative_alt), metres.
    pub end_armed: Option<bool>,
    pub end_alt_rel_m: Option<f64>,
}

impl VehicleLog {
    /// A sample's time on the common clock (the fitted log time).
    pub fn log_s(&self, s: &Sample) -> f64 {
        self.clock.to_log(s.boot_s)
    }

    /// Position and velocity at `log_s`, linear between samples; the last
    /// sample after the end; `None` before the first.
    pub fn state_at(&self, log_s: f64) -> Option<VehicleState> {
        let first = self.samples.first()?;
        if log_s < self.log_s(first) {
            return None;
        }
        let i = self.samples.partition_point(|s| self.log_s(s) <= log_s);
        let a = self.samples[i - 1];
        let (enu_m, vel_enu_mps, age_s) = match self.samples.get(i) {
            Some(b) => {
                let (ta, tb) = (self.log_s(&a), self.log_s(b));
                let f = (log_s - ta) / (tb - ta);
                (
                    lerp(a.enu_m, b.enu_m, f),
                    lerp(a.vel_enu_mps, b.vel_enu_mps, f),
                    0.0,
                )
            }
            None => (a.enu_m, a.vel_enu_mps, log_s - self.log_s(&a)),
        };
        Some(VehicleState {
            sysid: self.sysid,
            boot_s: self.clock.to_vehicle(log_s),
            enu_m,
            vel_enu_mps,
            age_s,
        })
    }
}

/// A vehicle's state at one moment of the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    pub sysid: u8,
    /// The moment on the vehicle's own clock, seconds.
    pub boot_s: f64,
    pub enu_m: [f64; 2],
    pub vel_enu_mps: [f64; 2],
    /// Seconds since its last sample when the moment is after it (0 inside).
    pub age_s: f64,
}

/// A region of the log that was not a valid record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Skipped {
    pub offset: u64,
    pub len: u64,
    pub reason: SkipReason,
}

impl std::fmt::Display for Skipped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let why = match self.reason {
            SkipReason::Corrupt => "corrupt",
            SkipReason::Truncated => "truncated",
        };
        write!(
            f,
            "bytes {}..{} ({} bytes, {why})",
            self.offset,
            self.offset + self.len,
            self.len
        )
    }
}

/// A tlog read into per-vehicle position series.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Timestamp of the first record, µs since the Unix epoch.
    pub first_us: u64,
    /// The last record's time, seconds since the first.
    pub end_s: f64,
    pub records: u64,
    pub vehicles: Vec<VehicleLog>,
    pub skipped: Vec<Skipped>,
    /// Offsets of records whose timestamp jumped implausibly (damaged); each
    /// was given its predecessor's time.
    pub bad_timestamps: Vec<u64>,
    /// Systems heard that are not vehicles (ground stations, the bridge).
    pub not_vehicles: BTreeSet<u8>,
    /// GLOBAL_POSITION_INT samples without a fix (lat = lon = 0), dropped.
    pub unfixed: u64,
    /// Why the log's receive times cannot be trusted (all equal, going
    /// back, mostly damaged), or positions no vehicle could have: empty for
    /// a sound log. Planning from such a log is refused and an audit of it
    /// fails.
    pub faults: Vec<String>,
}

fn raw_has(vehicles: &[VehicleLog], sysid: u8) -> bool {
    vehicles.iter().any(|v| v.sysid == sysid)
}

impl Recording {
    /// Reads a tlog from `src`; positions go into `frame` (the terminal's
    /// ENU frame). `own_system_id` is the bridge's, never a vehicle.
    /// Damaged regions are skipped and listed; only an I/O error fails.
    pub fn read<R: Read>(
        src: R,
        frame: &LocalFrame,
        own_system_id: u8,
    ) -> Result<Recording, TlogError> {
        let mut reader = TlogReader::new(src);
        let mut fleet = Fleet::new(own_system_id, Duration::MAX);
        let mut first_us = None;
        let mut time: TimeRepair<TlogRecord> = TimeRepair::default();
        let mut bad_timestamps = Vec::new();
        let mut last_us = 0;
        let mut raw: BTreeMap<u8, Vec<Sample>> = BTreeMap::new();
        let mut heard = BTreeSet::new();
        let mut skipped = Vec::new();
        let mut unfixed = 0;
        let mut bad_positions: BTreeMap<u8, u64> = BTreeMap::new();
        let mut prev_us: Option<u64> = None;
        let mut backwards = 0u64;
        let mut min_us = u64::MAX;
        let mut at_end = false;
        loop {
            // Records come out of the time repair a few records late.
            let decided = if at_end {
                match time.finish() {
                    Some(d) => d,
                    None => break,
                }
            } else {
                match reader.next_event()? {
                    None => {
                        at_end = true;
                        continue;
                    }
                    Some(TlogEvent::Skipped {
                        offset,
                        len,
                        reason,
                    }) => {
                        skipped.push(Skipped {
                            offset,
                            len,
                            reason,
                        });
                        continue;
                    }
                    Some(TlogEvent::Record(r)) => match time.push(r.timestamp_us, r) {
                        Some(d) => d,
                        None => continue,
                    },
                }
            };
            let (ts_us, damaged, rec) = decided;
            if damaged {
                bad_timestamps.push(rec.offset);
            }
            if prev_us.is_some_and(|p| ts_us < p) {
                backwards += 1;
            }
            prev_us = Some(ts_us);
            min_us = min_us.min(ts_us);
            let t0 = *first_us.get_or_insert(ts_us);
            last_us = last_us.max(ts_us);
            let Ok(msg) = &rec.message else { continue };
            let Ok(sys) = u8::try_from(rec.header.system_id) else {
                continue;
            };
            heard.insert(sys);
            let recv_s = ts_us.saturating_sub(t0) as f64 * 1e-6;
            let now = crate::timing::secs(recv_s);
            if !fleet.update(&rec.header, msg, now) {
                continue;
            }
            if let Msg::GLOBAL_POSITION_INT(p) = msg {
                if p.lat == 0 && p.lon == 0 {
                    unfixed += 1;
                    continue;
                }
                let (lat, lon) = (f64::from(p.lat) * 1e-7, f64::from(p.lon) * 1e-7);
                if !((-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon)) {
                    *bad_positions.entry(sys).or_default() += 1;
                    continue;
                }
                let enu_m =
                    frame.horizontal_enu_m(f64::from(p.lat) * 1e-7, f64::from(p.lon) * 1e-7);
                raw.entry(sys).or_default().push(Sample {
                    recv_s,
                    boot_s: f64::from(p.time_boot_ms) * 1e-3,
                    enu_m,
                    // vx is north, vy east, cm/s.
                    vel_enu_mps: [f64::from(p.vy) * 0.01, f64::from(p.vx) * 0.01],
                });
            }
        }
        let first_us = first_us.unwrap_or(0);
        let vehicles: Vec<VehicleLog> = raw
            .into_iter()
            .map(|(sysid, samples)| {
                let mut v = vehicle_log(sysid, samples);
                v.bad_positions = bad_positions.get(&sysid).copied().unwrap_or(0);
                let end = fleet.get(sysid);
                v.end_armed = end.and_then(|e| e.heartbeat).map(|h| h.armed);
                v.end_alt_rel_m = end.and_then(|e| e.global).map(|g| g.alt_rel_m);
                v
            })
            .collect();
        let not_vehicles = heard
            .into_iter()
            .filter(|s| fleet.get(*s).is_none())
            .collect();
        let records = reader.stats().records;
        let mut faults = Vec::new();
        if records >= 2 && last_us == min_us {
            faults.push(format!(
                "all {records} records have the same receive timestamp: the log has no usable clock"
            ));
        }
        if backwards * 10 > records {
            faults.push(format!(
                "the receive timestamps go back {backwards} times in {records} records"
            ));
        }
        if bad_timestamps.len() as u64 * 10 > records {
            faults.push(format!(
                "{} of {records} records have a damaged timestamp",
                bad_timestamps.len()
            ));
        }
        for (sys, n) in &bad_positions {
            if !raw_has(&vehicles, *sys) {
                faults.push(format!(
                    "vehicle {sys}: {n} GLOBAL_POSITION_INT with an impossible latitude/longitude, and no valid one"
                ));
            }
        }
        Ok(Recording {
            first_us,
            end_s: last_us.saturating_sub(first_us) as f64 * 1e-6,
            records,
            faults,
            vehicles,
            skipped,
            bad_timestamps,
            not_vehicles,
            unfixed,
        })
    }

    /// Reads the tlog file at `path`; a log without any valid record, or
    /// without any vehicle position, is an error.
    pub fn open(
        path: &Path,
        frame: &LocalFrame,
        own_system_id: u8,
    ) -> Result<Recording, ReplayError> {
        let file = std::fs::File::open(path).map_err(|source| ReplayError::Tlog {
            path: path.to_owned(),
            source: TlogError::Open {
                path: path.to_owned(),
                source,
            },
        })?;
        let bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
        let rec =
            Recording::read(file, frame, own_system_id).map_err(|source| ReplayError::Tlog {
                path: path.to_owned(),
                source,
            })?;
        if rec.records == 0 {
            return Err(ReplayError::NoRecords {
                path: path.to_owned(),
                bytes,
            });
        }
        if rec.vehicles.is_empty() {
            return Err(ReplayError::NoVehicles {
                path: path.to_owned(),
                heard: rec.not_vehicles.iter().copied().collect(),
            });
        }
        Ok(rec)
    }

    pub fn vehicle(&self, sysid: u32) -> Option<&VehicleLog> {
        self.vehicles.iter().find(|v| u32::from(v.sysid) == sysid)
    }

    /// The first moment (log seconds) at which every vehicle of the log has
    /// a position.
    pub fn all_positioned_s(&self) -> f64 {
        self.vehicles
            .iter()
            .filter_map(|v| v.samples.first().map(|s| v.log_s(s)))
            .fold(0.0, f64::max)
    }

    /// Every vehicle's state at `log_s`; vehicles without a position yet
    /// are left out (the caller says which).
    pub fn state_at(&self, log_s: f64) -> Vec<VehicleState> {
        self.vehicles
            .iter()
            .filter_map(|v| v.state_at(log_s))
            .collect()
    }

    /// Tracks on the common clock, in steps since the log's first record.
    pub fn common_tracks(&self, cell_m: f64, step_s: f64) -> Vec<Track> {
        self.vehicles
            .iter()
            .map(|v| track(v, cell_m, |s| v.log_s(s) / step_s))
            .collect()
    }

    /// Tracks on each vehicle's own clock, in steps since its plan time 0
    /// (`t0_s`, vehicle seconds); vehicles without a start are left out.
    pub fn own_tracks(&self, t0_s: &BTreeMap<u32, f64>, cell_m: f64, step_s: f64) -> Vec<Track> {
        self.vehicles
            .iter()
            .filter_map(|v| {
                let t0 = *t0_s.get(&u32::from(v.sysid))?;
                Some(track(v, cell_m, |s| (s.boot_s - t0) / step_s))
            })
            .collect()
    }
}

fn track(v: &VehicleLog, cell_m: f64, t_steps: impl Fn(&Sample) -> f64) -> Track {
    Track {
        sysid: u32::from(v.sysid),
        points: v
            .samples
            .iter()
            .map(|s| TrackPoint {
                t_steps: t_steps(s),
                pos_cells: [s.enu_m[0] / cell_m, s.enu_m[1] / cell_m],
            })
            .collect(),
    }
}

/// Orders a vehicle's samples on its own clock, dropping repeats (the same
/// time_boot_ms heard twice, e.g. on two links) and samples from the past.
/// time_boot_ms this far back (vehicle seconds) is a reboot, not a
/// reordered or repeated frame (those are a few frames, well under this even
/// from a SITL at a speed-up).
const REBOOT_BACK_S: f64 = 2.0;

/// A received sample more than this far (log seconds) from every kept one
/// was lost to the ordering on time_boot_ms, not a repeat.
pub const COVER_S: f64 = 1.0;

fn vehicle_log(sysid: u8, raw: Vec<Sample>) -> VehicleLog {
    let raw_recv: Vec<f64> = raw.iter().map(|s| s.recv_s).collect();
    // One run of samples per boot, each increasing in time_boot_ms.
    let mut boots: Vec<Vec<Sample>> = vec![Vec::with_capacity(raw.len())];
    let mut dropped = 0;
    for s in raw {
        let boot = boots.last_mut().expect("one boot at least");
        match boot.last() {
            Some(l) if s.boot_s < l.boot_s - REBOOT_BACK_S => boots.push(vec![s]),
            Some(l) if s.boot_s <= l.boot_s => dropped += 1,
            _ => boot.push(s),
        }
    }
    let reboots = boots.len() as u32 - 1;
    // The last boot's clock is the vehicle clock (a run report's start
    // times are on the clock the vehicle had when it flew, the last boot
    // in a log that ends with the flight); each earlier boot is carried
    // onto it through the receive times: shifted by the mean difference
    // between where the later boots' fitted line puts its receive times
    // and its own time_boot_ms.
    let mut samples = boots.pop().expect("one boot at least");
    while let Some(mut earlier) = boots.pop() {
        let later = ClockFit::fit(&samples);
        let shift = earlier
            .iter()
            .map(|s| later.to_vehicle(s.recv_s) - s.boot_s)
            .sum::<f64>()
            / earlier.len() as f64;
        for s in &mut earlier {
            s.boot_s += shift;
        }
        let first_later = samples[0].boot_s;
        let before = earlier.len();
        earlier.retain(|s| s.boot_s < first_later);
        dropped += (before - earlier.len()) as u64;
        earlier.append(&mut samples);
        samples = earlier;
    }
    let clock = ClockFit::fit(&samples);
    let mut kept: Vec<f64> = samples.iter().map(|s| s.recv_s).collect();
    kept.sort_unstable_by(f64::total_cmp);
    let mut uncovered = 0;
    let mut uncovered_span_s: Option<[f64; 2]> = None;
    for r in raw_recv {
        let i = kept.partition_point(|&k| k < r);
        let near = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|j| kept.get(j))
            .any(|k| (k - r).abs() <= COVER_S);
        if !near {
            uncovered += 1;
            let span = uncovered_span_s.get_or_insert([r, r]);
            span[0] = span[0].min(r);
            span[1] = span[1].max(r);
        }
    }
    VehicleLog {
        sysid,
        samples,
        clock,
        dropped,
        uncovered,
        uncovered_span_s,
        bad_positions: 0,
        reboots,
        end_armed: None,
        end_alt_rel_m: None,
    }
}

/// Height above home under which a disarmed vehicle counts as landed,
/// metres (a landed ArduPilot's relative altitude drifts by decimetres).
pub const LANDED_ALT_M: f64 = 1.0;

/// Vehicles that do not end the log landed and disarmed, with why: the
/// grid-alone audit's docking is "landed and disarmed in the terminal
/// cell" (the cell itself is [`grid_alone`]'s NotDocked).
pub fn not_landed(rec: &Recording) -> Vec<(u8, String)> {
    rec.vehicles
        .iter()
        .filter_map(|v| {
            let why = match (v.end_armed, v.end_alt_rel_m) {
                (Some(true), _) => "still armed at the end of the log".to_string(),
                (None, _) => "no HEARTBEAT to tell whether it disarmed".to_string(),
                (_, Some(h)) if h.abs() > LANDED_ALT_M => {
                    format!("disarmed but {h:.1} m above home at the end of the log")
                }
                _ => return None,
            };
            Some((v.sysid, why))
        })
        .collect()
}

/// The plan a flight is audited against: a run report's discrete plan and
/// each vehicle's plan time 0 on its own clock.
#[derive(Debug, Clone)]
pub struct PlannedFlight {
    pub plan: DiscretePlan,
    /// Plan time 0 per sysid, vehicle seconds (time_boot_ms / 1000).
    pub t0_s: BTreeMap<u32, f64>,
}

/// The grid the audit works in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuditGrid {
    pub cell_m: f64,
    pub step_s: f64,
    pub rho_cells: f64,
}

/// Def. 2.2 on the recorded positions: against `planned` (approach and
/// docking on each vehicle's clock from its plan time 0, separation on the
/// common clock), or from the grid alone on the common clock.
pub fn audit(rec: &Recording, planned: Option<&PlannedFlight>, g: AuditGrid) -> P0Report {
    // Separation is judged on the common clock, which has no plan time 0
    // to tell a settle phase by: ε is not used.
    let params = P0Params {
        rho_cells: g.rho_cells,
        epsilon_cells: 0.0,
    };
    let common = rec.common_tracks(g.cell_m, g.step_s);
    match planned {
        Some(p) => {
            let own = rec.own_tracks(&p.t0_s, g.cell_m, g.step_s);
            p0_clocks(&own, Some(&common), Some(&p.plan), params)
        }
        None => grid_alone(&common, params),
    }
}

/// What the audit cannot use, each a finding: an audit fails closed, so
/// data it cannot check is never a pass. The log's own faults (receive
/// times, impossible positions); per vehicle, samples lost to a frozen or
/// damaged time_boot_ms, impossible positions, a clock that does not map
/// onto the log's; against a plan, a log vehicle the plan does not have
/// that leaves the terminal cell (it was never planned, so nothing shows
/// it kept clear), or a plan with no vehicle at all.
pub fn unusable(rec: &Recording, planned: Option<&PlannedFlight>, g: AuditGrid) -> Vec<String> {
    let mut out = rec.faults.clone();
    for v in &rec.vehicles {
        let id = v.sysid;
        if v.uncovered > 0 {
            let [a, b] = v.uncovered_span_s.unwrap_or([0.0, 0.0]);
            out.push(format!(
                "vehicle {id}: {} position samples received {a:.3}..{b:.3} s since log start are unusable: \
                 their time_boot_ms repeated or went back while the vehicle kept reporting (a frozen or damaged clock)",
                v.uncovered
            ));
        }
        if v.bad_positions > 0 {
            out.push(format!(
                "vehicle {id}: {} GLOBAL_POSITION_INT with an impossible latitude/longitude",
                v.bad_positions
            ));
        }
        if v.clock.rms_residual_s > MAX_CLOCK_RESIDUAL_S {
            out.push(format!(
                "vehicle {id}: its clock does not map onto the log's (rms residual {:.3} s > {MAX_CLOCK_RESIDUAL_S} s)",
                v.clock.rms_residual_s
            ));
        }
    }
    if let Some(p) = planned {
        if p.plan.paths.is_empty() {
            out.push("the plan has no vehicle".into());
        }
        for v in &rec.vehicles {
            if p.plan.paths.iter().any(|x| x.sysid == u32::from(v.sysid)) {
                continue;
            }
            let away = v
                .samples
                .iter()
                .find(|s| z_enu(s.enu_m[0], s.enu_m[1], g.cell_m, "").ok() != Some(TERMINAL));
            if let Some(s) = away {
                out.push(format!(
                    "vehicle {} is in the log but not in the plan, and is outside the terminal cell at {:.3} s since log start: it was never audited against a plan",
                    v.sysid,
                    v.log_s(s)
                ));
            }
        }
    }
    out
}

/// A vehicle clock whose samples sit farther than this (RMS, log seconds)
/// from its fitted line cannot place its positions on the log's clock.
pub const MAX_CLOCK_RESIDUAL_S: f64 = 1.0;

/// A violation with its times: seconds since the log's first record and on
/// the clocks of the vehicles involved.
pub fn describe(
    v: &P0Violation,
    rec: &Recording,
    planned: Option<&PlannedFlight>,
    g: AuditGrid,
) -> String {
    let step_s = g.step_s;
    let clock = |sysid: u32, log_s: f64| {
        rec.vehicle(sysid).map_or(String::new(), |l| {
            format!("vehicle {sysid} clock {:.3} s", l.clock.to_vehicle(log_s))
        })
    };
    // A plan step on a vehicle's own clock, and that moment on the log's.
    let at_step = |sysid: u32, step: u32| {
        let t0 = planned.and_then(|p| p.t0_s.get(&sysid).copied());
        match (t0, rec.vehicle(sysid)) {
            (Some(t0), Some(l)) => {
                let boot = t0 + f64::from(step) * step_s;
                format!(
                    " [at {:.3} s since log start; vehicle {sysid} clock {boot:.3} s]",
                    l.clock.to_log(boot)
                )
            }
            _ => String::new(),
        }
    };
    let times = match v {
        P0Violation::Separation {
            sysids: [a, b],
            t_steps,
            distance_cells: _,
        } => {
            let log_s = t_steps * step_s;
            format!(
                " [at {log_s:.3} s since log start; {}, {}]",
                clock(*a, log_s),
                clock(*b, log_s)
            )
        }
        P0Violation::Outward { sysid, t_steps, .. }
        | P0Violation::NotDocked { sysid, t_steps, .. } => {
            let log_s = t_steps * step_s;
            format!(
                " [at {log_s:.3} s since log start; {}]",
                clock(*sysid, log_s)
            )
        }
        P0Violation::Approach { sysid, step, .. } | P0Violation::Gap { sysid, step } => {
            at_step(*sysid, *step)
        }
        P0Violation::Dock {
            sysid, dock_step, ..
        } => at_step(*sysid, *dock_step),
        P0Violation::BadSample { .. } | P0Violation::MissingTrack { .. } => String::new(),
    };
    let distance = match v {
        P0Violation::Separation { distance_cells, .. } => {
            format!(" ({:.3} m)", distance_cells * g.cell_m)
        }
        _ => String::new(),
    };
    format!("{v}{distance}{times}")
}

/// What [`play`] sent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlayStats {
    pub frames: u64,
    pub skipped_bytes: u64,
    /// Stopped by Ctrl-C before the end.
    pub interrupted: bool,
}

/// Re-sends every frame of the tlog at `path` to `url` (the link layer's
/// endpoint syntax), byte for byte, at the original intervals divided by
/// `rate`. Progress (and skipped regions) go to stderr when `progress`;
/// Ctrl-C stops it.
pub async fn play(
    path: &Path,
    url: &str,
    rate: f64,
    progress: bool,
) -> Result<PlayStats, ReplayError> {
    if !(rate.is_finite() && (1e-3..=1e6).contains(&rate)) {
        return Err(ReplayError::Rate(rate));
    }
    let spec = EndpointSpec::parse(url)?;
    let tlog_err = |source| ReplayError::Tlog {
        path: path.to_owned(),
        source,
    };
    let mut reader = TlogReader::open(path).map_err(tlog_err)?;
    let (tx, mut rx) = tokio::sync::mpsc::channel(64);
    let opened = endpoint::open(spec, 0, tx).await?;
    // A `udpin:` endpoint sends to whoever has sent to it.
    let mut peers: Vec<std::net::SocketAddr> = Vec::new();
    let mut stats = PlayStats::default();
    let start = tokio::time::Instant::now();
    let mut first_us = None;
    let mut time: TimeRepair<Vec<u8>> = TimeRepair::default();
    let mut last_report = start;
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut at_end = false;
    loop {
        let ev = if at_end {
            None
        } else {
            reader.next_event().map_err(tlog_err)?
        };
        // Frames come out of the time repair a few records late; a damaged
        // timestamp is sent at its predecessor's time.
        let (ts_us, frame) = match ev {
            None => {
                at_end = true;
                match time.finish() {
                    Some((t, _, f)) => (t, f),
                    None => break,
                }
            }
            Some(TlogEvent::Record(r)) => {
                match time.push(r.timestamp_us, reader.last_frame().to_vec()) {
                    Some((t, _, f)) => (t, f),
                    None => continue,
                }
            }
            Some(TlogEvent::Skipped {
                offset,
                len,
                reason,
            }) => {
                stats.skipped_bytes += len;
                if progress {
                    eprintln!(
                        "warning: {}: skipped {}",
                        path.display(),
                        Skipped {
                            offset,
                            len,
                            reason
                        }
                    );
                }
                continue;
            }
        };
        let t0 = *first_us.get_or_insert(ts_us);
        // A timestamp before the first (a clock step back) is sent at once.
        let due_s = ts_us.saturating_sub(t0) as f64 * 1e-6 / rate;
        let due = crate::timing::after(start, crate::timing::secs(due_s));
        tokio::select! {
            _ = tokio::time::sleep_until(due) => {}
            _ = &mut ctrl_c => {
                stats.interrupted = true;
                break;
            }
        }
        while let Ok(chunk) = rx.try_recv() {
            if let endpoint::Peer::Udp(a) = chunk.peer
                && !peers.contains(&a)
            {
                peers.push(a);
            }
        }
        opened.sender.send(None, &peers, &frame).await;
        stats.frames += 1;
        if progress && last_report.elapsed() >= Duration::from_secs(1) {
            last_report = tokio::time::Instant::now();
            eprintln!(
                "replay: {} frames sent, log time {:.1} s",
                stats.frames,
                ts_us.saturating_sub(t0) as f64 * 1e-6
            );
        }
    }
    Ok(stats)
}

/// The planner's input from a fleet state (positions beyond the operating
/// radius refused): each vehicle's cell by Z, its
/// position in cells and velocity in cells per step. Vehicles already in
/// the terminal cell are docked: they are returned apart, not planned (the
/// planner admits one vehicle per start cell, and the terminal holds many).
pub struct StartFleet {
    pub fleet: Vec<Vehicle>,
    pub starts: HashMap<u32, StartState>,
    pub docked: Vec<u8>,
}

pub fn start_fleet(
    states: &[VehicleState],
    cell_m: f64,
    step_s: f64,
    safety: &crate::config::Safety,
) -> Result<StartFleet, ReplayError> {
    let mut out = StartFleet {
        fleet: Vec::new(),
        starts: HashMap::new(),
        docked: Vec::new(),
    };
    for s in states {
        safety
            .check_range("its recorded position", s.enu_m)
            .map_err(|e| ReplayError::Vehicle {
                sysid: s.sysid,
                what: e.to_string(),
            })?;
        let cell = z_enu(
            s.enu_m[0],
            s.enu_m[1],
            cell_m,
            &format!("vehicle {}", s.sysid),
        )
        .map_err(|e| ReplayError::Vehicle {
            sysid: s.sysid,
            what: e.to_string(),
        })?;
        if cell == TERMINAL {
            out.docked.push(s.sysid);
            continue;
        }
        out.fleet.push(Vehicle {
            sysid: u32::from(s.sysid),
            cell,
        });
        out.starts.insert(
            u32::from(s.sysid),
            StartState {
                pos_cells: [s.enu_m[0] / cell_m, s.enu_m[1] / cell_m],
                vel_cells_per_step: [
                    s.vel_enu_mps[0] * step_s / cell_m,
                    s.vel_enu_mps[1] * step_s / cell_m,
                ],
            },
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geo;
    use crate::link::tlog::TlogWriter;
    use mavlink::dialects::ardupilotmega::*;
    use mavlink::{MavHeader, MavlinkVersion};

    const ORIGIN: Geo = Geo {
        lat_deg: 47.3977,
        lon_deg: 8.5456,
        alt_m: 488.0,
    };

    fn hdr(sys: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(sys),
            component_id: 1,
            sequence: 0,
        }
    }

    fn hb(mavtype: MavType) -> Msg {
        Msg::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// GLOBAL_POSITION_INT at ENU (east, north) metres, velocity m/s.
    fn gpi(frame: &LocalFrame, boot_ms: u32, enu: [f64; 2], vel: [f64; 2]) -> Msg {
        let g = frame.to_geo(crate::geo::Enu {
            east_m: enu[0],
            north_m: enu[1],
            up_m: 0.0,
        });
        Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: boot_ms,
            lat: (g.lat_deg * 1e7).round() as i32,
            lon: (g.lon_deg * 1e7).round() as i32,
            alt: 500_000,
            relative_alt: 10_000,
            vx: (vel[1] * 100.0) as i16,
            vy: (vel[0] * 100.0) as i16,
            vz: 0,
            hdg: 0,
        })
    }

    const T0_US: u64 = 1_700_000_000_000_000;

    /// Vehicle 1 boots at log time -10 s and runs at real time; vehicle 2
    /// boots at log time +1 s and its clock runs twice as fast as the log's.
    /// Both fly east at 2 m/s (log time) from x = 0 and x = 100. A ground
    /// station (255, and a GCS-type 200) and an antenna tracker (201) also
    /// send positions; vehicle 1's first samples have no fix.
    fn synthetic() -> (Vec<u8>, LocalFrame) {
        let frame = LocalFrame::new(ORIGIN).unwrap();
        let mut w = TlogWriter::new(Vec::new());
        let mut put = |t_s: f64, sys: u8, m: &Msg| {
            w.write_message(T0_US + (t_s * 1e6) as u64, hdr(sys), MavlinkVersion::V2, m)
                .unwrap();
        };
        put(0.0, 255, &hb(MavType::MAV_TYPE_GCS));
        put(0.0, 200, &hb(MavType::MAV_TYPE_GCS));
        put(0.0, 201, &hb(MavType::MAV_TYPE_ANTENNA_TRACKER));
        put(0.01, 1, &hb(MavType::MAV_TYPE_QUADROTOR));
        put(0.02, 2, &hb(MavType::MAV_TYPE_QUADROTOR));
        for k in 0..=40 {
            let t = 0.5 * f64::from(k) / 2.0; // every 0.25 s of log time
            let x = 2.0 * t;
            let m1 = if k < 4 {
                Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ((t + 10.0) * 1000.0) as u32,
                    ..GLOBAL_POSITION_INT_DATA::default()
                })
            } else {
                gpi(
                    &frame,
                    ((t + 10.0) * 1000.0).round() as u32,
                    [x, 0.0],
                    [2.0, 0.0],
                )
            };
            put(t + 0.003, 1, &m1);
            if t >= 1.0 {
                let boot = ((t - 1.0) * 2000.0).round() as u32;
                put(
                    t + 0.004,
                    2,
                    &gpi(&frame, boot, [100.0 + x, 5.0], [2.0, 0.0]),
                );
            }
            put(t + 0.005, 200, &gpi(&frame, 0, [1.0, 1.0], [0.0, 0.0]));
            put(t + 0.006, 255, &gpi(&frame, 0, [1.0, 1.0], [0.0, 0.0]));
            put(t + 0.007, 201, &gpi(&frame, 0, [2.0, 1.0], [0.0, 0.0]));
        }
        (w.into_inner().unwrap(), frame)
    }

    #[test]
    fn a_recording_keeps_vehicles_only_and_fixes_only() {
        let (bytes, frame) = synthetic();
        let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
        let ids: Vec<u8> = rec.vehicles.iter().map(|v| v.sysid).collect();
        assert_eq!(ids, vec![1, 2]);
        assert_eq!(rec.not_vehicles, BTreeSet::from([200, 201, 255]));
        assert_eq!(rec.unfixed, 4);
        assert_eq!(rec.vehicles[0].samples.len(), 37);
        assert!(rec.skipped.is_empty());
    }

    #[test]
    fn clocks_map_onto_the_log_and_the_state_is_interpolated_at_one_moment() {
        let (bytes, frame) = synthetic();
        let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
        let (v1, v2) = (&rec.vehicles[0], &rec.vehicles[1]);
        // Vehicle clock -> log: 1 s boot = 1 s log for 1, 0.5 s for 2.
        assert!((v1.clock.rate - 1.0).abs() < 1e-3, "{:?}", v1.clock);
        assert!((v2.clock.rate - 0.5).abs() < 1e-3, "{:?}", v2.clock);
        // Receive times sit 3-4 ms after the vehicle's clock, steadily.
        assert!(v1.clock.rms_residual_s < 1e-3, "{:?}", v1.clock);
        assert!((v1.clock.to_log(10.0) - 0.003).abs() < 2e-3);
        assert!((v2.clock.to_log(0.0) - 1.004).abs() < 2e-3);
        // Vehicle 1's first fix is at 1 s, vehicle 2's at 1 s too.
        assert!((rec.all_positioned_s() - 1.0).abs() < 0.01);
        // Between samples: at log 3.1 s both are 6.2 m past their start.
        let st = rec.state_at(3.1 + 0.0035);
        assert_eq!(st.len(), 2);
        for (s, x0) in st.iter().zip([0.0, 100.0]) {
            assert!((s.enu_m[0] - (x0 + 6.2)).abs() < 0.05, "{s:?}");
            assert!((s.vel_enu_mps[0] - 2.0).abs() < 1e-9, "{s:?}");
            assert_eq!(s.age_s, 0.0);
        }
        assert!((st[1].boot_s - 4.2).abs() < 0.01, "{:?}", st[1]);
        // Before vehicle 2's first fix only vehicle 1 has a position (none
        // yet before 1 s); after the end the last sample holds, with its age.
        assert!(rec.state_at(0.5).is_empty());
        assert_eq!(rec.state_at(1.0 + 0.0035).len(), 1);
        let late = rec.state_at(12.0);
        assert!(late.iter().all(|s| s.age_s > 1.9), "{late:?}");
    }

    /// Vehicle 1 flies east at 2 m/s for 20 s of log time at real time,
    /// and reboots (time_boot_ms back to 0.5 s) at log time 10 s after
    /// 30 s of uptime: the samples after the reboot are kept, the earlier
    /// ones carried onto the new boot's clock, one line fits the whole
    /// log, and the state at any moment is where the vehicle was.
    #[test]
    fn a_reboot_mid_log_keeps_every_sample_on_one_clock() {
        let frame = LocalFrame::new(ORIGIN).unwrap();
        let mut w = TlogWriter::new(Vec::new());
        let mut put = |t_s: f64, m: &Msg| {
            w.write_message(T0_US + (t_s * 1e6) as u64, hdr(1), MavlinkVersion::V2, m)
                .unwrap();
        };
        put(0.0, &hb(MavType::MAV_TYPE_QUADROTOR));
        for k in 0..80 {
            let t = 0.25 * f64::from(k);
            let boot_s = if t < 10.0 { 30.0 + t } else { 0.5 + (t - 10.0) };
            put(
                t + 0.003,
                &gpi(
                    &frame,
                    (boot_s * 1000.0).round() as u32,
                    [2.0 * t, 0.0],
                    [2.0, 0.0],
                ),
            );
        }
        let bytes = w.into_inner().unwrap();
        let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
        let v = &rec.vehicles[0];
        assert_eq!((v.reboots, v.samples.len(), v.dropped), (1, 80, 0));
        assert!(v.samples.windows(2).all(|p| p[0].boot_s < p[1].boot_s));
        assert!((v.clock.rate - 1.0).abs() < 1e-3, "{:?}", v.clock);
        assert!(v.clock.rms_residual_s < 1e-3, "{:?}", v.clock);
        // The last boot's clock: log 10 s is its 0.5 s.
        assert!(
            (v.clock.to_vehicle(10.003) - 0.5).abs() < 2e-3,
            "{:?}",
            v.clock
        );
        for t in [2.0, 9.9, 10.1, 15.0] {
            let st = rec.state_at(t + 0.003);
            assert!((st[0].enu_m[0] - 2.0 * t).abs() < 0.05, "at {t}: {st:?}");
        }
    }

    /// Three vehicles end in the terminal cell: 1 landed and disarmed, 2
    /// still armed on the ground, 3 disarmed 10 m up (its last position).
    #[test]
    fn docking_from_the_grid_alone_needs_landed_and_disarmed() {
        let frame = LocalFrame::new(ORIGIN).unwrap();
        let mut w = TlogWriter::new(Vec::new());
        let mut put = |t_s: f64, sys: u8, m: &Msg| {
            w.write_message(T0_US + (t_s * 1e6) as u64, hdr(sys), MavlinkVersion::V2, m)
                .unwrap();
        };
        let armed = |on: bool| {
            let Msg::HEARTBEAT(mut h) = hb(MavType::MAV_TYPE_QUADROTOR) else {
                unreachable!()
            };
            if on {
                h.base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            Msg::HEARTBEAT(h)
        };
        for (sys, end_armed, end_alt_mm) in [(1, false, 50), (2, true, 0), (3, false, 10_000)] {
            put(0.0, sys, &armed(true));
            for k in 0..10u32 {
                let Msg::GLOBAL_POSITION_INT(mut p) = gpi(&frame, 1000 * k, [1.0, 1.0], [0.0, 0.0])
                else {
                    unreachable!()
                };
                p.relative_alt = if k == 9 { end_alt_mm } else { 10_000 };
                put(f64::from(k), sys, &Msg::GLOBAL_POSITION_INT(p));
            }
            put(9.5, sys, &armed(end_armed));
        }
        let bytes = w.into_inner().unwrap();
        let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
        let bad = not_landed(&rec);
        let ids: Vec<u8> = bad.iter().map(|b| b.0).collect();
        assert_eq!(ids, [2, 3], "{bad:?}");
        assert!(
            bad[0].1.contains("armed") && bad[1].1.contains("10.0 m"),
            "{bad:?}"
        );
    }

    #[test]
    fn start_fleet_scales_velocity_and_keeps_docked_vehicles_apart() {
        let st = [
            VehicleState {
                sysid: 4,
                boot_s: 0.0,
                enu_m: [21.0, -3.0],
                vel_enu_mps: [-5.0, 1.0],
                age_s: 0.0,
            },
            VehicleState {
                sysid: 5,
                boot_s: 0.0,
                enu_m: [1.0, 2.0],
                vel_enu_mps: [0.0, 0.0],
                age_s: 0.0,
            },
        ];
        let safety = crate::config::Safety {
            epsilon_cells: 0.1,
            rho_cells: 0.2,
            max_range_m: 2000.0,
        };
        let f = start_fleet(&st, 10.0, 2.0, &safety).unwrap();
        // Beyond the operating radius: refused with the distance.
        let far = [VehicleState {
            enu_m: [42_000.0, 0.0],
            ..st[0]
        }];
        let e = start_fleet(&far, 10.0, 2.0, &safety)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("vehicle 4") && e.contains("42000 m") && e.contains("max_range_m = 2000"),
            "{e}"
        );
        assert_eq!(f.docked, vec![5]);
        assert_eq!(
            f.fleet,
            vec![Vehicle {
                sysid: 4,
                cell: crate::hierarchy::grid::Cell::new(2, 0)
            }]
        );
        let s = f.starts[&4];
        assert_eq!(s.pos_cells, [2.1, -0.3]);
        assert_eq!(s.vel_cells_per_step, [-1.0, 0.2]);
    }

    #[test]
    fn a_close_pass_is_timed_on_the_common_clock() {
        // Two vehicles whose own clocks differ by 1000 s meet at one moment of
        // the log: the grid-alone audit names them and that moment.
        let frame = LocalFrame::new(ORIGIN).unwrap();
        let mut w = TlogWriter::new(Vec::new());
        let mut put = |t_s: f64, sys: u8, m: &Msg| {
            w.write_message(T0_US + (t_s * 1e6) as u64, hdr(sys), MavlinkVersion::V2, m)
                .unwrap();
        };
        put(0.0, 1, &hb(MavType::MAV_TYPE_QUADROTOR));
        put(0.0, 2, &hb(MavType::MAV_TYPE_QUADROTOR));
        for k in 0..=20 {
            let t = f64::from(k) * 0.2;
            // Vehicle 1 flies north up x = 30 m, vehicle 2 west along y = 20 m;
            // both pass (30, 20) at t = 2 s, then fly home.
            let boot = (t * 1000.0).round() as u32;
            put(t, 1, &gpi(&frame, boot, [30.0, 10.0 * t], [0.0, 10.0]));
            put(
                t,
                2,
                &gpi(
                    &frame,
                    boot + 1_000_000,
                    [50.0 - 10.0 * t, 20.0],
                    [-10.0, 0.0],
                ),
            );
        }
        let bytes = w.into_inner().unwrap();
        let rec = Recording::read(&bytes[..], &frame, 255).unwrap();
        let g = AuditGrid {
            cell_m: 10.0,
            step_s: 2.0,
            rho_cells: 0.2,
        };
        let r = audit(&rec, None, g);
        let sep: Vec<_> = r
            .violations
            .iter()
            .filter(|v| matches!(v, P0Violation::Separation { .. }))
            .collect();
        assert_eq!(sep.len(), 1, "{:?}", r.violations);
        let text = describe(sep[0], &rec, None, g);
        assert!(text.contains("vehicles 1 and 2"), "{text}");
        assert!(text.contains("at 2.000 s since log start"), "{text}");
        assert!(text.contains("vehicle 2 clock 1002.000 s"), "{text}");
        assert!(text.contains("(0.000 m)"), "{text}");
    }
}
