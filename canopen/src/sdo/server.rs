//! The SDO server over an object dictionary (CiA 301 §7.2.4.3), expedited and segmented both ways.

use ehps_protocol::CanFrame;

use super::{abort_bytes, ccs, mux, scs, AbortCode, TOGGLE};
use crate::{cob, frame};

/// What an SDO server serves: values by `index:sub` as little-endian bytes.
pub trait ObjectDictionary {
    /// The object's bytes, or the abort code that refuses the read.
    fn read(&self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode>;
    /// Stores the object's bytes, or the abort code that refuses the write.
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode>;
}

/// A segmented download larger than this is refused with 0x05040005 (out of memory).
pub const MAX_SEGMENTED_BYTES: usize = 65_536;

#[derive(Debug, Clone)]
enum State {
    Idle,
    Download { index: u16, sub: u8, buf: Vec<u8>, size: Option<usize>, toggle: bool },
    Upload { index: u16, sub: u8, data: Vec<u8>, offset: usize, toggle: bool },
}

/// The SDO server of one node: requests on 0x600 + id, responses on 0x580 + id.
#[derive(Debug, Clone)]
pub struct SdoServer {
    node_id: u8,
    state: State,
}

impl SdoServer {
    /// The server of `node_id`.
    pub fn new(node_id: u8) -> Self {
        Self { node_id, state: State::Idle }
    }

    /// Drops a transfer in progress (NMT reset, leaving pre-operational/operational).
    pub fn reset(&mut self) {
        self.state = State::Idle;
    }

    fn respond(&self, bytes: [u8; 8], out: &mut Vec<CanFrame>) {
        out.push(frame(cob::sdo_tx(self.node_id), &bytes));
    }

    fn abort(&mut self, index: u16, sub: u8, code: AbortCode, out: &mut Vec<CanFrame>) {
        self.state = State::Idle;
        self.respond(abort_bytes(index, sub, code), out);
    }

    /// Serves one request. Frames other than this node's 8-byte requests are ignored (CiA 301
    /// fixes the SDO DLC at 8; CANopenNode drops other lengths too). Returns the object written
    /// when a download completed, so the owner can act on the new value.
    pub fn on_frame<O: ObjectDictionary + ?Sized>(
        &mut self,
        od: &mut O,
        f: &CanFrame,
        out: &mut Vec<CanFrame>,
    ) -> Option<(u16, u8)> {
        if cob::cob_id(f) != cob::sdo_rx(self.node_id) || f.len() != 8 {
            return None;
        }
        let d = f.data();
        let cmd = d[0];
        let (index, sub) = mux(d);
        let [i0, i1] = index.to_le_bytes();
        match cmd >> 5 {
            ccs::INITIATE_DOWNLOAD => {
                // A new initiate ends whatever transfer was in progress (CiA 301 §7.2.4.3.2).
                self.state = State::Idle;
                let (expedited, size_indicated) = (cmd & 0x02 != 0, cmd & 0x01 != 0);
                if expedited {
                    let len = if size_indicated { 4 - usize::from((cmd >> 2) & 0x03) } else { 4 };
                    return match od.write(index, sub, &d[4..4 + len]) {
                        Ok(()) => {
                            self.respond([scs::INITIATE_DOWNLOAD << 5, i0, i1, sub, 0, 0, 0, 0], out);
                            Some((index, sub))
                        }
                        Err(code) => {
                            self.abort(index, sub, code, out);
                            None
                        }
                    };
                }
                let size = size_indicated.then(|| u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize);
                if size.is_some_and(|s| s > MAX_SEGMENTED_BYTES) {
                    self.abort(index, sub, AbortCode::OUT_OF_MEMORY, out);
                    return None;
                }
                self.state = State::Download { index, sub, buf: Vec::new(), size, toggle: false };
                self.respond([scs::INITIATE_DOWNLOAD << 5, i0, i1, sub, 0, 0, 0, 0], out);
                None
            }
            ccs::DOWNLOAD_SEGMENT => {
                let State::Download { index, sub, mut buf, size, toggle } =
                    std::mem::replace(&mut self.state, State::Idle)
                else {
                    // No transfer to name: bytes 1..4 of a segment are data, not an index.
                    self.abort(0, 0, AbortCode::INVALID_COMMAND, out);
                    return None;
                };
                if (cmd & TOGGLE != 0) != toggle {
                    self.abort(index, sub, AbortCode::TOGGLE_NOT_ALTERNATED, out);
                    return None;
                }
                let len = 7 - usize::from((cmd >> 1) & 0x07);
                buf.extend_from_slice(&d[1..1 + len]);
                if buf.len() > size.unwrap_or(MAX_SEGMENTED_BYTES) {
                    self.abort(index, sub, AbortCode::LENGTH_TOO_HIGH, out);
                    return None;
                }
                let response = [(scs::DOWNLOAD_SEGMENT << 5) | if toggle { TOGGLE } else { 0 }, 0, 0, 0, 0, 0, 0, 0];
                if cmd & 0x01 == 0 {
                    self.state = State::Download { index, sub, buf, size, toggle: !toggle };
                    self.respond(response, out);
                    return None;
                }
                if size.is_some_and(|s| s != buf.len()) {
                    self.abort(index, sub, AbortCode::LENGTH_TOO_LOW, out);
                    return None;
                }
                match od.write(index, sub, &buf) {
                    Ok(()) => {
                        self.respond(response, out);
                        Some((index, sub))
                    }
                    Err(code) => {
                        self.abort(index, sub, code, out);
                        None
                    }
                }
            }
            ccs::INITIATE_UPLOAD => {
                self.state = State::Idle;
                match od.read(index, sub) {
                    Ok(data) if (1..=4).contains(&data.len()) => {
                        let n = (4 - data.len()) as u8;
                        let mut b = [(scs::INITIATE_UPLOAD << 5) | (n << 2) | 0x03, i0, i1, sub, 0, 0, 0, 0];
                        b[4..4 + data.len()].copy_from_slice(&data);
                        self.respond(b, out);
                    }
                    Ok(data) => {
                        let [s0, s1, s2, s3] = (data.len() as u32).to_le_bytes();
                        self.respond([(scs::INITIATE_UPLOAD << 5) | 0x01, i0, i1, sub, s0, s1, s2, s3], out);
                        self.state = State::Upload { index, sub, data, offset: 0, toggle: false };
                    }
                    Err(code) => self.abort(index, sub, code, out),
                }
                None
            }
            ccs::UPLOAD_SEGMENT => {
                let State::Upload { index, sub, data, offset, toggle } =
                    std::mem::replace(&mut self.state, State::Idle)
                else {
                    // No transfer to name: bytes 1..4 of a segment are data, not an index.
                    self.abort(0, 0, AbortCode::INVALID_COMMAND, out);
                    return None;
                };
                if (cmd & TOGGLE != 0) != toggle {
                    self.abort(index, sub, AbortCode::TOGGLE_NOT_ALTERNATED, out);
                    return None;
                }
                let end = (offset + 7).min(data.len());
                let chunk = &data[offset..end];
                let n = (7 - chunk.len()) as u8;
                let last = end == data.len();
                let mut b = [
                    (scs::UPLOAD_SEGMENT << 5) | if toggle { TOGGLE } else { 0 } | (n << 1) | u8::from(last),
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                ];
                b[1..1 + chunk.len()].copy_from_slice(chunk);
                self.respond(b, out);
                if !last {
                    self.state = State::Upload { index, sub, data, offset: end, toggle: !toggle };
                }
                None
            }
            ccs::ABORT => {
                self.state = State::Idle;
                None
            }
            // Block upload (5), block download (6) and the reserved 7.
            _ => {
                self.abort(index, sub, AbortCode::INVALID_COMMAND, out);
                None
            }
        }
    }
}
