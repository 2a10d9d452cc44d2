//! Test support for the mission transfer machines ([`super::upload`],
//! [`super::download`]): a scripted vehicle on fake time, after MAVSDK's
//! mavlink_mission_transfer_client tests. Test builds only; depends on the
//! machines and `mavlink`.

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMissionType;

use super::download::Download;
use super::frame::Msg;
use super::transfer::Ids;
use super::upload::Upload;

/// The ground station (us).
pub const GCS: Ids = Ids::new(255, 190);
/// The scripted vehicle.
pub const VEH: Ids = Ids::new(1, 1);
pub const MT: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;

pub fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

pub fn header(ids: Ids) -> MavHeader {
    MavHeader {
        system_id: u32::from(ids.system_id),
        component_id: ids.component_id,
        sequence: 0,
    }
}

/// One step of a script: what the vehicle does at a time (ms).
#[derive(Clone)]
pub enum Step {
    /// Vehicle message from VEH.
    Rx(u64, Msg),
    /// Message from another sender.
    RxFrom(u64, Ids, Msg),
    Tick(u64),
    Cancel,
}

/// A sent message as a short name: COUNTn, ITEMn, LIST, REQn, ACKn (the
/// MAV_MISSION_RESULT number), else its Debug form.
pub fn short_name(m: &Msg) -> String {
    match m {
        Msg::MISSION_COUNT(c) => format!("COUNT{}", c.count),
        Msg::MISSION_ITEM_INT(i) => format!("ITEM{}", i.seq),
        Msg::MISSION_REQUEST_LIST(_) => "LIST".to_string(),
        Msg::MISSION_REQUEST_INT(r) => format!("REQ{}", r.seq),
        Msg::MISSION_ACK(a) => format!("ACK{}", a.mavtype as u32),
        other => format!("{other:?}"),
    }
}

/// The interface the transfer machines share.
pub trait Transfer {
    fn start(&mut self, now: Duration) -> Vec<Msg>;
    fn on_message(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> Vec<Msg>;
    fn on_tick(&mut self, now: Duration) -> Vec<Msg>;
    fn cancel(&mut self) -> Vec<Msg>;
}

macro_rules! impl_transfer {
    ($t:ty) => {
        impl Transfer for $t {
            fn start(&mut self, now: Duration) -> Vec<Msg> {
                <$t>::start(self, now)
            }
            fn on_message(&mut self, h: &MavHeader, m: &Msg, now: Duration) -> Vec<Msg> {
                <$t>::on_message(self, h, m, now)
            }
            fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
                <$t>::on_tick(self, now)
            }
            fn cancel(&mut self) -> Vec<Msg> {
                <$t>::cancel(self)
            }
        }
    };
}
impl_transfer!(Upload);
impl_transfer!(Download);

/// Starts `machine` at time 0 and plays `script` against it; returns
/// everything it sent, as short names.
pub fn play(machine: &mut impl Transfer, script: &[Step]) -> Vec<String> {
    let mut sent: Vec<String> = machine.start(ms(0)).iter().map(short_name).collect();
    for step in script {
        let out = match step {
            Step::Rx(t, m) => machine.on_message(&header(VEH), m, ms(*t)),
            Step::RxFrom(t, ids, m) => machine.on_message(&header(*ids), m, ms(*t)),
            Step::Tick(t) => machine.on_tick(ms(*t)),
            Step::Cancel => machine.cancel(),
        };
        sent.extend(out.iter().map(short_name));
    }
    sent
}
