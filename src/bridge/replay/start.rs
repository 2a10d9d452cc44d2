//! A fleet state from a recording as the planner's input.

use std::collections::HashMap;

use crate::hierarchy::discrete::Vehicle;
use crate::hierarchy::grid::{TERMINAL, z_enu};
use crate::planner::StartState;

use super::*;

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
