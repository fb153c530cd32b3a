//! A classic CAN 2.0 data frame (11- or 29-bit identifier), independent of any socket library.

use crate::ProtocolError;

/// Highest 11-bit identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;

/// Highest 29-bit identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// A classic CAN data frame with an 11-bit (standard) or 29-bit (extended) identifier and 0..=8
/// data bytes.
///
/// The IO edges (SocketCAN, the in-process bus, candump logs) convert to and from this type, so
/// the protocol never sees a socket. This project's own messages are all standard frames; extended
/// ones are the user's sensors (J1939 and vendor layouts named by a DBC), so a standard and an
/// extended frame with the same number are different frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    extended: bool,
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
        Self::build(id, false, data)
    }

    /// Builds a frame with a 29-bit identifier; fails above 0x1FFFFFFF or for more than 8 bytes.
    pub fn new_extended(id: u32, data: &[u8]) -> Result<Self, ProtocolError> {
        if id > MAX_EXTENDED_ID {
            return Err(ProtocolError::InvalidId { id });
        }
        Self::build(id, true, data)
    }

    fn build(id: u32, extended: bool, data: &[u8]) -> Result<Self, ProtocolError> {
        if data.len() > 8 {
            return Err(ProtocolError::FrameTooLong { len: data.len() });
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self { id, extended, len: data.len() as u8, data: buf })
    }

    /// The identifier, 11 or 29 bits (see [`CanFrame::is_extended`]).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// The 11-bit identifier of a standard frame; `None` for an extended one, which none of this
    /// project's own messages is.
    pub fn standard_id(&self) -> Option<u16> {
        if self.extended {
            None
        } else {
            Some(self.id as u16)
        }
    }

    /// True for a 29-bit identifier.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// The same frame with other data (same identifier and format).
    pub fn with_data(&self, data: &[u8]) -> Result<Self, ProtocolError> {
        Self::build(self.id, self.extended, data)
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
        assert_eq!(f.standard_id(), Some(0x7FF));
    }

    #[test]
    fn extended_frames_are_their_own_kind() {
        let j1939 = CanFrame::new_extended(0x18FE_F100, &[1]).expect("valid frame");
        assert!(j1939.is_extended());
        assert_eq!((j1939.id(), j1939.standard_id()), (0x18FE_F100, None));
        assert_ne!(CanFrame::new_extended(0x101, &[]).unwrap(), CanFrame::new(0x101, &[]).unwrap());
        assert_eq!(CanFrame::new_extended(0x2000_0000, &[]), Err(ProtocolError::InvalidId { id: 0x2000_0000 }));
        assert_eq!(j1939.with_data(&[2, 3]).unwrap(), CanFrame::new_extended(0x18FE_F100, &[2, 3]).unwrap());
    }
}
