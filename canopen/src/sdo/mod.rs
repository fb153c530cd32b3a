//! SDO (CiA 301 §7.2.4): expedited and segmented transfers, both directions, client and server,
//! sans IO. Block transfer is not implemented: the server answers a block request with abort
//! 0x05040001, as CiA 301 lets a server that does not support it.
//!
//! The frames (CiA 301 §7.2.4.3), byte 0 being the command specifier:
//!
//! | request (client → 0x600 + id)     | byte 0                    | response (0x580 + id)          | byte 0                     |
//! |-----------------------------------|---------------------------|--------------------------------|----------------------------|
//! | initiate download, expedited      | `001 0 nn 1 1` (0x23..0x2F) | initiate download response     | `011 00000` (0x60)         |
//! | initiate download, segmented      | `001 0 00 0 1` (0x21), size | download segment response      | `001 t 0000` (0x20/0x30)   |
//! | download segment                  | `000 t nnn c`             |                                |                            |
//! | initiate upload                   | `010 00000` (0x40)        | initiate upload response       | `010 0 nn e s` (0x41..0x4F) |
//! | upload segment                    | `011 t 0000` (0x60/0x70)  | upload segment response        | `000 t nnn c`              |
//! | abort (either side)               | `100 00000` (0x80), code  |                                |                            |
//!
//! Bytes 1..4 carry the index (little-endian) and sub-index in initiate and abort frames; `n` counts
//! the bytes that do *not* carry data; `t` toggles from 0 segment by segment; `c` marks the last.

mod abort;
mod client;
mod server;

pub use abort::AbortCode;
pub use client::{SdoClient, SdoOutcome, SdoResult};
pub use server::{ObjectDictionary, SdoServer, MAX_SEGMENTED_BYTES};

/// Client command specifiers (bits 7..5 of byte 0 of a request).
pub(crate) mod ccs {
    pub const DOWNLOAD_SEGMENT: u8 = 0;
    pub const INITIATE_DOWNLOAD: u8 = 1;
    pub const INITIATE_UPLOAD: u8 = 2;
    pub const UPLOAD_SEGMENT: u8 = 3;
    pub const ABORT: u8 = 4;
}

/// Server command specifiers (bits 7..5 of byte 0 of a response).
pub(crate) mod scs {
    pub const UPLOAD_SEGMENT: u8 = 0;
    pub const DOWNLOAD_SEGMENT: u8 = 1;
    pub const INITIATE_UPLOAD: u8 = 2;
    pub const INITIATE_DOWNLOAD: u8 = 3;
    pub const ABORT: u8 = 4;
}

/// Bit 4 of a segment's command byte.
pub(crate) const TOGGLE: u8 = 0x10;

/// The 8 bytes of an abort frame for `index:sub`.
pub(crate) fn abort_bytes(index: u16, sub: u8, code: AbortCode) -> [u8; 8] {
    let [i0, i1] = index.to_le_bytes();
    let [c0, c1, c2, c3] = code.0.to_le_bytes();
    [ccs::ABORT << 5, i0, i1, sub, c0, c1, c2, c3]
}

/// `(index, sub)` of bytes 1..4.
pub(crate) fn mux(d: &[u8]) -> (u16, u8) {
    (u16::from_le_bytes([d[1], d[2]]), d[3])
}

/// One SDO download: an object and its little-endian bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SdoWrite {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The value, little-endian, as many bytes as the object's type.
    pub data: Vec<u8>,
}

impl SdoWrite {
    /// An UNSIGNED8 write.
    pub fn u8(index: u16, sub: u8, value: u8) -> Self {
        Self { index, sub, data: vec![value] }
    }
    /// An UNSIGNED16 write.
    pub fn u16(index: u16, sub: u8, value: u16) -> Self {
        Self { index, sub, data: value.to_le_bytes().to_vec() }
    }
    /// An UNSIGNED32 write.
    pub fn u32(index: u16, sub: u8, value: u32) -> Self {
        Self { index, sub, data: value.to_le_bytes().to_vec() }
    }
    /// An INTEGER8 write.
    pub fn i8(index: u16, sub: u8, value: i8) -> Self {
        Self { index, sub, data: value.to_le_bytes().to_vec() }
    }
    /// An INTEGER16 write.
    pub fn i16(index: u16, sub: u8, value: i16) -> Self {
        Self { index, sub, data: value.to_le_bytes().to_vec() }
    }
    /// An INTEGER32 write.
    pub fn i32(index: u16, sub: u8, value: i32) -> Self {
        Self { index, sub, data: value.to_le_bytes().to_vec() }
    }

    /// The value as an unsigned integer (for messages; at most 8 bytes are read).
    pub fn value(&self) -> u64 {
        self.data.iter().take(8).rev().fold(0u64, |acc, b| (acc << 8) | u64::from(*b))
    }
}

#[cfg(test)]
mod tests;
