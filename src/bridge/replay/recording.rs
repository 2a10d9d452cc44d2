//! A tlog read into per-vehicle position series: samples with a fix, each
//! vehicle's clock fitted onto the log's, the fleet state at any moment.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::path::Path;
use std::time::Duration;

use crate::geo::LocalFrame;
use crate::hierarchy::flight::{Track, TrackPoint, lerp};
use crate::link::Msg;
use crate::link::fleet::Fleet;
use crate::link::tlog::{SkipReason, TimeRepair, TlogError, TlogEvent, TlogReader, TlogRecord};

use super::*;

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

pub(super) fn raw_has(vehicles: &[VehicleLog], sysid: u8) -> bool {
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

pub(super) fn track(v: &VehicleLog, cell_m: f64, t_steps: impl Fn(&Sample) -> f64) -> Track {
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
pub(super) const REBOOT_BACK_S: f64 = 2.0;

/// A received sample more than this far (log seconds) from every kept one
/// was lost to the ordering on time_boot_ms, not a repeat.
pub const COVER_S: f64 = 1.0;

pub(super) fn vehicle_log(sysid: u8, raw: Vec<Sample>) -> VehicleLog {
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
