//! MAVLink frames on the wire: finding a frame's boundary in a byte buffer,
//! checking its CRC and decoding it, and encoding our own outgoing frames
//! (optionally signed).
//!
//! Framing, CRCs, signatures and payload codecs all come from the `mavlink`
//! crate; this file only reads the length byte and flags to know how many
//! bytes a candidate frame spans, so that datagrams, TCP streams and tlogs can
//! share one splitter. Depends on `mavlink` and [`super::signing`] only.

use mavlink::{
    MAV_STX, MAV_STX_V2, MAVLinkMessageRaw, MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader,
    MavlinkVersion, Message, consts, error::ParserError,
};

use super::signing::Signer;

/// The dialect mavdock speaks (ardupilotmega includes common).
pub type Msg = mavlink::dialects::ardupilotmega::MavMessage;

/// What [`check_frame`] found at the start of a byte slice.
pub enum FrameCheck {
    /// A complete frame with a valid CRC, `len` bytes long.
    Valid {
        len: usize,
        raw: Box<MAVLinkMessageRaw>,
    },
    /// The bytes so far could start a frame; more are needed.
    Incomplete,
    /// Not a frame here (no marker, unsupported flags, unknown message id or
    /// bad CRC): resynchronise from the next byte.
    Invalid,
}

/// How many bytes the frame starting at `bytes[0]` spans, judged from its
/// marker, length byte and incompatibility flags only (no CRC check).
/// `None` if the prefix is too short to tell; `Some(Err(()))` if this is no
/// frame start.
#[inline]
pub fn frame_len(bytes: &[u8]) -> Option<Result<usize, ()>> {
    let marker = *bytes.first()?;
    match marker {
        MAV_STX => {
            let payload = *bytes.get(consts::PAYLOAD_LEN_OFFSET)? as usize;
            Some(Ok(consts::STX_SIZE
                + consts::v1::HEADER_SIZE
                + payload
                + consts::CHECKSUM_SIZE))
        }
        MAV_STX_V2 => {
            let payload = *bytes.get(consts::PAYLOAD_LEN_OFFSET)? as usize;
            let flags = *bytes.get(consts::v2::INCOMPAT_FLAGS_OFFSET)?;
            if flags & !consts::v2::SUPPORTED_IFLAGS != 0 {
                return Some(Err(()));
            }
            let header = if flags & consts::v2::IFLAG_SYSID32 != 0 {
                consts::v2::MAX_HEADER_SIZE
            } else {
                consts::v2::MIN_HEADER_SIZE
            };
            let signature = if flags & consts::v2::IFLAG_SIGNED != 0 {
                consts::v2::SIGNATURE_SIZE
            } else {
                0
            };
            Some(Ok(consts::STX_SIZE
                + header
                + payload
                + consts::CHECKSUM_SIZE
                + signature))
        }
        _ => Some(Err(())),
    }
}

/// Checks whether a CRC-valid frame of the mavdock dialect starts at
/// `bytes[0]`, without allocating (the raw frame is returned boxed only when
/// valid; use [`check_frame_into`] to avoid even that).
pub fn check_frame(bytes: &[u8]) -> FrameCheck {
    let mut raw = RawSlot::default();
    match check_frame_into(bytes, &mut raw) {
        SlotCheck::Valid(len) => FrameCheck::Valid {
            len,
            raw: Box::new(raw.take()),
        },
        SlotCheck::Incomplete => FrameCheck::Incomplete,
        SlotCheck::Invalid => FrameCheck::Invalid,
    }
}

/// Reusable storage for one raw frame of either version, so hot loops (the
/// tlog reader) validate frames without allocating.
#[derive(Default)]
pub struct RawSlot {
    v1: MAVLinkV1MessageRaw,
    v2: MAVLinkV2MessageRaw,
    version: Option<MavlinkVersion>,
}

impl RawSlot {
    /// The frame last validated into this slot.
    pub fn version(&self) -> Option<MavlinkVersion> {
        self.version
    }

    /// The bytes of the last validated frame.
    pub fn bytes(&self) -> &[u8] {
        match self.version {
            Some(MavlinkVersion::V1) => self.v1.raw_bytes(),
            Some(MavlinkVersion::V2) => self.v2.raw_bytes(),
            None => &[],
        }
    }

    /// The MAVLink 2 frame last validated, if it was one (for signatures).
    pub fn v2(&self) -> Option<&MAVLinkV2MessageRaw> {
        (self.version == Some(MavlinkVersion::V2)).then_some(&self.v2)
    }

    fn take(&self) -> MAVLinkMessageRaw {
        match self.version {
            Some(MavlinkVersion::V1) => MAVLinkMessageRaw::V1(self.v1),
            _ => MAVLinkMessageRaw::V2(self.v2),
        }
    }

    /// Header (sender ids, sequence) of the validated frame.
    pub fn header(&self) -> MavHeader {
        match self.version {
            Some(MavlinkVersion::V1) => MavHeader {
                system_id: u32::from(self.v1.system_id()),
                component_id: self.v1.component_id(),
                sequence: self.v1.sequence(),
            },
            _ => MavHeader {
                system_id: self.v2.system_id(),
                component_id: self.v2.component_id(),
                sequence: self.v2.sequence(),
            },
        }
    }

    /// Message id of the validated frame.
    pub fn message_id(&self) -> u32 {
        match self.version {
            Some(MavlinkVersion::V1) => u32::from(self.v1.message_id()),
            _ => self.v2.message_id(),
        }
    }

    /// Decodes the validated frame's payload with the mavdock dialect.
    pub fn decode(&self) -> Result<Msg, ParserError> {
        match self.version {
            Some(MavlinkVersion::V1) => Msg::parse(
                MavlinkVersion::V1,
                u32::from(self.v1.message_id()),
                self.v1.payload(),
            ),
            Some(MavlinkVersion::V2) => {
                Msg::parse(MavlinkVersion::V2, self.v2.message_id(), self.v2.payload())
            }
            None => Err(ParserError::UnknownMessage { id: u32::MAX }),
        }
    }
}

/// Result of [`check_frame_into`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotCheck {
    Valid(usize),
    Incomplete,
    Invalid,
}

/// Like [`check_frame`], writing the frame into a reusable [`RawSlot`].
#[inline]
pub fn check_frame_into(bytes: &[u8], slot: &mut RawSlot) -> SlotCheck {
    let len = match frame_len(bytes) {
        None => return SlotCheck::Incomplete,
        Some(Err(())) => return SlotCheck::Invalid,
        Some(Ok(len)) => len,
    };
    if bytes.len() < len {
        return SlotCheck::Incomplete;
    }
    let valid = if bytes[0] == MAV_STX {
        slot.v1.as_mut_slice()[..len].copy_from_slice(&bytes[..len]);
        slot.version = Some(MavlinkVersion::V1);
        // Unknown ids make the crate's extra CRC 0, which fails the check
        // except by chance; the decode step catches that chance.
        slot.v1.has_valid_crc::<Msg>()
    } else {
        slot.v2.as_mut_slice()[..len].copy_from_slice(&bytes[..len]);
        slot.version = Some(MavlinkVersion::V2);
        slot.v2.has_valid_crc::<Msg>()
    };
    if valid {
        SlotCheck::Valid(len)
    } else {
        slot.version = None;
        SlotCheck::Invalid
    }
}

/// A decoded inbound frame.
#[derive(Debug, Clone)]
pub struct Decoded {
    pub header: MavHeader,
    pub version: MavlinkVersion,
    pub msg: Msg,
}

/// Splits a byte stream or datagram into frames: feed bytes, pull decoded
/// frames; garbage between frames is skipped and counted.
pub struct FrameSplitter {
    buf: Vec<u8>,
    start: usize,
    slot: RawSlot,
    /// Bytes skipped while resynchronising.
    pub skipped_bytes: u64,
}

/// One frame pulled from a [`FrameSplitter`].
pub enum Pulled<'a> {
    /// A CRC-valid frame; the slot holds it.
    Frame(&'a RawSlot),
    /// Nothing complete buffered.
    Empty,
}

impl Default for FrameSplitter {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameSplitter {
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4096),
            start: 0,
            slot: RawSlot::default(),
            skipped_bytes: 0,
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start == self.buf.len() {
            self.buf.clear();
            self.start = 0;
        } else if self.start > 4096 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Drops whatever incomplete bytes remain (end of a datagram: a frame
    /// never spans two datagrams).
    pub fn discard_partial(&mut self) {
        self.skipped_bytes += (self.buf.len() - self.start) as u64;
        self.buf.clear();
        self.start = 0;
    }

    /// The next complete, CRC-valid frame, if any.
    pub fn pull(&mut self) -> Pulled<'_> {
        loop {
            let rest = &self.buf[self.start..];
            if rest.is_empty() {
                return Pulled::Empty;
            }
            match check_frame_into(rest, &mut self.slot) {
                SlotCheck::Valid(len) => {
                    self.start += len;
                    return Pulled::Frame(&self.slot);
                }
                SlotCheck::Incomplete => return Pulled::Empty,
                SlotCheck::Invalid => {
                    self.start += 1;
                    self.skipped_bytes += 1;
                }
            }
        }
    }
}

/// Encodes our own outgoing frames: MAVLink 2, our system/component id, a
/// running sequence number, signed when a key is configured.
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signer: Option<Signer>,
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8, signer: Option<Signer>) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            signer,
        }
    }

    /// Serialises `msg` into a complete frame.
    pub fn encode(&mut self, msg: &Msg) -> MAVLinkV2MessageRaw {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signer {
            Some(signer) => {
                raw.serialize_message_for_signing(header, msg);
                signer.sign(&mut raw);
            }
            None => raw.serialize_message(header, msg),
        }
        raw
    }
}

/// Encodes one frame with an explicit header (tests and tools that
/// impersonate a vehicle).
pub fn encode_with_header(header: MavHeader, version: MavlinkVersion, msg: &Msg) -> Vec<u8> {
    match version {
        MavlinkVersion::V1 => {
            let mut raw = MAVLinkV1MessageRaw::new();
            raw.serialize_message(header, msg);
            raw.raw_bytes().to_vec()
        }
        MavlinkVersion::V2 => {
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.serialize_message(header, msg);
            raw.raw_bytes().to_vec()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    pub(crate) fn heartbeat() -> Msg {
        Msg::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn hdr(sys: u32) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: 1,
            sequence: 7,
        }
    }

    #[test]
    fn v1_and_v2_frames_round_trip() {
        for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
            let bytes = encode_with_header(hdr(3), version, &heartbeat());
            let mut slot = RawSlot::default();
            assert_eq!(
                check_frame_into(&bytes, &mut slot),
                SlotCheck::Valid(bytes.len())
            );
            assert_eq!(slot.header(), hdr(3));
            assert_eq!(slot.decode().unwrap(), heartbeat());
            assert_eq!(slot.bytes(), &bytes[..]);
        }
    }

    #[test]
    fn truncated_frame_is_incomplete_and_corrupt_is_invalid() {
        let bytes = encode_with_header(hdr(3), MavlinkVersion::V2, &heartbeat());
        let mut slot = RawSlot::default();
        for cut in 0..bytes.len() {
            assert_eq!(
                check_frame_into(&bytes[..cut], &mut slot),
                SlotCheck::Incomplete,
                "cut at {cut}"
            );
        }
        let mut bad = bytes.clone();
        bad[12] ^= 0x55;
        assert_eq!(check_frame_into(&bad, &mut slot), SlotCheck::Invalid);
        assert_eq!(
            check_frame_into(&[0x00, 1, 2], &mut slot),
            SlotCheck::Invalid
        );
    }

    #[test]
    fn splitter_skips_garbage_between_frames() {
        let a = encode_with_header(hdr(1), MavlinkVersion::V2, &heartbeat());
        let b = encode_with_header(hdr(2), MavlinkVersion::V1, &heartbeat());
        let mut stream = vec![0x11, 0xFD, 0x22];
        stream.extend_from_slice(&a);
        stream.extend_from_slice(&[0x33; 5]);
        stream.extend_from_slice(&b);
        let mut sp = FrameSplitter::new();
        let mut got = Vec::new();
        // Byte by byte, as a slow TCP stream would deliver it.
        for byte in &stream {
            sp.push(std::slice::from_ref(byte));
            while let Pulled::Frame(slot) = sp.pull() {
                got.push(slot.header().system_id);
            }
        }
        assert_eq!(got, vec![1, 2]);
        assert_eq!(sp.skipped_bytes, 8);
    }

    #[test]
    fn encoder_counts_sequence_numbers() {
        let mut enc = Encoder::new(255, 190, None);
        let f0 = enc.encode(&heartbeat());
        let f1 = enc.encode(&heartbeat());
        assert_eq!(f0.sequence(), 0);
        assert_eq!(f1.sequence(), 1);
        assert_eq!(f1.system_id(), 255);
        assert_eq!(f1.component_id(), 190);
        assert!(f1.has_valid_crc::<Msg>());
    }
}
