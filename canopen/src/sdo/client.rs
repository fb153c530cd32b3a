//! The SDO client: one transfer at a time to one server, each wait for a response bounded by the
//! timeout (CiA 301 §7.2.4.2: the client aborts with 0x05040000 when the server does not answer).

use ehps_protocol::CanFrame;

use super::{abort_bytes, ccs, mux, scs, AbortCode, MAX_SEGMENTED_BYTES, TOGGLE};
use crate::{cob, frame, AbortedBy, CanopenError};

/// A completed transfer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SdoOutcome {
    /// The server accepted the download.
    Downloaded {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// The server sent the value.
    Uploaded {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The value's bytes.
        data: Vec<u8>,
    },
}

/// How a transfer ended: an outcome, or [`CanopenError::SdoAborted`] by either side.
pub type SdoResult = Result<SdoOutcome, CanopenError>;

#[derive(Debug, Clone)]
enum Phase {
    /// Initiate download sent; `segmented` when the data follows in segments.
    DownloadInitiate { data: Vec<u8>, segmented: bool },
    /// A download segment sent; `offset` is past it.
    DownloadSegment { data: Vec<u8>, offset: usize, toggle: bool },
    /// Initiate upload sent.
    UploadInitiate,
    /// An upload segment requested.
    UploadSegment { buf: Vec<u8>, size: Option<usize>, toggle: bool },
}

#[derive(Debug, Clone)]
struct Transfer {
    index: u16,
    sub: u8,
    deadline_us: u64,
    phase: Phase,
}

/// The SDO client of one server, sans IO: requests go into `out`, responses come in through
/// [`SdoClient::on_frame`], time through [`SdoClient::poll`].
#[derive(Debug, Clone)]
pub struct SdoClient {
    server: u8,
    timeout_us: u64,
    transfer: Option<Transfer>,
}

impl SdoClient {
    /// A client of `server_node_id` (requests on 0x600 + id, responses on 0x580 + id).
    pub fn new(server_node_id: u8, timeout_us: u64) -> Result<Self, CanopenError> {
        cob::validate_node_id(server_node_id)?;
        Ok(Self { server: server_node_id, timeout_us, transfer: None })
    }

    /// The server's node-id.
    pub fn server(&self) -> u8 {
        self.server
    }

    /// The object of the transfer in progress.
    pub fn busy(&self) -> Option<(u16, u8)> {
        self.transfer.as_ref().map(|t| (t.index, t.sub))
    }

    fn check_idle(&self, index: u16, sub: u8) -> Result<(), CanopenError> {
        match &self.transfer {
            None => Ok(()),
            Some(t) => {
                Err(CanopenError::SdoBusy { node: self.server, index, sub, busy_index: t.index, busy_sub: t.sub })
            }
        }
    }

    fn send(&self, bytes: [u8; 8], out: &mut Vec<CanFrame>) {
        out.push(frame(cob::sdo_rx(self.server), &bytes));
    }

    /// Starts writing `data` to `index:sub`: expedited for 1..=4 bytes, segmented (size
    /// indicated) otherwise.
    pub fn download(
        &mut self,
        index: u16,
        sub: u8,
        data: Vec<u8>,
        now_us: u64,
        out: &mut Vec<CanFrame>,
    ) -> Result<(), CanopenError> {
        self.check_idle(index, sub)?;
        let [i0, i1] = index.to_le_bytes();
        let segmented = !(1..=4).contains(&data.len());
        let bytes = if segmented {
            let [s0, s1, s2, s3] = (data.len() as u32).to_le_bytes();
            [(ccs::INITIATE_DOWNLOAD << 5) | 0x01, i0, i1, sub, s0, s1, s2, s3]
        } else {
            let n = (4 - data.len()) as u8;
            let mut b = [(ccs::INITIATE_DOWNLOAD << 5) | (n << 2) | 0x03, i0, i1, sub, 0, 0, 0, 0];
            b[4..4 + data.len()].copy_from_slice(&data);
            b
        };
        self.send(bytes, out);
        self.transfer = Some(Transfer {
            index,
            sub,
            deadline_us: now_us + self.timeout_us,
            phase: Phase::DownloadInitiate { data, segmented },
        });
        Ok(())
    }

    /// Starts reading `index:sub`.
    pub fn upload(&mut self, index: u16, sub: u8, now_us: u64, out: &mut Vec<CanFrame>) -> Result<(), CanopenError> {
        self.check_idle(index, sub)?;
        let [i0, i1] = index.to_le_bytes();
        self.send([ccs::INITIATE_UPLOAD << 5, i0, i1, sub, 0, 0, 0, 0], out);
        self.transfer =
            Some(Transfer { index, sub, deadline_us: now_us + self.timeout_us, phase: Phase::UploadInitiate });
        Ok(())
    }

    /// Forgets the transfer in progress without a frame (the server reset and forgot it too).
    pub fn cancel(&mut self) {
        self.transfer = None;
    }

    /// Aborts the transfer in progress (if any) with `code`, sending the abort frame.
    pub fn abort(&mut self, code: AbortCode, out: &mut Vec<CanFrame>) {
        if let Some(t) = self.transfer.take() {
            self.send(abort_bytes(t.index, t.sub, code), out);
        }
    }

    fn fail(&mut self, t: &Transfer, code: AbortCode, out: &mut Vec<CanFrame>) -> SdoResult {
        self.send(abort_bytes(t.index, t.sub, code), out);
        Err(CanopenError::SdoAborted { node: self.server, index: t.index, sub: t.sub, code, by: AbortedBy::Client })
    }

    /// Feeds a frame. Frames other than this server's 8-byte responses are ignored (`None`), as
    /// are responses while idle. `Some` ends the transfer.
    pub fn on_frame(&mut self, f: &CanFrame, now_us: u64, out: &mut Vec<CanFrame>) -> Option<SdoResult> {
        if cob::cob_id(f) != cob::sdo_tx(self.server) || f.len() != 8 {
            return None;
        }
        let mut t = self.transfer.take()?;
        let d = f.data();
        let cmd = d[0];
        if cmd >> 5 == scs::ABORT {
            let code = AbortCode(u32::from_le_bytes([d[4], d[5], d[6], d[7]]));
            return Some(Err(CanopenError::SdoAborted {
                node: self.server,
                index: t.index,
                sub: t.sub,
                code,
                by: AbortedBy::Server,
            }));
        }
        t.deadline_us = now_us + self.timeout_us;
        let (index, sub) = (t.index, t.sub);
        match std::mem::replace(&mut t.phase, Phase::UploadInitiate) {
            Phase::DownloadInitiate { data, segmented } => {
                if cmd >> 5 != scs::INITIATE_DOWNLOAD {
                    return Some(self.fail(&t, AbortCode::INVALID_COMMAND, out));
                }
                if mux(d) != (index, sub) {
                    return Some(self.fail(&t, AbortCode::PARAMETER_INCOMPATIBLE, out));
                }
                if !segmented {
                    return Some(Ok(SdoOutcome::Downloaded { index, sub }));
                }
                let offset = self.send_segment(&data, 0, false, out);
                t.phase = Phase::DownloadSegment { data, offset, toggle: false };
            }
            Phase::DownloadSegment { data, offset, toggle } => {
                if cmd >> 5 != scs::DOWNLOAD_SEGMENT {
                    return Some(self.fail(&t, AbortCode::INVALID_COMMAND, out));
                }
                if (cmd & TOGGLE != 0) != toggle {
                    return Some(self.fail(&t, AbortCode::TOGGLE_NOT_ALTERNATED, out));
                }
                if offset >= data.len() {
                    return Some(Ok(SdoOutcome::Downloaded { index, sub }));
                }
                let next = self.send_segment(&data, offset, !toggle, out);
                t.phase = Phase::DownloadSegment { data, offset: next, toggle: !toggle };
            }
            Phase::UploadInitiate => {
                if cmd >> 5 != scs::INITIATE_UPLOAD {
                    return Some(self.fail(&t, AbortCode::INVALID_COMMAND, out));
                }
                if mux(d) != (index, sub) {
                    return Some(self.fail(&t, AbortCode::PARAMETER_INCOMPATIBLE, out));
                }
                let (expedited, size_indicated) = (cmd & 0x02 != 0, cmd & 0x01 != 0);
                if expedited {
                    // Without the size bit the data length is unspecified: all four bytes.
                    let len = if size_indicated { 4 - usize::from((cmd >> 2) & 0x03) } else { 4 };
                    return Some(Ok(SdoOutcome::Uploaded { index, sub, data: d[4..4 + len].to_vec() }));
                }
                let size = size_indicated.then(|| u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize);
                if size.is_some_and(|s| s > MAX_SEGMENTED_BYTES) {
                    return Some(self.fail(&t, AbortCode::OUT_OF_MEMORY, out));
                }
                self.send([(ccs::UPLOAD_SEGMENT << 5), 0, 0, 0, 0, 0, 0, 0], out);
                t.phase =
                    Phase::UploadSegment { buf: Vec::with_capacity(size.unwrap_or(0).min(4096)), size, toggle: false };
            }
            Phase::UploadSegment { mut buf, size, toggle } => {
                if cmd >> 5 != scs::UPLOAD_SEGMENT {
                    return Some(self.fail(&t, AbortCode::INVALID_COMMAND, out));
                }
                if (cmd & TOGGLE != 0) != toggle {
                    return Some(self.fail(&t, AbortCode::TOGGLE_NOT_ALTERNATED, out));
                }
                let len = 7 - usize::from((cmd >> 1) & 0x07);
                buf.extend_from_slice(&d[1..1 + len]);
                // without a size the server could send segments for ever (each one renews the
                // timeout): the same bound as the server's
                if buf.len() > size.unwrap_or(MAX_SEGMENTED_BYTES) {
                    return Some(self.fail(&t, AbortCode::LENGTH_TOO_HIGH, out));
                }
                if cmd & 0x01 != 0 {
                    if size.is_some_and(|s| buf.len() != s) {
                        return Some(self.fail(&t, AbortCode::LENGTH_TOO_LOW, out));
                    }
                    return Some(Ok(SdoOutcome::Uploaded { index, sub, data: buf }));
                }
                let next = !toggle;
                self.send([(ccs::UPLOAD_SEGMENT << 5) | if next { TOGGLE } else { 0 }, 0, 0, 0, 0, 0, 0, 0], out);
                t.phase = Phase::UploadSegment { buf, size, toggle: next };
            }
        }
        self.transfer = Some(t);
        None
    }

    /// Sends the segment starting at `offset`; returns the offset past it.
    fn send_segment(&self, data: &[u8], offset: usize, toggle: bool, out: &mut Vec<CanFrame>) -> usize {
        let end = (offset + 7).min(data.len());
        let chunk = &data[offset..end];
        let n = (7 - chunk.len()) as u8;
        let last = u8::from(end == data.len());
        let mut b =
            [(ccs::DOWNLOAD_SEGMENT << 5) | if toggle { TOGGLE } else { 0 } | (n << 1) | last, 0, 0, 0, 0, 0, 0, 0];
        b[1..1 + chunk.len()].copy_from_slice(chunk);
        self.send(b, out);
        end
    }

    /// Ends the transfer with abort 0x05040000 when the server has not answered in time.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) -> Option<SdoResult> {
        let t = self.transfer.take_if(|t| now_us >= t.deadline_us)?;
        Some(self.fail(&t, AbortCode::TIMEOUT, out))
    }
}
