//! mavdock-sitl: a multi-vehicle, ArduPilot-like MAVLink simulator over UDP.
//!
//! Independent of the `mavdock` crate on purpose: a protocol mistake must not be
//! mirrored on both sides of the link.
//!
//! By default it behaves like ArduCopter 4.8 where a ground station can tell
//! (streams only when asked, ArduCopter's boot and refusals, its position
//! controller, S-curve waypoint legs, parameters), calibrated against
//! recordings of the real one (`tests/calibration.rs`); `sitl/README.md`
//! lists what is modelled and what is not, and the switches
//! (`FleetConfig::simplified`) that bring back the earlier, simpler model.
//!
//! Layout: `geo` (WGS84 <-> ENU), `dynamics` (point-mass multirotor and
//! airframe, wind, GPS error), `boot` (milestones, health), `streams`
//! (stream schedule), `params` (parameter table), `psc` (position
//! controller), `scurve` (waypoint legs), `mission` (mission-protocol
//! server), `vehicle` (the autopilot), `faults` (link faults) are pure state
//! machines; `fleet` is the only module with tokio and sockets; `config`
//! reads TOML; `truth` writes truth files.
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
pub mod ftp;
pub mod geo;
pub mod mission;
pub mod params;
pub mod psc;
pub mod scurve;
pub mod streams;
pub mod truth;
pub mod udp_batch;
pub mod vehicle;

pub use config::{ConfigError, FleetConfig, VehicleConfig};
pub use dynamics::{GpsNoise, Limits, Wind};
pub use faults::LinkFaults;
pub use fleet::{Fleet, FleetError, VehicleInfo};
pub use geo::{Geo, LocalFrame};
pub use mission::MissionItem;
pub use vehicle::{Mode, VehicleTruth};
