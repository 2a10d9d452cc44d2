//! mavdock-sitl: a multi-vehicle, ArduPilot-like MAVLink simulator over UDP.
//!
//! Independent of the `mavdock` crate on purpose: a protocol mistake must not be
//! mirrored on both sides of the link.
//!
//! Layout: `geo` (WGS84 <-> ENU), `dynamics` (point-mass multirotor, wind, GPS
//! error), `mission` (mission-protocol server), `vehicle` (the autopilot),
//! `faults` (link faults) are pure state machines; `fleet` is the only module
//! with tokio and sockets; `config` reads TOML; `truth` writes truth files.
//!
//! ```no_run
//! # async fn demo() -> Result<(), mavdock_sitl::FleetError> {
//! let fleet = mavdock_sitl::Fleet::start(mavdock_sitl::FleetConfig::grid(3, 10.0)).await?;
//! for v in fleet.vehicles() {
//!     println!("sysid {} udp {}", v.sysid, v.addr);
//! }
//! fleet.shutdown().await
//! # }
//! ```

pub mod boot;
pub mod config;
pub mod dynamics;
pub mod faults;
pub mod fleet;
pub mod geo;
pub mod mission;
pub mod params;
pub mod psc;
pub mod scurve;
pub mod streams;
pub mod truth;
pub mod vehicle;

pub use config::{ConfigError, FleetConfig, VehicleConfig};
pub use dynamics::{GpsNoise, Limits, Wind};
pub use faults::LinkFaults;
pub use fleet::{Fleet, FleetError, VehicleInfo};
pub use geo::{Geo, LocalFrame};
pub use mission::MissionItem;
pub use vehicle::{Mode, VehicleTruth};
