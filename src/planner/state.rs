//! The fleet state the pipeline plans from: each vehicle's position and
//! velocity at plan time 0, configured (at rest where the config puts it)
//! or measured (a live snapshot, a tlog).
//!
//! Depends on `config`, `geo` and `hierarchy::{discrete, start}`; pure.

use std::collections::HashMap;

use crate::config::{Config, Position};
use crate::geo::LocalFrame;
use crate::hierarchy::discrete::Vehicle;
use crate::hierarchy::start::Measured;

/// A vehicle's state at plan time 0, in cells and cells per step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    pub pos_cells: [f64; 2],
    pub vel_cells_per_step: [f64; 2],
}

/// Each vehicle's configured start position in cells (not just its cell):
/// positions given in metres or degrees keep their offset inside the cell.
pub fn start_positions(cfg: &Config) -> HashMap<u32, [f64; 2]> {
    let frame = LocalFrame::new(cfg.terminal.geo()).ok();
    let cell_m = cfg.grid.cell_m;
    cfg.vehicles
        .iter()
        .filter_map(|v| {
            let p = match v.position()? {
                Position::Cell(c) => c.centre(),
                Position::EnuM([e, n]) => [e / cell_m, n / cell_m],
                Position::Geo { lat_deg, lon_deg } => {
                    let [e, n] = frame.as_ref()?.horizontal_enu_m(lat_deg, lon_deg);
                    [e / cell_m, n / cell_m]
                }
            };
            Some((v.sysid, p))
        })
        .collect()
}

/// The configured start positions, at rest.
pub fn starts_at_rest(cfg: &Config) -> HashMap<u32, StartState> {
    start_positions(cfg)
        .into_iter()
        .map(|(sysid, pos_cells)| {
            (
                sysid,
                StartState {
                    pos_cells,
                    vel_cells_per_step: [0.0, 0.0],
                },
            )
        })
        .collect()
}

/// The measured fleet for [`super::plan`]: each vehicle's state from
/// `starts`, or at rest on its cell centre.
pub fn measured(fleet: &[Vehicle], starts: &HashMap<u32, StartState>) -> Vec<Measured> {
    fleet
        .iter()
        .map(|v| {
            starts
                .get(&v.sysid)
                .map_or(Measured::at_centre(*v), |s| Measured {
                    sysid: v.sysid,
                    pos_cells: s.pos_cells,
                    vel_cells_per_step: s.vel_cells_per_step,
                })
        })
        .collect()
}
