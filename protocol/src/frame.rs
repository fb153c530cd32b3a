//! A classic CAN 2.0 data frame, independent of any socket library.

use crate::ProtocolError;

/// Highest 11-bit identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;

/// A classic CAN data frame with an 11-bit identifier and 0..=8 data bytes.
///
/// The IO edges (SocketCAN, the in-process bus, candump logs) convert to and from this type, so
/// the protocol never sees a socket.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// Builds a frame; fails for an identifier above 0x7FF or more than 8 bytes.
    pub fn new(id: u32, data: &[u8]) -> Result<Self, ProtocolError> {
        if id > u32::from(MAX_STANDARD_ID) {
            return Err(ProtocolError::InvalidId { id });
        }
        if data.len() > 8 {
            return Err(ProtocolError::FrameTooLong { len: data.len() });
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self { id: id as u16, len: data.len() as u8, data: buf })
    }

    /// The 11-bit identifier.
    pub fn id(&self) -> u16 {
        self.id
    }

    /// The data length code (number of data bytes).
    pub fn len(&self) -> u8 {
        self.len
    }

    /// True for a frame with no data bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data bytes actually carried.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The data padded with zeros to 8 bytes, as the signal layer reads it.
    pub fn padded(&self) -> &[u8; 8] {
        &self.data
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_extended_ids_and_long_payloads() {
        assert_eq!(CanFrame::new(0x800, &[]), Err(ProtocolError::InvalidId { id: 0x800 }));
        assert_eq!(CanFrame::new(0x123, &[0; 9]), Err(ProtocolError::FrameTooLong { len: 9 }));
        let f = CanFrame::new(0x7FF, &[1, 2, 3]).expect("valid frame");
        assert_eq!((f.id(), f.len(), f.data()), (0x7FF, 3, &[1u8, 2, 3][..]));
        assert_eq!(f.padded(), &[1, 2, 3, 0, 0, 0, 0, 0]);
    }
}
