//! Telemetry logs (.tlog): each record is an 8-byte big-endian u64 of
//! microseconds since the Unix epoch followed by one raw MAVLink 1 or 2 frame,
//! with no length field (the format of pymavlink and MAVProxy).
//!
//! The reader streams from any `Read`, reuses one buffer and one frame slot
//! (no allocation per message), never panics on any input, and after corrupt
//! or truncated bytes resynchronises on the next record whose frame has a
//! valid CRC, reporting the byte offset and length it skipped. Depends on
//! [`super::frame`] and std I/O.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

use mavlink::{MavHeader, MavlinkVersion, consts, error::ParserError};

use super::frame::{Msg, RawSlot, SlotCheck, check_frame_into, encode_with_header};
use crate::exit::{self, Coded};

/// Bytes of the timestamp that precedes each frame.
pub const TIMESTAMP_LEN: usize = 8;
/// The longest possible record.
pub const MAX_RECORD_LEN: usize = TIMESTAMP_LEN + consts::MAX_FRAME_SIZE;

/// Errors opening or writing a tlog.
#[derive(Debug, thiserror::Error)]
pub enum TlogError {
    #[error("cannot open tlog {path}: {source}")]
    Open { path: PathBuf, source: io::Error },
    #[error("cannot read tlog at byte {offset}: {source}")]
    Read { offset: u64, source: io::Error },
    #[error("cannot write tlog: {source}")]
    Write { source: io::Error },
}

impl Coded for TlogError {
    fn exit_code(&self) -> u8 {
        match self {
            Self::Open { .. } => exit::BAD_INPUT,
            _ => exit::FAILURE,
        }
    }
}

/// The largest jump between consecutive record timestamps taken as real: a
/// record found by resynchronising after corrupt bytes can have a CRC-valid
/// frame behind damaged timestamp bytes, and one such timestamp must not
/// stretch the log to centuries (or stall a playback).
pub const MAX_TIMESTAMP_JUMP_US: u64 = 3_600_000_000;

/// A log's time base, guarded against damaged timestamps: each record's
/// timestamp, or its predecessor's when it jumps more than
/// [`MAX_TIMESTAMP_JUMP_US`] either way (the first record is taken as is).
#[derive(Debug, Clone, Copy, Default)]
pub struct TimeBase {
    prev_us: Option<u64>,
}

impl TimeBase {
    /// The time to use for a record stamped `ts_us`, and whether the stamp
    /// was damaged.
    pub fn next(&mut self, ts_us: u64) -> (u64, bool) {
        let damaged = self
            .prev_us
            .is_some_and(|p| p.abs_diff(ts_us) > MAX_TIMESTAMP_JUMP_US);
        let t = if damaged {
            self.prev_us.unwrap_or(ts_us)
        } else {
            ts_us
        };
        self.prev_us = Some(t);
        (t, damaged)
    }
}

/// Records on each side of a record whose timestamps judge it.
pub const TIME_WINDOW: usize = 4;

/// A log's time base judged by neighbours, so that no single record — not
/// even the first — can drag the others with it: a record's timestamp is
/// good when it is within [`MAX_TIMESTAMP_JUMP_US`] of at least half of the
/// (up to) [`TIME_WINDOW`] records before and after it (raw timestamps); a
/// damaged one gets the last good record's time, or, before any good one,
/// the median of its neighbours. A real gap (recording paused) keeps the
/// records on both sides: each has its own side's half of the window.
///
/// Items ride along with their timestamps and come out in order, at most
/// [`TIME_WINDOW`] records late; call [`TimeRepair::finish`] at the end.
#[derive(Debug, Clone)]
pub struct TimeRepair<T> {
    before: std::collections::VecDeque<u64>,
    pending: std::collections::VecDeque<(u64, T)>,
    last_good: Option<u64>,
}

impl<T> Default for TimeRepair<T> {
    fn default() -> Self {
        Self {
            before: Default::default(),
            pending: Default::default(),
            last_good: None,
        }
    }
}

impl<T> TimeRepair<T> {
    /// Adds a record; returns the oldest one decided, if any:
    /// (time to use, damaged, item).
    pub fn push(&mut self, ts_us: u64, item: T) -> Option<(u64, bool, T)> {
        self.pending.push_back((ts_us, item));
        (self.pending.len() > TIME_WINDOW).then(|| self.decide())
    }

    /// The next record still held at the end of the input.
    pub fn finish(&mut self) -> Option<(u64, bool, T)> {
        (!self.pending.is_empty()).then(|| self.decide())
    }

    fn decide(&mut self) -> (u64, bool, T) {
        let (ts, item) = self
            .pending
            .pop_front()
            .expect("decide is called with a pending record");
        let neighbours: Vec<u64> = self
            .before
            .iter()
            .copied()
            .chain(self.pending.iter().map(|p| p.0))
            .collect();
        let close = neighbours
            .iter()
            .filter(|&&n| n.abs_diff(ts) <= MAX_TIMESTAMP_JUMP_US)
            .count();
        let good = 2 * close >= neighbours.len();
        let t = if good {
            self.last_good = Some(ts);
            ts
        } else {
            // Before any good record: the earliest neighbour that agrees
            // with their median (the log's start, not a moment into it).
            self.last_good.unwrap_or_else(|| {
                let mut n = neighbours.clone();
                n.sort_unstable();
                let median = n[n.len() / 2];
                n.into_iter()
                    .find(|t| t.abs_diff(median) <= MAX_TIMESTAMP_JUMP_US)
                    .unwrap_or(median)
            })
        };
        self.before.push_back(ts);
        if self.before.len() > TIME_WINDOW {
            self.before.pop_front();
        }
        (t, !good, item)
    }
}

/// Microseconds since the Unix epoch now (the tlog time base).
pub fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Writes tlog records.
pub struct TlogWriter<W: Write> {
    out: io::BufWriter<W>,
    records: u64,
}

impl TlogWriter<std::fs::File> {
    /// Creates (truncates) a tlog file.
    pub fn create(path: &Path) -> Result<Self, TlogError> {
        let file = std::fs::File::create(path).map_err(|source| TlogError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self::new(file))
    }
}

impl<W: Write> TlogWriter<W> {
    pub fn new(out: W) -> Self {
        Self {
            out: io::BufWriter::with_capacity(64 * 1024, out),
            records: 0,
        }
    }

    /// Appends one raw frame received or sent at `timestamp_us`.
    pub fn write_frame(&mut self, timestamp_us: u64, frame: &[u8]) -> Result<(), TlogError> {
        self.out
            .write_all(&timestamp_us.to_be_bytes())
            .and_then(|()| self.out.write_all(frame))
            .map_err(|source| TlogError::Write { source })?;
        self.records += 1;
        Ok(())
    }

    /// Encodes and appends one message with an explicit header.
    pub fn write_message(
        &mut self,
        timestamp_us: u64,
        header: MavHeader,
        version: MavlinkVersion,
        msg: &Msg,
    ) -> Result<(), TlogError> {
        self.write_frame(timestamp_us, &encode_with_header(header, version, msg))
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    pub fn flush(&mut self) -> Result<(), TlogError> {
        self.out
            .flush()
            .map_err(|source| TlogError::Write { source })
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(self) -> Result<W, TlogError> {
        self.out.into_inner().map_err(|e| TlogError::Write {
            source: e.into_error(),
        })
    }
}

/// One record of a tlog.
#[derive(Debug)]
pub struct TlogRecord {
    /// Byte offset of the record (its timestamp) in the file.
    pub offset: u64,
    pub timestamp_us: u64,
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub msg_id: u32,
    /// The decoded message, or why a CRC-valid frame could not be decoded
    /// (for example an enum value this dialect does not know).
    pub message: Result<Msg, ParserError>,
}

/// Why bytes were skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkipReason {
    /// Bytes that are not a record with a CRC-valid frame.
    Corrupt,
    /// The file ends inside a record.
    Truncated,
}

/// What the reader yields.
// Records are the common case: boxing them would allocate per message.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum TlogEvent {
    Record(TlogRecord),
    /// `len` bytes from byte `offset` were not a valid record.
    Skipped {
        offset: u64,
        len: u64,
        reason: SkipReason,
    },
}

/// Counters over everything read so far.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct TlogStats {
    pub records: u64,
    pub undecodable: u64,
    pub skipped_regions: u64,
    pub skipped_bytes: u64,
}

/// Streaming tlog reader.
pub struct TlogReader<R> {
    src: R,
    buf: Box<[u8]>,
    start: usize,
    end: usize,
    /// File offset of `buf[0]`.
    base: u64,
    eof: bool,
    slot: RawSlot,
    /// File offset where the current run of bad bytes began.
    skip_from: Option<u64>,
    /// Truncated if the run began with a record cut off by the end of input.
    skip_reason: SkipReason,
    stats: TlogStats,
}

impl TlogReader<std::fs::File> {
    pub fn open(path: &Path) -> Result<Self, TlogError> {
        let file = std::fs::File::open(path).map_err(|source| TlogError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self::new(file))
    }
}

impl<R: Read> TlogReader<R> {
    pub fn new(src: R) -> Self {
        Self {
            src,
            buf: vec![0u8; 256 * 1024].into_boxed_slice(),
            start: 0,
            end: 0,
            base: 0,
            eof: false,
            slot: RawSlot::default(),
            skip_from: None,
            skip_reason: SkipReason::Corrupt,
            stats: TlogStats::default(),
        }
    }

    pub fn stats(&self) -> TlogStats {
        self.stats
    }

    /// The raw bytes of the frame of the record [`Self::next_event`] last
    /// returned, exactly as logged (for re-sending byte for byte); valid
    /// until the next call.
    pub fn last_frame(&self) -> &[u8] {
        self.slot.bytes()
    }

    /// Refills so that at least `MAX_RECORD_LEN` bytes follow `start`, unless
    /// the source ends first.
    fn fill(&mut self) -> Result<(), TlogError> {
        if self.eof || self.end - self.start >= MAX_RECORD_LEN {
            return Ok(());
        }
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.base += self.start as u64;
            self.end -= self.start;
            self.start = 0;
        }
        while !self.eof && self.end < self.buf.len() {
            match self.src.read(&mut self.buf[self.end..]) {
                Ok(0) => self.eof = true,
                Ok(n) => {
                    self.end += n;
                    if self.end - self.start >= MAX_RECORD_LEN {
                        break;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(TlogError::Read {
                        offset: self.base + self.end as u64,
                        source,
                    });
                }
            }
        }
        Ok(())
    }

    fn begin_skip(&mut self, at: u64, reason: SkipReason) {
        if self.skip_from.is_none() {
            self.skip_from = Some(at);
            self.skip_reason = reason;
        }
    }

    fn end_skip(&mut self, until: u64) -> Option<TlogEvent> {
        let from = self.skip_from.take()?;
        let reason = self.skip_reason;
        let len = until - from;
        self.stats.skipped_regions += 1;
        self.stats.skipped_bytes += len;
        Some(TlogEvent::Skipped {
            offset: from,
            len,
            reason,
        })
    }

    /// The next record or skipped region; `None` at the end of the input.
    pub fn next_event(&mut self) -> Result<Option<TlogEvent>, TlogError> {
        loop {
            self.fill()?;
            let here = self.base + self.start as u64;
            let avail = &self.buf[self.start..self.end];
            if avail.is_empty() {
                return Ok(self.end_skip(here));
            }
            let check = if avail.len() <= TIMESTAMP_LEN {
                SlotCheck::Incomplete
            } else {
                check_frame_into(&avail[TIMESTAMP_LEN..], &mut self.slot)
            };
            match check {
                SlotCheck::Valid(len) => {
                    let mut ts = [0u8; TIMESTAMP_LEN];
                    ts.copy_from_slice(&avail[..TIMESTAMP_LEN]);
                    // A run of bad bytes ends at a valid record: report it first
                    // and come back to this record on the next call.
                    if self.skip_from.is_some() {
                        // Bad bytes followed by a good record were corruption,
                        // whatever they looked like at first.
                        self.skip_reason = SkipReason::Corrupt;
                    }
                    if let Some(ev) = self.end_skip(here) {
                        return Ok(Some(ev));
                    }
                    let record = TlogRecord {
                        offset: here,
                        timestamp_us: u64::from_be_bytes(ts),
                        version: self.slot.version().unwrap_or(MavlinkVersion::V2),
                        header: self.slot.header(),
                        msg_id: self.slot.message_id(),
                        message: self.slot.decode(),
                    };
                    self.start += TIMESTAMP_LEN + len;
                    self.stats.records += 1;
                    if record.message.is_err() {
                        self.stats.undecodable += 1;
                    }
                    return Ok(Some(TlogEvent::Record(record)));
                }
                // `fill` guarantees a whole record is buffered unless at EOF,
                // so an incomplete one here may be the truncated end of the
                // file; keep scanning in case a shorter record follows.
                SlotCheck::Incomplete | SlotCheck::Invalid => {
                    let reason = if check == SlotCheck::Incomplete && self.eof {
                        SkipReason::Truncated
                    } else {
                        SkipReason::Corrupt
                    };
                    self.begin_skip(here, reason);
                    // Jump to the next place where a frame marker could follow
                    // a timestamp, instead of re-checking every byte.
                    let rest = &self.buf[self.start + 1..self.end];
                    let next = rest
                        .iter()
                        .skip(TIMESTAMP_LEN)
                        .position(|&b| b == mavlink::MAV_STX || b == mavlink::MAV_STX_V2)
                        .map(|i| i + 1)
                        .unwrap_or_else(|| rest.len().saturating_sub(TIMESTAMP_LEN) + 1);
                    self.start += next.max(1);
                }
            }
        }
    }

    /// Iterates over records only, dropping skip reports (they stay in
    /// [`Self::stats`]).
    pub fn records(self) -> Records<R> {
        Records { reader: self }
    }
}

/// Iterator over the records of a tlog.
pub struct Records<R> {
    reader: TlogReader<R>,
}

impl<R> Records<R> {
    pub fn stats(&self) -> TlogStats {
        self.reader.stats
    }
}

impl<R: Read> Iterator for Records<R> {
    type Item = Result<TlogRecord, TlogError>;
    fn next(&mut self) -> Option<Self::Item> {
        loop {
            match self.reader.next_event() {
                Ok(Some(TlogEvent::Record(r))) => return Some(Ok(r)),
                Ok(Some(TlogEvent::Skipped { .. })) => continue,
                Ok(None) => return None,
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    fn msg(i: u32) -> Msg {
        Msg::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: i,
            lat: 473_977_000 + i as i32,
            lon: 85_455_000,
            alt: 500_000,
            relative_alt: 20_000,
            vx: 1,
            vy: -2,
            vz: 3,
            hdg: 9000,
        })
    }

    fn header(i: u32) -> MavHeader {
        MavHeader {
            system_id: 1 + i % 3,
            component_id: 1,
            sequence: i as u8,
        }
    }

    fn log(n: u32) -> Vec<u8> {
        let mut w = TlogWriter::new(Vec::new());
        for i in 0..n {
            let version = if i % 4 == 0 {
                MavlinkVersion::V1
            } else {
                MavlinkVersion::V2
            };
            w.write_message(
                1_700_000_000_000_000 + u64::from(i),
                header(i),
                version,
                &msg(i),
            )
            .unwrap();
        }
        w.into_inner().unwrap()
    }

    fn events(bytes: &[u8]) -> Vec<TlogEvent> {
        let mut r = TlogReader::new(bytes);
        let mut out = Vec::new();
        while let Some(ev) = r.next_event().unwrap() {
            out.push(ev);
        }
        out
    }

    #[test]
    fn round_trip_keeps_count_timestamps_headers_and_messages() {
        let bytes = log(1000);
        let records: Vec<_> = TlogReader::new(&bytes[..])
            .records()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(records.len(), 1000);
        for (i, r) in records.iter().enumerate() {
            let i = i as u32;
            assert_eq!(r.timestamp_us, 1_700_000_000_000_000 + u64::from(i));
            assert_eq!(r.header, header(i));
            assert_eq!(r.message.as_ref().unwrap(), &msg(i));
        }
    }

    #[test]
    fn corrupt_bytes_are_skipped_and_reported_with_offset_and_length() {
        let clean = log(10);
        // Insert 13 garbage bytes after the third record.
        let offsets: Vec<u64> = TlogReader::new(&clean[..])
            .records()
            .map(|r| r.unwrap().offset)
            .collect();
        let cut = offsets[3] as usize;
        let mut bad = clean[..cut].to_vec();
        bad.extend_from_slice(&[0xFD; 13]);
        bad.extend_from_slice(&clean[cut..]);
        let ev = events(&bad);
        let skipped: Vec<_> = ev
            .iter()
            .filter_map(|e| match e {
                TlogEvent::Skipped {
                    offset,
                    len,
                    reason,
                } => Some((*offset, *len, *reason)),
                _ => None,
            })
            .collect();
        assert_eq!(skipped, vec![(cut as u64, 13, SkipReason::Corrupt)]);
        let n = ev
            .iter()
            .filter(|e| matches!(e, TlogEvent::Record(_)))
            .count();
        assert_eq!(n, 10);
    }

    #[test]
    fn truncated_tail_is_reported() {
        let clean = log(5);
        let cut = clean.len() - 4;
        let ev = events(&clean[..cut]);
        let last = ev.last().unwrap();
        match last {
            TlogEvent::Skipped { len, reason, .. } => {
                assert_eq!(*reason, SkipReason::Truncated);
                assert!(*len > 0);
            }
            other => panic!("expected a truncated tail, got {other:?}"),
        }
        assert_eq!(
            ev.iter()
                .filter(|e| matches!(e, TlogEvent::Record(_)))
                .count(),
            4
        );
    }

    #[test]
    fn flipped_byte_loses_only_that_record() {
        let clean = log(20);
        let offsets: Vec<u64> = TlogReader::new(&clean[..])
            .records()
            .map(|r| r.unwrap().offset)
            .collect();
        let mut bad = clean.clone();
        bad[offsets[7] as usize + 15] ^= 0xFF;
        let mut r = TlogReader::new(&bad[..]);
        let mut n = 0;
        while let Some(ev) = r.next_event().unwrap() {
            if let TlogEvent::Record(rec) = ev {
                assert_ne!(rec.offset, offsets[7]);
                n += 1;
            }
        }
        assert_eq!(n, 19);
        assert_eq!(r.stats().skipped_regions, 1);
        assert_eq!(
            r.stats().skipped_bytes,
            offsets[8] - offsets[7],
            "exactly the damaged record is skipped"
        );
    }

    #[test]
    fn last_frame_is_the_logged_frame_byte_for_byte() {
        let bytes = log(30);
        let mut r = TlogReader::new(&bytes[..]);
        let (mut n, mut covered) = (0, 0);
        while let Some(ev) = r.next_event().unwrap() {
            let TlogEvent::Record(rec) = ev else {
                panic!("clean log")
            };
            let start = rec.offset as usize + TIMESTAMP_LEN;
            let frame = r.last_frame();
            assert_eq!(frame, &bytes[start..start + frame.len()]);
            n += 1;
            covered += TIMESTAMP_LEN + frame.len();
        }
        assert_eq!(n, 30);
        // Whole records: the frames and timestamps tile the file.
        assert_eq!(covered, bytes.len());
    }

    #[test]
    fn a_damaged_timestamp_takes_its_predecessors_time() {
        let mut tb = TimeBase::default();
        let t = 1_700_000_000_000_000;
        assert_eq!(tb.next(t), (t, false));
        assert_eq!(tb.next(t + 20_000), (t + 20_000, false));
        assert_eq!(tb.next(0xFDFD_FDA4_EE7E_4DEA), (t + 20_000, true));
        assert_eq!(tb.next(t + 40_000), (t + 40_000, false));
        assert_eq!(tb.next(t - 1), (t - 1, false), "a small step back is real");
    }

    fn repaired(ts: &[u64]) -> Vec<(u64, bool)> {
        let mut r = TimeRepair::default();
        let mut out: Vec<(u64, bool)> = ts
            .iter()
            .filter_map(|&t| r.push(t, ()))
            .map(|(t, d, ())| (t, d))
            .collect();
        while let Some((t, d, ())) = r.finish() {
            out.push((t, d));
        }
        out
    }

    /// A damaged first record used to make every later (good) record
    /// "damaged" and the log 0 s long; now only it is damaged, and it
    /// takes its neighbours' time.
    #[test]
    fn a_damaged_first_timestamp_is_the_only_one_damaged() {
        let t = 1_700_000_000_000_000u64;
        let mut ts: Vec<u64> = (0..20).map(|k| t + k * 20_000).collect();
        ts[0] = 0xFDFD_FDA4_EE7E_4DEA;
        let r = repaired(&ts);
        assert_eq!(r.len(), 20);
        assert!(r[0].1, "{r:?}");
        assert!(r[1..].iter().all(|x| !x.1), "{r:?}");
        assert_eq!(&r[1..].iter().map(|x| x.0).collect::<Vec<_>>(), &ts[1..]);
        assert_eq!(r[0].0, ts[1], "the log starts where the good records do");
        // In the middle and at the end: the predecessor's time.
        let mut ts: Vec<u64> = (0..20).map(|k| t + k * 20_000).collect();
        ts[7] = 3;
        ts[19] = u64::MAX;
        let r = repaired(&ts);
        let bad: Vec<usize> = (0..20).filter(|&i| r[i].1).collect();
        assert_eq!(bad, [7, 19]);
        assert_eq!((r[7].0, r[19].0), (ts[6], ts[18]));
    }

    #[test]
    fn a_real_gap_keeps_both_sides() {
        let t = 1_700_000_000_000_000u64;
        let ts: Vec<u64> = (0..20)
            .map(|k| {
                t + k * 20_000
                    + if k >= 10 {
                        5 * MAX_TIMESTAMP_JUMP_US
                    } else {
                        0
                    }
            })
            .collect();
        let r = repaired(&ts);
        assert!(r.iter().all(|x| !x.1), "{r:?}");
        assert_eq!(r.iter().map(|x| x.0).collect::<Vec<_>>(), ts);
    }

    #[test]
    fn empty_input_is_empty() {
        assert!(events(&[]).is_empty());
        let ev = events(&[1, 2, 3]);
        assert_eq!(ev.len(), 1);
    }

    /// A reader that hands out one byte at a time must give the same result.
    #[test]
    fn tiny_reads_give_the_same_records() {
        struct OneByte<'a>(&'a [u8]);
        impl Read for OneByte<'_> {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                if self.0.is_empty() || buf.is_empty() {
                    return Ok(0);
                }
                buf[0] = self.0[0];
                self.0 = &self.0[1..];
                Ok(1)
            }
        }
        let bytes = log(50);
        let n = TlogReader::new(OneByte(&bytes)).records().count();
        assert_eq!(n, 50);
    }
}
