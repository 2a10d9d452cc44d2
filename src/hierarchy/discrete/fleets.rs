//! Seeded fleet generators for tests, scenarios and benchmarks
//! (deterministic: ChaCha8 from a u64 seed; no clock, no I/O).

use std::collections::HashSet;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Vehicle, check_assumption};
use crate::hierarchy::grid::Cell;

/// A uniformly random non-terminal cell within Manhattan radius `radius`.
fn random_cell(rng: &mut ChaCha8Rng, radius: u32) -> Cell {
    let r = radius as i32;
    loop {
        let c = Cell::new(rng.random_range(-r..=r), rng.random_range(-r..=r));
        let l = c.level();
        if l >= 1 && l <= radius {
            return c;
        }
    }
}

/// `count` vehicles (sysids 1..=count) in distinct random cells at levels
/// 1..=`radius`. `count` is capped at the number of such cells.
pub fn random_fleet(seed: u64, count: usize, radius: u32) -> Vec<Vehicle> {
    let cells_available = 2 * radius as usize * (radius as usize + 1);
    let count = count.min(cells_available);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut used = HashSet::with_capacity(count);
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let c = random_cell(&mut rng, radius);
        if used.insert(c) {
            out.push(Vehicle {
                sysid: out.len() as u32 + 1,
                cell: c,
            });
        }
    }
    out
}

/// `count` vehicles in distinct random cells at levels 1..=`max_level` such
/// that every level satisfies Assumption 3.1 (so at most four per level).
/// `count` is capped at 2·`max_level` so the rejection sampling stays fast.
pub fn assumption_fleet(seed: u64, count: usize, max_level: u32) -> Vec<Vehicle> {
    let count = count.min(2 * max_level as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut by_level: Vec<Vec<Vehicle>> = vec![Vec::new(); max_level as usize + 1];
    let mut n = 0;
    while n < count {
        let level = rng.random_range(1..=max_level);
        let x = rng.random_range(-(level as i32)..=level as i32);
        let rest = level as i32 - x.abs();
        let y = if rng.random_bool(0.5) { rest } else { -rest };
        let c = Cell::new(x, y);
        let group = &mut by_level[level as usize];
        if group.len() >= 4 || group.iter().any(|v| v.cell == c) {
            continue;
        }
        group.push(Vehicle {
            sysid: n as u32 + 1,
            cell: c,
        });
        if check_assumption(group).is_empty() {
            n += 1;
        } else {
            group.pop();
        }
    }
    let mut out: Vec<Vehicle> = by_level.into_iter().flatten().collect();
    out.sort_by_key(|v| v.sysid);
    out
}

/// One vehicle's staircase geodesic of `n` cells (n ≥ 2) from the third
/// quadrant to the terminal, about one step in eight a hold (seeded): the
/// Level 1 benches' and tests' one-vehicle path.
pub fn staircase(n: usize, seed: u64) -> Vec<Cell> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let moves = n - 1;
    let holds = moves / 8;
    let d = moves - holds;
    let dx = d / 2;
    let mut c = Cell::new(-(dx as i32), -((d - dx) as i32));
    let mut cells = vec![c];
    let mut hold_left = holds;
    for step in 0..moves {
        let left = moves - step;
        if hold_left > 0 && rng.random_range(0..left) < hold_left && step > 0 {
            hold_left -= 1;
        } else if c.x != 0 && (c.y == 0 || rng.random_range(0..2) == 0) {
            c.x += 1;
        } else {
            c.y += 1;
        }
        cells.push(c);
    }
    // Any holds not placed keep the path short of the terminal: finish it.
    while c != Cell::new(0, 0) {
        if c.x != 0 {
            c.x += 1;
        } else {
            c.y += 1;
        }
        cells.push(c);
    }
    cells
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generators_are_deterministic_and_valid() {
        let a = random_fleet(7, 300, 20);
        assert_eq!(a, random_fleet(7, 300, 20));
        assert_ne!(a, random_fleet(8, 300, 20));
        assert_eq!(a.len(), 300);
        assert!(super::super::validate_fleet(&a).is_ok());
        assert!(a.iter().all(|v| (1..=20).contains(&v.cell.level())));
        let b = assumption_fleet(3, 500, 400);
        assert_eq!(b.len(), 500);
        assert!(super::super::validate_fleet(&b).is_ok());
        assert!(check_assumption(&b).is_empty());
    }
}
