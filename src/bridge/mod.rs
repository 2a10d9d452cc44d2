//! The bridge: orchestration of the whole flight, and where the flight's
//! tasks are spawned (the link layer's own I/O tasks live in
//! [`crate::link::hub`]).
//!
//! - [`mission`]: Level 0's map spline samples → MAVLink mission (pure).
//! - [`run`]: wait for the fleet, snapshot, plan (Level 2 → Level 1 → P2/P1),
//!   upload concurrently, take off, start every mission together.
//! - [`setpoints`]: Level 0 in setpoint mode: the spline streamed to each
//!   vehicle's position controller on the bridge's clock.
//! - [`sync`]: the shared start T, a whole UTC second, on every vehicle's
//!   clock (pure).
//! - [`monitor`]: follow the flight on the vehicles' own clocks, tracking
//!   error and P0 live, speed corrections, holds; the final P0 verdict.
//! - [`report`]: the final table and the `--report` JSON.
//! - [`live`]: the live state of a run for the operator's view (plan,
//!   positions, statuses, errors, separation, clock).
//! - [`demo`]: the SITL in-process and `run` against it over loopback.
//! - [`replay`]: a tlog as per-vehicle tracks: state at a moment, the Def. 2.2
//!   audit, playback to a ground station.
//!
//! Depends on every other module of the crate (config, hierarchy, link,
//! mission, report, plot) and on `mavdock_sitl` for the demo only.

pub mod demo;
pub mod live;
pub mod mission;
pub mod monitor;
pub mod replay;
pub mod report;
pub mod run;
pub mod setpoints;
pub mod sync;

pub use run::{BridgeError, RunOptions, RunOutcome, run};
