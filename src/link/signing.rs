//! MAVLink 2 message signing: the secret key, signing of our outgoing frames
//! and verification of incoming ones, with counters of what was dropped.
//!
//! The SHA-256 signature and the replay (timestamp) rules are the `mavlink`
//! crate's `SigningData`; this file parses the key and keeps the policy: when
//! a key is set, every outgoing frame is signed and every unsigned (including
//! MAVLink 1) or wrongly signed incoming frame is dropped. Depends on
//! `mavlink` only.

use std::sync::atomic::{AtomicU64, Ordering};

use mavlink::{MAVLinkV2MessageRaw, SigningConfig, SigningData, consts};

use crate::exit::{self, Coded};

/// A bad signing key in the configuration.
#[derive(Debug, thiserror::Error)]
pub enum SigningError {
    #[error(
        "link.signing_key must be 64 hexadecimal digits (a 32-byte secret), got {len} characters"
    )]
    KeyLength { len: usize },
    #[error("link.signing_key has a non-hexadecimal character at position {pos}")]
    KeyDigit { pos: usize },
}

impl Coded for SigningError {
    fn exit_code(&self) -> u8 {
        exit::BAD_INPUT
    }
}

/// Parses a 32-byte secret key written as 64 hex digits (as MAVProxy's
/// `signing key` and QGroundControl store it).
pub fn parse_key(hex: &str) -> Result<[u8; 32], SigningError> {
    let hex = hex.trim();
    if hex.len() != 64 {
        return Err(SigningError::KeyLength { len: hex.len() });
    }
    let mut key = [0u8; 32];
    for (i, chunk) in hex.as_bytes().chunks(2).enumerate() {
        let digit = |pos: usize, c: u8| {
            (c as char)
                .to_digit(16)
                .ok_or(SigningError::KeyDigit { pos })
        };
        key[i] = (digit(2 * i, chunk[0])? * 16 + digit(2 * i + 1, chunk[1])?) as u8;
    }
    Ok(key)
}

/// Signs outgoing frames with one link id.
pub struct Signer {
    data: SigningData,
}

impl Signer {
    pub fn new(key: [u8; 32], link_id: u8) -> Self {
        Self {
            data: SigningData::from_config(SigningConfig::new(key, link_id, true, false)),
        }
    }

    /// Fills in the signature of a frame serialised "for signing".
    pub fn sign(&self, raw: &mut MAVLinkV2MessageRaw) {
        self.data.sign_message(raw);
    }
}

/// Why an incoming frame was dropped by the [`Verifier`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// MAVLink 1 or MAVLink 2 without a signature.
    Unsigned,
    /// A signature that does not verify (wrong key, replayed timestamp).
    BadSignature,
}

/// Checks incoming frames against the key and counts the rejects.
pub struct Verifier {
    data: SigningData,
    unsigned: AtomicU64,
    bad: AtomicU64,
}

impl Verifier {
    pub fn new(key: [u8; 32]) -> Self {
        Self {
            data: SigningData::from_config(SigningConfig::new(key, 0, false, false)),
            unsigned: AtomicU64::new(0),
            bad: AtomicU64::new(0),
        }
    }

    /// Accepts a frame or says why not. `v2` is `None` for MAVLink 1.
    pub fn check(&self, v2: Option<&MAVLinkV2MessageRaw>) -> Result<(), Rejection> {
        let Some(raw) = v2 else {
            self.unsigned.fetch_add(1, Ordering::Relaxed);
            return Err(Rejection::Unsigned);
        };
        if raw.incompatibility_flags() & consts::v2::IFLAG_SIGNED == 0 {
            self.unsigned.fetch_add(1, Ordering::Relaxed);
            return Err(Rejection::Unsigned);
        }
        if self.data.verify_signature(raw) {
            Ok(())
        } else {
            self.bad.fetch_add(1, Ordering::Relaxed);
            Err(Rejection::BadSignature)
        }
    }

    /// Frames dropped so far: (unsigned, wrongly signed).
    pub fn dropped(&self) -> (u64, u64) {
        (
            self.unsigned.load(Ordering::Relaxed),
            self.bad.load(Ordering::Relaxed),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::frame::{Encoder, RawSlot, SlotCheck, check_frame_into};
    use mavlink::dialects::ardupilotmega::*;

    const KEY_HEX: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";

    fn ping() -> crate::link::Msg {
        crate::link::Msg::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: 1,
            time_boot_ms: 2,
        })
    }

    fn verify(verifier: &Verifier, bytes: &[u8]) -> Result<(), Rejection> {
        let mut slot = RawSlot::default();
        assert!(matches!(
            check_frame_into(bytes, &mut slot),
            SlotCheck::Valid(_)
        ));
        verifier.check(slot.v2())
    }

    #[test]
    fn key_parsing_names_the_problem() {
        let key = parse_key(KEY_HEX).unwrap();
        assert_eq!(key[0], 0);
        assert_eq!(key[31], 0x1f);
        assert!(matches!(
            parse_key("abc"),
            Err(SigningError::KeyLength { len: 3 })
        ));
        let mut bad = KEY_HEX.to_string();
        bad.replace_range(10..11, "g");
        assert!(matches!(
            parse_key(&bad),
            Err(SigningError::KeyDigit { pos: 10 })
        ));
    }

    #[test]
    fn signed_frames_verify_and_others_are_dropped_and_counted() {
        let key = parse_key(KEY_HEX).unwrap();
        let verifier = Verifier::new(key);

        let mut signed = Encoder::new(1, 1, Some(Signer::new(key, 0)));
        for _ in 0..3 {
            let raw = signed.encode(&ping());
            assert_eq!(verify(&verifier, raw.raw_bytes()), Ok(()));
        }

        let mut unsigned = Encoder::new(1, 1, None);
        let raw = unsigned.encode(&ping());
        assert_eq!(verify(&verifier, raw.raw_bytes()), Err(Rejection::Unsigned));

        let mut wrong = Encoder::new(2, 1, Some(Signer::new([7u8; 32], 0)));
        let raw = wrong.encode(&ping());
        assert_eq!(
            verify(&verifier, raw.raw_bytes()),
            Err(Rejection::BadSignature)
        );

        // A replayed frame (same timestamp) is refused too.
        let raw = signed.encode(&ping());
        assert_eq!(verify(&verifier, raw.raw_bytes()), Ok(()));
        assert_eq!(
            verify(&verifier, raw.raw_bytes()),
            Err(Rejection::BadSignature)
        );
        assert_eq!(verifier.dropped(), (1, 2));
    }
}
