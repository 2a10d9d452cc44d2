//! MAVLink FTP, as much of it as a ground station's parameter download
//! uses: the read-only virtual file `@PARAM/param.pck` (ArduPilot's packed
//! parameter list, as MAVProxy's `param fetch` reads it) opened
//! (OpenFileRO), read (ReadFile, BurstReadFile) and closed
//! (TerminateSession, ResetSessions). Any other file or operation gets a
//! NAK (FileNotFound, UnknownCommand, …), so a peer falls back to
//! PARAM_REQUEST_LIST at once instead of retrying.
//!
//! Pure: a request payload in, reply payloads out (the vehicle wraps them in
//! FILE_TRANSFER_PROTOCOL messages).

use mavlink::dialects::ardupilotmega::MavParamType;

use crate::params::Params;

/// FILE_TRANSFER_PROTOCOL's payload length.
pub const PAYLOAD_LEN: usize = 251;
/// Data bytes after the 12-byte header.
const DATA_MAX: usize = PAYLOAD_LEN - 12;

// Opcodes.
const OP_TERMINATE_SESSION: u8 = 1;
const OP_RESET_SESSIONS: u8 = 2;
const OP_LIST_DIRECTORY: u8 = 3;
const OP_OPEN_FILE_RO: u8 = 4;
const OP_READ_FILE: u8 = 5;
const OP_BURST_READ_FILE: u8 = 15;
const OP_ACK: u8 = 128;
const OP_NAK: u8 = 129;

// NAK error codes.
const ERR_FAIL: u8 = 1;
const ERR_INVALID_SESSION: u8 = 4;
const ERR_NO_SESSIONS: u8 = 5;
const ERR_EOF: u8 = 6;
const ERR_UNKNOWN_COMMAND: u8 = 7;
const ERR_FILE_NOT_FOUND: u8 = 10;

/// param.pck magic without / with default values (AP_Filesystem_Param).
const PCK_MAGIC: u16 = 0x671b;
const PCK_MAGIC_DEFAULTS: u16 = 0x671c;

/// A request's header fields.
struct Req<'a> {
    seq: u16,
    session: u8,
    opcode: u8,
    size: u8,
    offset: u32,
    data: &'a [u8],
}

fn parse(p: &[u8; PAYLOAD_LEN]) -> Req<'_> {
    let size = p[4];
    Req {
        seq: u16::from_le_bytes([p[0], p[1]]),
        session: p[2],
        opcode: p[3],
        size,
        offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
        data: &p[12..12 + usize::from(size).min(DATA_MAX)],
    }
}

/// One reply payload.
fn reply(
    seq: u16,
    session: u8,
    opcode: u8,
    req_opcode: u8,
    offset: u32,
    burst_complete: bool,
    data: &[u8],
) -> [u8; PAYLOAD_LEN] {
    let mut p = [0u8; PAYLOAD_LEN];
    let n = data.len().min(DATA_MAX);
    p[..2].copy_from_slice(&seq.to_le_bytes());
    p[2] = session;
    p[3] = opcode;
    p[4] = n as u8;
    p[5] = req_opcode;
    p[6] = u8::from(burst_complete);
    p[8..12].copy_from_slice(&offset.to_le_bytes());
    p[12..12 + n].copy_from_slice(&data[..n]);
    p
}

/// The FTP server of one vehicle: one session at a time, as ArduPilot.
#[derive(Debug, Default)]
pub struct FtpServer {
    /// The open session: its id (the client's, echoed as MAVProxy expects)
    /// and the file's bytes (a snapshot taken at OpenFileRO).
    open: Option<(u8, Vec<u8>)>,
}

impl FtpServer {
    /// The replies to one request; `params` supplies the values packed into
    /// `@PARAM/param.pck` when it is opened.
    pub fn handle(&mut self, req: &[u8; PAYLOAD_LEN], params: &Params) -> Vec<[u8; PAYLOAD_LEN]> {
        let r = parse(req);
        let seq = r.seq.wrapping_add(1);
        let nak = |code: u8| vec![reply(seq, r.session, OP_NAK, r.opcode, 0, false, &[code])];
        match r.opcode {
            OP_TERMINATE_SESSION | OP_RESET_SESSIONS => {
                self.open = None;
                vec![reply(seq, r.session, OP_ACK, r.opcode, 0, false, &[])]
            }
            OP_OPEN_FILE_RO => {
                if self.open.is_some() {
                    return nak(ERR_NO_SESSIONS);
                }
                let path = r.data.split(|b| *b == 0).next().unwrap_or(&[]);
                let path = String::from_utf8_lossy(path);
                let (file, query) = path.split_once('?').unwrap_or((&path, ""));
                if file != "@PARAM/param.pck" {
                    return nak(ERR_FILE_NOT_FOUND);
                }
                let defaults = query.split('&').any(|q| q == "withdefaults=1");
                let bytes = param_pck(params, defaults);
                let size = (bytes.len() as u32).to_le_bytes();
                self.open = Some((r.session, bytes));
                vec![reply(seq, r.session, OP_ACK, r.opcode, 0, false, &size)]
            }
            OP_READ_FILE | OP_BURST_READ_FILE => {
                let Some((session, file)) = &self.open else {
                    return nak(ERR_INVALID_SESSION);
                };
                if r.session != *session {
                    return nak(ERR_INVALID_SESSION);
                }
                let start = r.offset as usize;
                if start >= file.len() {
                    return nak(ERR_EOF);
                }
                // ReadFile: one packet of at most `size` bytes. BurstReadFile:
                // packets of `size` bytes (239 if 0) to the end of the file,
                // the last marked burst_complete (a short last packet is EOF
                // to MAVProxy; an exact fit reads on and gets the EOF NAK).
                let chunk = match usize::from(r.size) {
                    0 => DATA_MAX,
                    n => n.min(DATA_MAX),
                };
                if r.opcode == OP_READ_FILE {
                    let end = (start + chunk).min(file.len());
                    return vec![reply(
                        seq,
                        r.session,
                        OP_ACK,
                        r.opcode,
                        r.offset,
                        false,
                        &file[start..end],
                    )];
                }
                let mut out = Vec::new();
                let mut at = start;
                let mut s = seq;
                while at < file.len() {
                    let end = (at + chunk).min(file.len());
                    out.push(reply(
                        s,
                        r.session,
                        OP_ACK,
                        r.opcode,
                        at as u32,
                        end == file.len(),
                        &file[at..end],
                    ));
                    s = s.wrapping_add(1);
                    at = end;
                }
                out
            }
            OP_LIST_DIRECTORY => nak(ERR_FILE_NOT_FOUND),
            0 => nak(ERR_FAIL),
            _ => nak(ERR_UNKNOWN_COMMAND),
        }
    }
}

/// ArduPilot's packed parameter file: a header (magic, count, total), then
/// per parameter a type byte (low nibble the type 1 int8, 2 int16, 3 int32,
/// 4 float; bit 4 "a default follows"), a byte with the length of the name
/// shared with the previous one (low nibble) and of the rest less one (high
/// nibble), the rest of the name, the value and, with `defaults`, the
/// default when it differs from the value.
pub fn param_pck(params: &Params, defaults: bool) -> Vec<u8> {
    let n = params.len() as u16;
    let magic = if defaults {
        PCK_MAGIC_DEFAULTS
    } else {
        PCK_MAGIC
    };
    let mut out = Vec::with_capacity(6 + 16 * params.len());
    for x in [magic, n, n] {
        out.extend_from_slice(&x.to_le_bytes());
    }
    let mut last: &[u8] = &[];
    for i in 0..params.len() {
        let Some(def) = Params::def(i) else { break };
        let name = def.name.as_bytes();
        // At most 15 shared (4 bits) and at least one byte of its own.
        let common = name
            .iter()
            .zip(last)
            .take_while(|(a, b)| a == b)
            .count()
            .min(15)
            .min(name.len() - 1);
        let rest = &name[common..];
        let ty: u8 = match def.ty {
            MavParamType::MAV_PARAM_TYPE_INT8 => 1,
            MavParamType::MAV_PARAM_TYPE_INT16 => 2,
            MavParamType::MAV_PARAM_TYPE_INT32 => 3,
            _ => 4,
        };
        let value = params.value(i);
        let with_default = defaults && value.to_bits() != def.default.to_bits();
        out.push(ty | if with_default { 0x10 } else { 0 });
        out.push(common as u8 | ((rest.len() as u8 - 1) << 4));
        out.extend_from_slice(rest);
        let encode = |v: f32, out: &mut Vec<u8>| match ty {
            1 => out.extend_from_slice(&(v.round() as i8).to_le_bytes()),
            2 => out.extend_from_slice(&(v.round() as i16).to_le_bytes()),
            3 => out.extend_from_slice(&(v.round() as i32).to_le_bytes()),
            _ => out.extend_from_slice(&v.to_le_bytes()),
        };
        encode(value, &mut out);
        if with_default {
            encode(def.default, &mut out);
        }
        last = name;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(seq: u16, session: u8, opcode: u8, size: u8, offset: u32, data: &[u8]) -> [u8; 251] {
        let mut p = reply(seq, session, opcode, 0, offset, false, data);
        p[4] = size;
        p
    }

    /// Decodes a param.pck as pymavlink's `ftp_param_decode` does.
    fn decode(mut d: &[u8]) -> Vec<(String, f32, Option<f32>)> {
        let magic = u16::from_le_bytes([d[0], d[1]]);
        let count = u16::from_le_bytes([d[2], d[3]]) as usize;
        assert!(magic == PCK_MAGIC || magic == PCK_MAGIC_DEFAULTS);
        d = &d[6..];
        let mut last = Vec::new();
        let mut out = Vec::new();
        while !d.is_empty() {
            let (ty, flags) = (d[0] & 0x0f, d[0] >> 4);
            let common = usize::from(d[1] & 0x0f);
            let len = usize::from(d[1] >> 4) + 1;
            let mut name = last[..common].to_vec();
            name.extend_from_slice(&d[2..2 + len]);
            d = &d[2 + len..];
            let read = |d: &mut &[u8]| -> f32 {
                let (v, w) = match ty {
                    1 => (d[0] as i8 as f32, 1),
                    2 => (i16::from_le_bytes([d[0], d[1]]) as f32, 2),
                    3 => (i32::from_le_bytes([d[0], d[1], d[2], d[3]]) as f32, 4),
                    4 => (f32::from_le_bytes([d[0], d[1], d[2], d[3]]), 4),
                    t => panic!("bad type {t}"),
                };
                *d = &d[w..];
                v
            };
            let v = read(&mut d);
            let def = (magic == PCK_MAGIC_DEFAULTS && flags & 1 != 0).then(|| read(&mut d));
            out.push((String::from_utf8(name.clone()).unwrap(), v, def));
            last = name;
        }
        assert_eq!(out.len(), count);
        out
    }

    #[test]
    fn param_pck_holds_every_parameter_with_its_value_and_changed_defaults() {
        let mut p = Params::default();
        p.set("WP_SPD", 7.5).unwrap();
        let got = decode(&param_pck(&p, true));
        assert_eq!(got.len(), crate::params::TABLE.len());
        for (i, (name, v, def)) in got.iter().enumerate() {
            let d = Params::def(i).unwrap();
            assert_eq!(name, d.name);
            assert_eq!(*v, p.value(i), "{name}");
            if name == "WP_SPD" {
                assert_eq!(*def, Some(d.default));
            } else if d.name != "WPNAV_SPEED" {
                assert_eq!(*def, None, "{name}: default unchanged, not sent");
            }
        }
        assert!(decode(&param_pck(&p, false)).iter().all(|x| x.2.is_none()));
    }

    /// MAVProxy's sequence: open with defaults, burst from 0, terminate.
    #[test]
    fn open_burst_read_and_terminate_serve_the_whole_file() {
        let p = Params::default();
        let mut s = FtpServer::default();
        let path = b"@PARAM/param.pck?withdefaults=1";
        // The client names the session (MAVProxy: 159); the replies echo it.
        let r = s.handle(
            &request(0, 159, OP_OPEN_FILE_RO, path.len() as u8, 0, path),
            &p,
        );
        assert_eq!(
            (r.len(), r[0][3], r[0][5], r[0][4]),
            (1, OP_ACK, OP_OPEN_FILE_RO, 4)
        );
        assert_eq!(r[0][2], 159);
        let size = u32::from_le_bytes([r[0][12], r[0][13], r[0][14], r[0][15]]) as usize;
        // A second open while one is open: no sessions.
        let again = s.handle(
            &request(1, 159, OP_OPEN_FILE_RO, path.len() as u8, 0, path),
            &p,
        );
        assert_eq!((again[0][3], again[0][12]), (OP_NAK, ERR_NO_SESSIONS));
        let burst = s.handle(&request(2, 159, OP_BURST_READ_FILE, 239, 0, &[]), &p);
        let mut file = Vec::new();
        for (k, b) in burst.iter().enumerate() {
            assert_eq!((b[2], b[3], b[5]), (159, OP_ACK, OP_BURST_READ_FILE));
            assert_eq!(
                u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize,
                file.len()
            );
            assert_eq!(
                b[6] == 1,
                k + 1 == burst.len(),
                "burst_complete on the last only"
            );
            file.extend_from_slice(&b[12..12 + usize::from(b[4])]);
        }
        assert_eq!(file.len(), size);
        assert_eq!(file, param_pck(&p, true));
        // Reading past the end: EOF.
        let eof = s.handle(&request(3, 159, OP_READ_FILE, 239, size as u32, &[]), &p);
        assert_eq!((eof[0][3], eof[0][12]), (OP_NAK, ERR_EOF));
        let mid = s.handle(&request(4, 159, OP_READ_FILE, 10, 6, &[]), &p);
        assert_eq!(&mid[0][12..22], &file[6..16]);
        // Another session's read is refused.
        let other = s.handle(&request(4, 3, OP_READ_FILE, 10, 6, &[]), &p);
        assert_eq!((other[0][3], other[0][12]), (OP_NAK, ERR_INVALID_SESSION));
        let t = s.handle(&request(5, 159, OP_TERMINATE_SESSION, 0, 0, &[]), &p);
        assert_eq!(
            (t[0][3], u16::from_le_bytes([t[0][0], t[0][1]])),
            (OP_ACK, 6)
        );
        // Closed: reads are refused.
        let r = s.handle(&request(6, 159, OP_READ_FILE, 239, 0, &[]), &p);
        assert_eq!((r[0][3], r[0][12]), (OP_NAK, ERR_INVALID_SESSION));
    }

    #[test]
    fn other_files_and_operations_are_nakked() {
        let p = Params::default();
        let mut s = FtpServer::default();
        let path = b"@SYS/uarts.txt";
        let r = s.handle(
            &request(0, 0, OP_OPEN_FILE_RO, path.len() as u8, 0, path),
            &p,
        );
        assert_eq!((r[0][3], r[0][12]), (OP_NAK, ERR_FILE_NOT_FOUND));
        let r = s.handle(&request(1, 0, OP_LIST_DIRECTORY, 1, 0, b"/"), &p);
        assert_eq!((r[0][3], r[0][12]), (OP_NAK, ERR_FILE_NOT_FOUND));
        let r = s.handle(&request(2, 0, 7, 0, 0, &[]), &p); // WriteFile
        assert_eq!(
            (r[0][3], r[0][5], r[0][12]),
            (OP_NAK, 7, ERR_UNKNOWN_COMMAND)
        );
    }
}
