//! The UDP peers a `udpin:` endpoint broadcasts to (heartbeats, commands
//! to all): bounded, so that a flood of frames from new source addresses
//! costs bounded memory and CPU and is never amplified.
//!
//! Only peers that sent a CRC-valid frame are entered; at most
//! [`MAX_UDP_PEERS`] per endpoint; a broadcast goes to those heard within
//! [`RECENT`]. When the table is full a new address replaces the one heard
//! least recently that is not a vehicle's current route (a vehicle's own
//! address is never pushed out by a flood); when every entry is a route
//! the new address is not entered. Replies to one vehicle never use this
//! table: they go to its route.
//!
//! Pure (no I/O, no clock): depends on std only.

use std::net::SocketAddr;
use std::time::Duration;

/// The most UDP peers remembered per endpoint.
pub const MAX_UDP_PEERS: usize = 32;
/// A peer not heard for this long is not broadcast to.
pub const RECENT: Duration = Duration::from_secs(60);

/// One endpoint's peers: address and when it was last heard.
#[derive(Debug, Clone, Default)]
pub struct PeerTable {
    peers: Vec<(SocketAddr, Duration)>,
}

impl PeerTable {
    /// Records a valid frame from `addr` at `now`; `is_route` tells the
    /// addresses that are some vehicle's current route.
    pub fn heard(
        &mut self,
        addr: SocketAddr,
        now: Duration,
        is_route: impl Fn(&SocketAddr) -> bool,
    ) {
        if let Some(p) = self.peers.iter_mut().find(|p| p.0 == addr) {
            p.1 = now;
            return;
        }
        if self.peers.len() < MAX_UDP_PEERS {
            self.peers.push((addr, now));
            return;
        }
        let victim = self
            .peers
            .iter()
            .enumerate()
            .filter(|(_, p)| !is_route(&p.0))
            .min_by_key(|(_, p)| p.1)
            .map(|(i, _)| i);
        if let Some(i) = victim {
            self.peers[i] = (addr, now);
        }
    }

    /// The peers heard within [`RECENT`] of `now`.
    pub fn recent(&self, now: Duration) -> Vec<SocketAddr> {
        self.peers
            .iter()
            .filter(|p| now.saturating_sub(p.1) <= RECENT)
            .map(|p| p.0)
            .collect()
    }

    pub fn len(&self) -> usize {
        self.peers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.peers.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    /// 200,000 new addresses used to grow the list without bound (and every
    /// heartbeat went to each): the table stays at the cap, the vehicle's
    /// route survives the flood, and peers go quiet out of broadcasts.
    #[test]
    fn a_flood_is_bounded_and_never_evicts_a_route() {
        let mut t = PeerTable::default();
        let vehicle = addr(14550);
        t.heard(vehicle, Duration::ZERO, |_| false);
        for k in 0..200_000u32 {
            let a = SocketAddr::from(([10, (k >> 16) as u8, (k >> 8) as u8, k as u8], 9));
            t.heard(a, Duration::from_millis(u64::from(k)), |x| *x == vehicle);
        }
        assert_eq!(t.len(), MAX_UDP_PEERS);
        let now = Duration::from_secs(200);
        assert!(t.recent(now).contains(&vehicle) || now > RECENT);
        assert!(
            t.peers.iter().any(|p| p.0 == vehicle),
            "the route was evicted"
        );
        // Heard again: recent again; the flood's peers age out.
        t.heard(vehicle, now, |x| *x == vehicle);
        let later = now + RECENT + Duration::from_secs(1);
        assert!(t.recent(later).is_empty());
        t.heard(vehicle, later, |x| *x == vehicle);
        assert_eq!(t.recent(later), vec![vehicle]);
    }

    #[test]
    fn a_full_table_of_routes_takes_no_newcomer() {
        let mut t = PeerTable::default();
        for p in 0..MAX_UDP_PEERS as u16 {
            t.heard(addr(1000 + p), Duration::ZERO, |_| true);
        }
        t.heard(addr(9), Duration::from_secs(1), |_| true);
        assert_eq!(t.len(), MAX_UDP_PEERS);
        assert!(!t.recent(Duration::from_secs(1)).contains(&addr(9)));
    }
}
