//! Bounded fuzzing on stable Rust of every parser that takes outside
//! bytes: the tlog reader (through the whole replay pipeline: recording,
//! states, audit), the frame decoder into the fleet state (raw datagrams,
//! and well-framed payloads of the messages the fleet reads), the config
//! and the mission files (.plan and QGC WPL). No input may panic. The
//! target bodies are `mavdock::fuzzing`'s, shared with the cargo-fuzz
//! crate in fuzz/.
//!
//! Each target mutates the seeds of `tests/fuzz_corpus/<target>/` with a
//! seeded generator (bit flips, byte sets, interesting values, inserts,
//! deletions, duplications, splices), inputs bounded to a per-target size
//! so an execution costs the same all run long. A mutant enters the pool
//! (bounded) when its outcome key (the target's summary of the path
//! taken: a coverage proxy) is new, and now and then at random.
//! A default run is a few thousand executions per target (deterministic);
//! `MAVDOCK_FUZZ_SECS=S` runs each target for S seconds instead (CI runs it
//! bounded), `MAVDOCK_FUZZ_EXECS=N` for N executions (with both, whichever
//! ends first; `cargo test --profile fuzz` keeps overflow checks at full
//! optimisation for long runs). Progress is printed every 10 s. A
//! panicking input is written to `target/tmp/fuzz-crash-<target>.bin` and
//! fails the test. Executions and rates are printed.

use std::collections::HashSet;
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

/// Mutates `input` in place; never lets it grow past `max_len`.
fn mutate(rng: &mut Rng, input: &mut Vec<u8>, pool: &[Vec<u8>], max_len: usize) {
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
            3 if len < max_len => {
                let i = rng.below(len + 1);
                input.insert(i, rng.next() as u8);
            }
            4 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                input.drain(a..b);
            }
            5 if len > 0 && len < max_len => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                let chunk = input[a..b].to_vec();
                let at = rng.below(len + 1);
                input.splice(at..at, chunk);
            }
            6 if len < max_len => {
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
            _ if len < max_len => input.push(rng.next() as u8),
            _ => {}
        }
    }
    input.truncate(max_len);
}

/// Runs `target` on mutants of the target's seeds, inputs at most
/// `max_len` bytes; returns executions.
fn fuzz(name: &str, max_len: usize, mut target: impl FnMut(&[u8]) -> u64) -> u64 {
    const POOL_MUTANTS: usize = 256;
    const PROGRESS: Duration = Duration::from_secs(10);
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
    let deadline = budget.map(|s| Instant::now() + Duration::from_secs_f64(s.min(86_400.0)));
    let mut pool = seeds(name);
    let n_seeds = pool.len();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ name.len() as u64);
    let start = Instant::now();
    let mut next_progress = start + PROGRESS;
    let mut last = (start, 0u64);
    let mut execs = 0u64;
    // Outcome keys seen (bounded: past the cap, only random keeps).
    let mut outcomes: HashSet<u64> = HashSet::new();
    let mut kept_new = 0u64;
    // Every seed as is first, then mutants in one reused buffer.
    let mut queue: Vec<Vec<u8>> = pool.clone();
    let mut input: Vec<u8> = Vec::with_capacity(max_len);
    while execs < max_execs {
        if execs.is_multiple_of(256) {
            let now = Instant::now();
            if deadline.is_some_and(|d| now >= d) {
                break;
            }
            if now >= next_progress {
                let window_s = now.duration_since(last.0).as_secs_f64();
                let mean_len = pool.iter().map(Vec::len).sum::<usize>() / pool.len();
                eprintln!(
                    "fuzz {name}: {execs} execs, {:.1} s, {:.0}/s now, {:.0}/s overall; \
                     pool {} (mean {mean_len} B), outcomes {}, new-outcome keeps {kept_new}",
                    now.duration_since(start).as_secs_f64(),
                    (execs - last.1) as f64 / window_s.max(1e-9),
                    execs as f64 / now.duration_since(start).as_secs_f64().max(1e-9),
                    pool.len(),
                    outcomes.len(),
                );
                last = (now, execs);
                next_progress = now + PROGRESS;
            }
        }
        input.clear();
        match queue.pop() {
            Some(seed) => input.extend_from_slice(&seed),
            None => {
                input.extend_from_slice(&pool[rng.below(pool.len())]);
                mutate(&mut rng, &mut input, &pool, max_len);
            }
        }
        let r = catch_unwind(AssertUnwindSafe(|| target(&input)));
        execs += 1;
        let outcome = match r {
            Ok(o) => o,
            Err(_) => {
                let path =
                    Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-crash-{name}.bin"));
                std::fs::write(&path, &input).unwrap();
                panic!(
                    "fuzz target {name} panicked after {execs} executions; input in {}",
                    path.display()
                );
            }
        };
        // Keep a mutant with a new outcome, and some at random, replacing
        // older mutants once the pool is full.
        let new = outcomes.len() < 1 << 20 && outcomes.insert(outcome);
        kept_new += u64::from(new);
        if new || rng.below(64) == 0 {
            if pool.len() < n_seeds + POOL_MUTANTS {
                pool.push(input.clone());
            } else {
                let i = n_seeds + rng.below(POOL_MUTANTS);
                pool[i].clear();
                pool[i].extend_from_slice(&input);
            }
        }
    }
    let s = start.elapsed().as_secs_f64();
    eprintln!(
        "fuzz {name}: {execs} executions in {s:.1} s ({:.0}/s); pool {}, outcomes {}",
        execs as f64 / s.max(1e-9),
        pool.len(),
        outcomes.len(),
    );
    execs
}

// Input bounds: a few times the largest seed, room to splice seeds
// together; past that an execution only costs more, not more paths.

#[test]
fn fuzz_tlog_through_replay() {
    let target = mavdock::fuzzing::Tlog::default();
    assert!(fuzz("tlog", 4 << 10, |data| target.run(data)) > 0);
}

#[test]
fn fuzz_frames_into_the_fleet() {
    let mut target = mavdock::fuzzing::Frames::default();
    assert!(fuzz("frame", 1 << 10, |data| target.run(data)) > 0);
}

#[test]
fn fuzz_config() {
    assert!(fuzz("config", 4 << 10, mavdock::fuzzing::config) > 0);
}

#[test]
fn fuzz_mission_files() {
    assert!(fuzz("mission", 4 << 10, mavdock::fuzzing::mission) > 0);
}
