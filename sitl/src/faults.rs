//! Seeded link faults: loss, duplication, reordering, latency, silence.
//!
//! A [`FaultyLink`] is one direction of one vehicle's link: packets go in with
//! the simulation time they were sent, and come out at the simulation time they
//! arrive. I/O-free; randomness only from its own seeded generator, so the
//! fault pattern for a given packet sequence is fixed by the seed.

use std::collections::BinaryHeap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Fault settings of one link (both directions use the same settings).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkFaults {
    /// Probability that a packet is dropped.
    pub loss: f64,
    /// Probability that a packet is delivered twice.
    pub duplicate: f64,
    /// Probability that a packet is held back so later ones overtake it.
    pub reorder: f64,
    /// Constant one-way delay.
    pub latency_s: f64,
    /// Extra uniformly distributed delay in [0, jitter_s].
    pub jitter_s: f64,
}

/// How long a reordered packet is held back beyond its normal delay.
pub const REORDER_HOLD_S: f64 = 0.05;

impl LinkFaults {
    pub fn is_clean(&self) -> bool {
        self.loss == 0.0
            && self.duplicate == 0.0
            && self.reorder == 0.0
            && self.latency_s == 0.0
            && self.jitter_s == 0.0
    }

    pub fn validate(&self, what: &str) -> Result<(), String> {
        for (name, p) in [
            ("loss", self.loss),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "{what}.{name} must be a probability in [0, 1], got {p}"
                ));
            }
        }
        for (name, s) in [("latency_s", self.latency_s), ("jitter_s", self.jitter_s)] {
            if !(s.is_finite() && s >= 0.0) {
                return Err(format!("{what}.{name} must be >= 0, got {s}"));
            }
        }
        Ok(())
    }
}

#[derive(Debug, PartialEq, Eq)]
struct Pending<T> {
    due_us: u64,
    order: u64,
    item: T,
}

impl<T: Eq> Ord for Pending<T> {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        // Min-heap on (due, order).
        (other.due_us, other.order).cmp(&(self.due_us, self.order))
    }
}

impl<T: Eq> PartialOrd for Pending<T> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// One direction of a link with faults.
#[derive(Debug)]
pub struct FaultyLink<T> {
    pub faults: LinkFaults,
    rng: ChaCha8Rng,
    queue: BinaryHeap<Pending<T>>,
    order: u64,
    /// Packets dropped so far (loss only).
    pub dropped: u64,
}

impl<T: Clone + Eq> FaultyLink<T> {
    pub fn new(faults: LinkFaults, seed: u64) -> Self {
        FaultyLink {
            faults,
            rng: ChaCha8Rng::seed_from_u64(seed),
            queue: BinaryHeap::new(),
            order: 0,
            dropped: 0,
        }
    }

    fn push(&mut self, due_us: u64, item: T) {
        self.order += 1;
        self.queue.push(Pending {
            due_us,
            order: self.order,
            item,
        });
    }

    /// Offers a packet sent at `now_us`; it comes out of [`Self::pop_due`] later (or never).
    pub fn send(&mut self, now_us: u64, item: T) {
        let f = self.faults;
        if f.is_clean() {
            self.push(now_us, item);
            return;
        }
        // Always draw the same number of values per packet so one fault's
        // setting does not shift the random pattern of the others.
        let (r_loss, r_dup, r_reorder, r_jitter): (f64, f64, f64, f64) = (
            self.rng.random(),
            self.rng.random(),
            self.rng.random(),
            self.rng.random(),
        );
        if r_loss < f.loss {
            self.dropped += 1;
            return;
        }
        let mut delay_s = f.latency_s + f.jitter_s * r_jitter;
        if r_reorder < f.reorder {
            delay_s += REORDER_HOLD_S;
        }
        let due = now_us + (delay_s * 1e6) as u64;
        if r_dup < f.duplicate {
            self.push(due, item.clone());
        }
        self.push(due, item);
    }

    /// The next packet due by `now_us`, in arrival order.
    pub fn pop_due(&mut self, now_us: u64) -> Option<T> {
        if self.queue.peek().is_some_and(|p| p.due_us <= now_us) {
            self.queue.pop().map(|p| p.item)
        } else {
            None
        }
    }

    /// When the next held packet is due, if any.
    pub fn next_due_us(&self) -> Option<u64> {
        self.queue.peek().map(|p| p.due_us)
    }

    pub fn clear(&mut self) {
        self.queue.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(l: &mut FaultyLink<u32>, now: u64) -> Vec<u32> {
        std::iter::from_fn(|| l.pop_due(now)).collect()
    }

    #[test]
    fn clean_link_passes_everything_in_order() {
        let mut l = FaultyLink::new(LinkFaults::default(), 1);
        for k in 0..100 {
            l.send(k, k as u32);
        }
        assert_eq!(drain(&mut l, 100), (0..100).collect::<Vec<_>>());
    }

    #[test]
    fn loss_rate_matches_and_pattern_is_seeded() {
        let f = LinkFaults {
            loss: 0.3,
            ..Default::default()
        };
        let run = |seed| {
            let mut l = FaultyLink::new(f, seed);
            for k in 0..10_000 {
                l.send(0, k);
            }
            drain(&mut l, 0)
        };
        let a = run(5);
        assert_eq!(a, run(5));
        assert_ne!(a, run(6));
        let rate = 1.0 - a.len() as f64 / 10_000.0;
        assert!((rate - 0.3).abs() < 0.02, "loss {rate}");
    }

    #[test]
    fn latency_delays_and_reorder_overtakes() {
        let f = LinkFaults {
            latency_s: 0.1,
            reorder: 0.5,
            ..Default::default()
        };
        let mut l = FaultyLink::new(f, 3);
        for k in 0..50u32 {
            l.send(u64::from(k) * 1000, k);
        }
        assert!(drain(&mut l, 99_000).is_empty());
        let got = drain(&mut l, 10_000_000);
        assert_eq!(got.len(), 50);
        assert!(
            got.windows(2).any(|w| w[0] > w[1]),
            "some packets overtaken"
        );
    }

    #[test]
    fn duplicates_arrive_twice() {
        let f = LinkFaults {
            duplicate: 1.0,
            ..Default::default()
        };
        let mut l = FaultyLink::new(f, 3);
        l.send(0, 7);
        assert_eq!(drain(&mut l, 0), vec![7, 7]);
    }

    #[test]
    fn validation_names_the_field() {
        let f = LinkFaults {
            loss: 1.5,
            ..Default::default()
        };
        let e = f.validate("faults").unwrap_err();
        assert!(e.contains("faults.loss") && e.contains("1.5"), "{e}");
    }
}
