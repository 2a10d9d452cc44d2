//! Bounded fuzzing on stable Rust of every parser that takes outside
//! bytes: the tlog reader (through the whole replay pipeline: recording,
//! states, audit), the frame decoder into the fleet state (raw datagrams,
//! and well-framed payloads of the messages the fleet reads), the config
//! and the mission files (.plan and QGC WPL). No input may panic.
//!
//! Each target mutates the seeds of `tests/fuzz_corpus/<target>/` with a
//! seeded generator (bit flips, byte sets, interesting values, inserts,
//! deletions, duplications, splices), keeping some mutants as new seeds.
//! A default run is a few thousand executions per target (deterministic);
//! `MAVDOCK_FUZZ_SECS=S` runs each target for S seconds instead (CI runs it
//! bounded), `MAVDOCK_FUZZ_EXECS=N` for N executions (with both, whichever
//! ends first; `cargo test --profile fuzz` keeps overflow checks at full
//! optimisation for long runs). A panicking input is written to
//! `target/tmp/fuzz-crash-<target>.bin` and fails the test. Executions and
//! rates are printed.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::time::{Duration, Instant};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz_corpus")
        .join(target);
    let mut out: Vec<Vec<u8>> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    out.sort();
    assert!(!out.is_empty(), "no seeds in {}", dir.display());
    out
}

fn mutate(rng: &mut Rng, input: &mut Vec<u8>, pool: &[Vec<u8>]) {
    const INTERESTING: [u8; 8] = [0, 1, 0x7F, 0x80, 0xFF, 0xFD, 0xFE, b'\n'];
    for _ in 0..1 + rng.below(8) {
        let len = input.len();
        match rng.below(8) {
            0 if len > 0 => {
                let i = rng.below(len);
                input[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                input[i] = rng.next() as u8;
            }
            2 if len > 0 => {
                let i = rng.below(len);
                input[i] = INTERESTING[rng.below(INTERESTING.len())];
            }
            3 => {
                let i = rng.below(len + 1);
                input.insert(i, rng.next() as u8);
            }
            4 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                input.drain(a..b);
            }
            5 if len > 0 && len < 1 << 16 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                let chunk = input[a..b].to_vec();
                let at = rng.below(len + 1);
                input.splice(at..at, chunk);
            }
            6 => {
                let other = &pool[rng.below(pool.len())];
                if !other.is_empty() {
                    let a = rng.below(other.len());
                    let b = (a + 1 + rng.below(256)).min(other.len());
                    let at = rng.below(len + 1);
                    input.splice(at..at, other[a..b].iter().copied());
                }
            }
            _ if len > 0 => {
                // A whole 8-byte field (a timestamp, a coordinate) set wild.
                let i = rng.below(len);
                let v = match rng.below(4) {
                    0 => u64::MAX,
                    1 => 0,
                    2 => rng.next(),
                    _ => 1 << 63,
                };
                for (k, b) in v.to_be_bytes().iter().enumerate() {
                    if let Some(x) = input.get_mut(i + k) {
                        *x = *b;
                    }
                }
            }
            _ => input.push(rng.next() as u8),
        }
    }
}

/// Runs `target` on mutants of the target's seeds; returns executions.
fn fuzz(name: &str, mut target: impl FnMut(&[u8])) -> u64 {
    let budget = std::env::var("MAVDOCK_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0);
    // A fixed count (the 10 M per target, measured once) beats a
    // time budget for a report: it does not depend on the machine's load.
    let execs_wanted = std::env::var("MAVDOCK_FUZZ_EXECS")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .filter(|n| *n > 0);
    let max_execs: u64 = match (execs_wanted, budget) {
        (Some(n), _) => n,
        (None, Some(_)) => u64::MAX,
        (None, None) => 3_000,
    };
    let deadline = budget.map(|s| Instant::now() + Duration::from_secs_f64(s.min(3600.0)));
    let mut pool = seeds(name);
    let n_seeds = pool.len();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ name.len() as u64);
    let start = Instant::now();
    let mut execs = 0u64;
    // Every seed as is first.
    let mut queue: Vec<Vec<u8>> = pool.clone();
    while execs < max_execs {
        if execs.is_multiple_of(256) && deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        let input = queue.pop().unwrap_or_else(|| {
            let mut m = pool[rng.below(pool.len())].clone();
            mutate(&mut rng, &mut m, &pool);
            m
        });
        let r = catch_unwind(AssertUnwindSafe(|| target(&input)));
        execs += 1;
        if r.is_err() {
            let path =
                Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-crash-{name}.bin"));
            std::fs::write(&path, &input).unwrap();
            panic!(
                "fuzz target {name} panicked after {execs} executions; input in {}",
                path.display()
            );
        }
        // Keep some mutants as seeds (bounded), replacing older mutants.
        if rng.below(32) == 0 && input.len() <= 1 << 16 {
            if pool.len() < n_seeds + 256 {
                pool.push(input);
            } else {
                let i = n_seeds + rng.below(256);
                pool[i] = input;
            }
        }
    }
    let s = start.elapsed().as_secs_f64();
    eprintln!(
        "fuzz {name}: {execs} executions in {s:.1} s ({:.0}/s)",
        execs as f64 / s.max(1e-9)
    );
    execs
}

#[test]
fn fuzz_tlog_through_replay() {
    use mavdock::bridge::replay::{self, AuditGrid, Recording};
    use mavdock::geo::{Geo, LocalFrame};
    use mavdock::link::tlog::{TlogEvent, TlogReader};
    let frame = LocalFrame::new(Geo {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
    })
    .unwrap();
    let g = AuditGrid {
        cell_m: 10.0,
        step_s: 4.0,
        rho_cells: 0.2,
    };
    let safety = mavdock::config::Safety {
        epsilon_cells: 0.1,
        rho_cells: 0.2,
        max_range_m: 2000.0,
    };
    let n = fuzz("tlog", |data| {
        // The reader accounts for every byte.
        let mut reader = TlogReader::new(data);
        let mut skipped = 0;
        while let Ok(Some(ev)) = reader.next_event() {
            if let TlogEvent::Skipped { len, .. } = ev {
                skipped += len;
            }
        }
        assert_eq!(reader.stats().skipped_bytes, skipped);
        assert!(skipped <= data.len() as u64);
        // The replay pipeline takes whatever it reads.
        let Ok(rec) = Recording::read(data, &frame, 255) else {
            return;
        };
        for t in [
            0.0,
            rec.all_positioned_s(),
            rec.end_s * 0.5,
            rec.end_s + 1.0,
        ] {
            let st = rec.state_at(t);
            let _ = replay::start_fleet(&st, 10.0, 4.0, &safety);
        }
        let _ = replay::unusable(&rec, None, g);
        let report = replay::audit(&rec, None, g);
        for v in &report.violations {
            let _ = replay::describe(v, &rec, None, g);
        }
    });
    assert!(n > 0);
}

#[test]
fn fuzz_frames_into_the_fleet() {
    use mavdock::link::Msg;
    use mavdock::link::fleet::Fleet;
    use mavdock::link::frame::{FrameSplitter, Pulled};
    use mavlink::{MavHeader, MavlinkVersion, Message};
    // The messages the fleet state reads.
    const IDS: [u32; 12] = [0, 1, 2, 22, 24, 30, 32, 33, 42, 77, 242, 253];
    let mut fleet = Fleet::new(255, Duration::from_secs(3));
    let mut now = Duration::ZERO;
    let n = fuzz("frame", |data| {
        now += Duration::from_millis(7);
        // Raw: as a datagram.
        let mut split = FrameSplitter::new();
        split.push(data);
        while let Pulled::Frame(slot) = split.pull() {
            let header = slot.header();
            if let Ok(m) = slot.decode() {
                fleet.update(&header, &m, now);
            }
        }
        split.discard_partial();
        // Framed: a payload of a message the fleet reads.
        if data.len() >= 3 {
            let id = IDS[usize::from(data[0]) % IDS.len()];
            let header = MavHeader {
                system_id: u32::from(data[1]),
                component_id: data[2],
                sequence: 0,
            };
            if let Ok(m) = Msg::parse(MavlinkVersion::V2, id, &data[3..]) {
                fleet.update(&header, &m, now);
            }
        }
        for s in 0..=255u8 {
            if let Some(v) = fleet.get(s)
                && let Some(g) = v.global
            {
                let _ = mavdock::geo::Geo {
                    lat_deg: g.lat_deg,
                    lon_deg: g.lon_deg,
                    alt_m: 0.0,
                }
                .validate("fuzz");
            }
        }
    });
    assert!(n > 0);
}

#[test]
fn fuzz_config() {
    use mavdock::config::Config;
    let n = fuzz("config", |data| {
        let text = String::from_utf8_lossy(data);
        if let Ok(cfg) = Config::from_toml(&text, "fuzz") {
            let _ = cfg.fleet();
        }
    });
    assert!(n > 0);
}

#[test]
fn fuzz_mission_files() {
    use mavdock::mission::{FileFormat, Mission};
    let n = fuzz("mission", |data| {
        let text = String::from_utf8_lossy(data);
        if let Ok(m) = Mission::parse(&text) {
            let _ = m.validate();
            for f in [FileFormat::Plan, FileFormat::Wpl] {
                let _ = Mission::parse(&m.to_text(f));
            }
        }
    });
    assert!(n > 0);
}
