//! The MAVLink layer: endpoints and routing, fleet state, mission transfer
//! and command state machines, signing, tlog reader and writer.
//!
//! It knows nothing of planning (never imports `crate::hierarchy`). Protocol
//! logic lives in I/O-free state machines ([`upload`], [`download`],
//! [`command`], [`streams`]) that take a message or a tick with the current time and
//! return messages to send; [`hub`] is the thin async part that owns the
//! sockets and drives them. Frames are framed, checked and signed by the
//! `mavlink` crate ([`frame`], [`signing`]).

pub mod command;
pub mod download;
pub mod endpoint;
pub mod fleet;
pub mod forward;
pub mod frame;
pub mod hub;
pub mod keeper;
pub mod param;
pub mod peers;
pub mod readiness;
pub mod setpoint;
pub mod settings;
pub mod signing;
pub mod streams;
#[cfg(test)]
pub(crate) mod test_support;
pub mod tlog;
pub mod transfer;
pub mod upload;

pub use frame::Msg;
pub use hub::{FleetUpload, Hub, HubError, Inbound, RawFrame, UploadOptions};
pub use keeper::Streams;
pub use settings::LinkSettings;
pub use transfer::{Ids, MissionError, Progress, TransferStats};
