//! Fuzz entry points: one body per parser of outside bytes, shared by the
//! stable-Rust harness (tests/fuzz_parsers.rs) and the cargo-fuzz crate
//! (fuzz/fuzz_targets/). Not a user API (hidden from the docs).
//!
//! Each entry runs the real parser on `data` and feeds the result on as
//! the bridge does; it panics only on a bug (a failed oracle assertion or
//! a panic inside mavdock). Each returns an outcome key: a cheap summary
//! of the path taken (error kind, record counts), which a mutation
//! harness may use as a coverage proxy (keep inputs with a new key).
//!
//! May depend on: `link`, `bridge::replay`, `config`, `mission`, `geo`.

use std::hash::{DefaultHasher, Hash, Hasher};
use std::time::Duration;

use mavlink::{MavHeader, MavlinkVersion, Message};

use crate::bridge::replay::{self, AuditGrid, Recording};
use crate::geo::{Geo, LocalFrame};
use crate::link::Msg;
use crate::link::fleet::Fleet;
use crate::link::frame::{FrameSplitter, Pulled};
use crate::link::tlog::{TIMESTAMP_LEN, TlogEvent, TlogReader};

fn key(parts: impl Hash) -> u64 {
    let mut h = DefaultHasher::new();
    parts.hash(&mut h);
    h.finish()
}

/// An error message with its digits dropped and cut short: the kind of
/// failure, not the place (else every input would look new).
fn kind(message: &str) -> u64 {
    key(message
        .chars()
        .filter(|c| !c.is_ascii_digit())
        .take(40)
        .collect::<String>())
}

/// A count on a log scale (0, 1, 2-3, 4-7, ...).
fn bucket(n: u64) -> u32 {
    64 - n.leading_zeros()
}

/// The tlog reader alone: every byte is part of a record or a skip, and
/// the counts agree with the reader's stats. Returns the record count.
pub fn tlog_reader(data: &[u8]) -> u64 {
    let mut reader = TlogReader::new(data);
    let mut skipped = 0u64;
    let mut records = 0u64;
    while let Ok(Some(ev)) = reader.next_event() {
        match ev {
            TlogEvent::Record(_) => records += 1,
            TlogEvent::Skipped { len, .. } => skipped += len,
        }
    }
    let stats = reader.stats();
    assert_eq!(stats.records, records);
    assert_eq!(stats.skipped_bytes, skipped);
    assert!(skipped <= data.len() as u64);
    records
}

/// The tlog target's fixed frame and grids (built once, not per input).
pub struct Tlog {
    frame: LocalFrame,
    grid: AuditGrid,
    safety: crate::config::Safety,
}

impl Default for Tlog {
    fn default() -> Self {
        Tlog {
            frame: LocalFrame::new(Geo {
                lat_deg: 47.397742,
                lon_deg: 8.545594,
                alt_m: 488.0,
            })
            .expect("a valid frame origin"),
            grid: AuditGrid {
                cell_m: 10.0,
                step_s: 4.0,
                rho_cells: 0.2,
            },
            safety: crate::config::Safety {
                epsilon_cells: 0.1,
                rho_cells: 0.2,
                max_range_m: 2000.0,
            },
        }
    }
}

impl Tlog {
    /// The replay pipeline on a tlog: the recording (the reader's records
    /// into a fleet state per vehicle), whose records and skips must fit in
    /// the input, then states, start fleet, unusable data, audit and its
    /// descriptions. One parse per input (the reader alone is
    /// [`tlog_reader`]): the recording is what costs.
    pub fn run(&self, data: &[u8]) -> u64 {
        let rec = match Recording::read(data, &self.frame, 255) {
            Ok(rec) => rec,
            // A slice never fails to read; should one, it is an outcome.
            Err(e) => return key((0u8, kind(&e.to_string()))),
        };
        let skipped: u64 = rec.skipped.iter().map(|s| s.len).sum();
        // The shortest record: a timestamp and a MAVLink 1 frame with an
        // empty payload.
        const MIN_RECORD_LEN: u64 = TIMESTAMP_LEN as u64 + 8;
        assert!(
            rec.records
                .saturating_mul(MIN_RECORD_LEN)
                .saturating_add(skipped)
                <= data.len() as u64,
            "{} records and {skipped} skipped bytes in {} bytes",
            rec.records,
            data.len()
        );
        let records = rec.records;
        let mut fleets = 0u32;
        for t in [
            0.0,
            rec.all_positioned_s(),
            rec.end_s * 0.5,
            rec.end_s + 1.0,
        ] {
            let st = rec.state_at(t);
            fleets += u32::from(replay::start_fleet(&st, 10.0, 4.0, &self.safety).is_ok());
        }
        let unusable = replay::unusable(&rec, None, self.grid);
        let report = replay::audit(&rec, None, self.grid);
        for v in &report.violations {
            let _ = replay::describe(v, &rec, None, self.grid);
        }
        key((
            1u8,
            bucket(records),
            rec.vehicles.len(),
            bucket(rec.skipped.len() as u64),
            bucket(rec.bad_timestamps.len() as u64),
            bucket(rec.unfixed),
            fleets,
            unusable.len(),
            bucket(report.violations.len() as u64),
        ))
    }
}

/// The messages the fleet state reads.
const FLEET_IDS: [u32; 12] = [0, 1, 2, 22, 24, 30, 32, 33, 42, 77, 242, 253];

/// The frame decoder into one long-lived fleet state, as the hub feeds it.
pub struct Frames {
    fleet: Fleet,
    now: Duration,
    split: FrameSplitter,
}

impl Default for Frames {
    fn default() -> Self {
        Frames {
            fleet: Fleet::new(255, Duration::from_secs(3)),
            now: Duration::ZERO,
            split: FrameSplitter::new(),
        }
    }
}

impl Frames {
    /// `data` as a datagram (split, CRC-checked, decoded, into the fleet),
    /// and as the payload of a message the fleet reads (first byte picks
    /// it, then system and component id); then every vehicle's position
    /// is validated as the bridge would.
    pub fn run(&mut self, data: &[u8]) -> u64 {
        self.now += Duration::from_millis(7);
        let mut ids = 0u64;
        let mut updates = 0u32;
        let mut touched = [false; 256];
        self.split.push(data);
        while let Pulled::Frame(slot) = self.split.pull() {
            let header = slot.header();
            if let Ok(m) = slot.decode() {
                ids |= 1 << (m.message_id() % 64);
                if let Ok(s) = u8::try_from(header.system_id) {
                    touched[usize::from(s)] = true;
                }
                updates += u32::from(self.fleet.update(&header, &m, self.now));
            }
        }
        // A datagram's tail never waits for the next one.
        self.split.discard_partial();
        let mut framed = None;
        if data.len() >= 3 {
            let id = FLEET_IDS[usize::from(data[0]) % FLEET_IDS.len()];
            let header = MavHeader {
                system_id: u32::from(data[1]),
                component_id: data[2],
                sequence: 0,
            };
            touched[usize::from(data[1])] = true;
            framed = Some(match Msg::parse(MavlinkVersion::V2, id, &data[3..]) {
                Ok(m) => {
                    updates += u32::from(self.fleet.update(&header, &m, self.now));
                    Ok(id)
                }
                Err(_) => Err(id),
            });
        }
        // The vehicles this input touched (a fixed array: no allocation).
        let mut valid = 0u32;
        for (s, _) in touched.iter().enumerate().filter(|(_, t)| **t) {
            if let Some(g) = self.fleet.get(s as u8).and_then(|v| v.global) {
                let geo = Geo {
                    lat_deg: g.lat_deg,
                    lon_deg: g.lon_deg,
                    alt_m: 0.0,
                };
                valid += u32::from(geo.validate("fuzz").is_ok());
            }
        }
        key((ids, updates, framed, bucket(u64::from(valid))))
    }
}

/// The config: any text parses or fails with an error, and a valid
/// config's fleet maps (and its ids narrow to sysids or are refused).
pub fn config(data: &[u8]) -> u64 {
    use crate::config::{Config, ConfigError};
    let text = String::from_utf8_lossy(data);
    match Config::from_toml(&text, "fuzz") {
        Ok(cfg) => key((
            0u8,
            cfg.vehicles.len(),
            cfg.fleet().is_ok(),
            cfg.mavlink_sysids("run").is_ok(),
        )),
        Err(ConfigError::Syntax { source, .. }) => key((1u8, kind(source.message()))),
        Err(ConfigError::Schema { message, .. }) => key((2u8, kind(&message))),
        Err(ConfigError::Invalid { field, .. }) => key((3u8, kind(&field))),
        Err(e) => key((4u8, kind(&e.to_string()))),
    }
}

/// The mission files (.plan JSON and QGC WPL 110): parse, validate, write
/// back in both formats and parse again.
pub fn mission(data: &[u8]) -> u64 {
    use crate::mission::{FileFormat, Mission, MissionFileError};
    let text = String::from_utf8_lossy(data);
    match Mission::parse(&text) {
        Ok(m) => {
            let valid = m.validate().is_ok();
            let mut back = [false; 2];
            for (i, f) in [FileFormat::Plan, FileFormat::Wpl].into_iter().enumerate() {
                back[i] = Mission::parse(&m.to_text(f)).is_ok();
            }
            key((0u8, bucket(m.items.len() as u64), valid, back))
        }
        Err(MissionFileError::Format { what, detail }) => key((1u8, kind(&what), kind(&detail))),
        Err(MissionFileError::Item { detail, .. }) => key((2u8, kind(&detail))),
        Err(e) => key((3u8, kind(&e.to_string()))),
    }
}
