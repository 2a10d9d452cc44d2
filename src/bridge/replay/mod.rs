//! `replay`: a recorded flight (tlog) as data, and the tlog played back.
//!
//! - [`Recording`]: per vehicle its GLOBAL_POSITION_INT samples (never a
//!   lat = lon = 0 pre-fix sample), each on the vehicle's own clock
//!   (time_boot_ms) and on the log's common clock.
//! - [`Recording::state_at`]: the fleet state (position, velocity) at any
//!   moment, to plan from as if live.
//! - [`audit`]: Def. 2.2 on the recorded positions, against a run report's
//!   plan or from the grid alone ([`crate::hierarchy::flight`] does the
//!   checking).
//! - [`play`]: the recorded frames re-sent byte for byte with their original
//!   timing (scaled), like MAVProxy's mavplayback.
//!
//! Time bases. The tlog's receive timestamps are one clock for every vehicle
//! (the ground station's), but they carry the network's jitter; time_boot_ms
//! is smooth but each vehicle's own (real vehicles boot at different moments
//! and their clocks drift; a SITL at a speed-up runs faster than the log's
//! clock). So each vehicle's clock is mapped onto the log's by a
//! least-squares line `log_s = offset_s + rate · boot_s` fitted over all its
//! samples ([`ClockFit`]): positions of two vehicles are compared at the
//! same moment of the common clock, while the approach to the plan is
//! judged on each vehicle's own clock, where its plan time 0 (the run
//! report's per-vehicle start) lives. Between samples positions are linear,
//! as P0 interpolates them.
//!
//! Which systems are vehicles is [`crate::link::fleet::Fleet`]'s rule, as
//! live: an autopilot HEARTBEAT of a vehicle MAV_TYPE (not a GCS, tracker,
//! gimbal, camera, ...), from a system id that is not the bridge's own.
//!
//! One idea per file: `recording` (the tlog read into per-vehicle series,
//! clock fits, states at a moment), `audit` (Def. 2.2 on the recording),
//! `play` (re-sending the frames), `start` (a fleet state as the planner's
//! input); the errors here.
//!
//! Depends on config, geo, hierarchy, planner, link (tlog, fleet, endpoint)
//! and tokio for [`play`] only.

mod audit;
mod play;
mod recording;
mod start;
#[cfg(test)]
mod tests;

pub use audit::*;
pub use play::*;
pub use recording::*;
pub use start::*;

use std::path::PathBuf;

use crate::exit::{self, Coded};
use crate::link::tlog::TlogError;

/// What replay cannot do with a log.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: {source}")]
    Tlog {
        path: PathBuf,
        #[source]
        source: TlogError,
    },
    #[error("{path}: no valid MAVLink record in {bytes} bytes (corrupt or not a tlog)")]
    NoRecords { path: PathBuf, bytes: u64 },
    #[error("{path}: no vehicle with a GPS position in the log (systems heard: {heard:?})")]
    NoVehicles { path: PathBuf, heard: Vec<u8> },
    #[error("--at {} s is outside the log (0 to {end_s:.3} s)", crate::num::show(*at_s))]
    AtOutside { at_s: f64, end_s: f64 },
    #[error("at t = {at_s:.3} s no vehicle has a position yet (first at {first_s:.3} s)")]
    NothingAt { at_s: f64, first_s: f64 },
    #[error("vehicle {sysid}: {what}")]
    Vehicle { sysid: u8, what: String },
    #[error("{path}: the log cannot be planned from: {}", faults.join("; "))]
    Unusable { path: PathBuf, faults: Vec<String> },
    #[error("--rate must be in [0.001, 1e6], got {}", crate::num::show(*.0))]
    Rate(f64),
    #[error(transparent)]
    Endpoint(#[from] crate::link::endpoint::EndpointError),
}

impl Coded for ReplayError {
    fn exit_code(&self) -> u8 {
        match self {
            ReplayError::Endpoint(e) => e.exit_code(),
            // An unreadable or empty log is bad input, like a corrupt file.
            _ => exit::BAD_INPUT,
        }
    }
}
