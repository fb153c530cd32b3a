//! Emergency objects (CiA 301 §7.2.7): error code, error register, five vendor bytes.

use ehps_protocol::CanFrame;

use crate::{cob, frame, CanopenError};

/// Named emergency error codes (CiA 301 table 21, CiA 402 §8.2 additions).
pub mod codes {
    /// Error reset or no error: sent when the last error has been cleared.
    pub const ERROR_RESET: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Continuous over-current (CiA 402 device-side current).
    pub const CONTINUOUS_OVER_CURRENT: u16 = 0x2310;
    /// DC link over-voltage.
    pub const DC_LINK_OVER_VOLTAGE: u16 = 0x3210;
    /// DC link under-voltage.
    pub const DC_LINK_UNDER_VOLTAGE: u16 = 0x3220;
    /// Excess ambient temperature.
    pub const EXCESS_TEMPERATURE: u16 = 0x4110;
    /// Device hardware.
    pub const DEVICE_HARDWARE: u16 = 0x5000;
    /// Device software.
    pub const DEVICE_SOFTWARE: u16 = 0x6000;
    /// CAN overrun (objects lost).
    pub const CAN_OVERRUN: u16 = 0x8110;
    /// CAN in error passive mode.
    pub const CAN_ERROR_PASSIVE: u16 = 0x8120;
    /// Life guard or heartbeat error.
    pub const HEARTBEAT: u16 = 0x8130;
    /// Recovered from bus off.
    pub const BUS_OFF_RECOVERED: u16 = 0x8140;
    /// PDO not processed due to length error.
    pub const PDO_LENGTH: u16 = 0x8210;
    /// PDO length exceeded.
    pub const PDO_LENGTH_EXCEEDED: u16 = 0x8220;
    /// Following error (CiA 402: velocity or position deviation too large).
    pub const FOLLOWING_ERROR: u16 = 0x8611;
}

/// What an error code means, by the most specific entry of the tables.
pub fn describe(code: u16) -> &'static str {
    match code {
        codes::ERROR_RESET => "error reset or no error",
        codes::CONTINUOUS_OVER_CURRENT => "continuous over-current",
        codes::DC_LINK_OVER_VOLTAGE => "DC link over-voltage",
        codes::DC_LINK_UNDER_VOLTAGE => "DC link under-voltage",
        codes::EXCESS_TEMPERATURE => "excess ambient temperature",
        codes::CAN_OVERRUN => "CAN overrun (objects lost)",
        codes::CAN_ERROR_PASSIVE => "CAN in error passive mode",
        codes::HEARTBEAT => "life guard error or heartbeat error",
        codes::BUS_OFF_RECOVERED => "recovered from bus off",
        codes::PDO_LENGTH => "PDO not processed due to length error",
        codes::PDO_LENGTH_EXCEEDED => "PDO length exceeded",
        codes::FOLLOWING_ERROR => "following error",
        _ => match code >> 12 {
            0x1 => "generic error",
            0x2 => "current",
            0x3 => "voltage",
            0x4 => "temperature",
            0x5 => "device hardware",
            0x6 => "device software",
            0x7 => "additional modules",
            0x8 => "monitoring",
            0x9 => "external error",
            0xF if code >> 8 == 0xFF => "device specific",
            0xF => "additional functions",
            _ => "unknown error code",
        },
    }
}

/// Error register (0x1001) bits (CiA 301 §7.5.2.2).
pub mod register {
    /// Generic error: set whenever any error is present.
    pub const GENERIC: u8 = 0x01;
    /// Current.
    pub const CURRENT: u8 = 0x02;
    /// Voltage.
    pub const VOLTAGE: u8 = 0x04;
    /// Temperature.
    pub const TEMPERATURE: u8 = 0x08;
    /// Communication error (overrun, error state, heartbeat).
    pub const COMMUNICATION: u8 = 0x10;
    /// Device profile specific.
    pub const PROFILE: u8 = 0x20;
    /// Manufacturer specific.
    pub const MANUFACTURER: u8 = 0x80;
}

/// The error register a device sets for an error code: the generic bit and the bit of its class.
pub fn error_register_for(code: u16) -> u8 {
    if code == codes::ERROR_RESET {
        return 0;
    }
    register::GENERIC
        | match code >> 12 {
            0x2 => register::CURRENT,
            0x3 => register::VOLTAGE,
            0x4 => register::TEMPERATURE,
            0x8 if code >> 8 == 0x86 => register::PROFILE, // 0x86xx: CiA 402 control errors
            0x8 => register::COMMUNICATION,
            0xF => register::MANUFACTURER,
            _ => 0,
        }
}

/// One emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    /// Error code (little-endian in bytes 0..2).
    pub error_code: u16,
    /// The error register 0x1001 at the time.
    pub error_register: u8,
    /// Manufacturer-specific bytes 3..8.
    pub vendor: [u8; 5],
}

impl Emcy {
    /// An emergency with the register of its class and no vendor data.
    pub fn new(error_code: u16) -> Self {
        Self { error_code, error_register: error_register_for(error_code), vendor: [0; 5] }
    }

    /// The frame from `node_id` (COB-ID 0x080 + node-id, 8 bytes).
    pub fn encode(&self, node_id: u8) -> CanFrame {
        let [c0, c1] = self.error_code.to_le_bytes();
        let v = self.vendor;
        frame(cob::emcy(node_id), &[c0, c1, self.error_register, v[0], v[1], v[2], v[3], v[4]])
    }

    /// Decodes an EMCY frame into `(node-id, Emcy)`; `None` for another COB-ID (0x080 itself
    /// is SYNC).
    pub fn decode(f: &CanFrame) -> Option<Result<(u8, Emcy), CanopenError>> {
        let id = cob::cob_id(f);
        if !(0x081..=0x0FF).contains(&id) {
            return None;
        }
        let d = f.data();
        if d.len() != 8 {
            return Some(Err(CanopenError::MalformedFrame { what: "EMCY", id, len: d.len(), expected: "8" }));
        }
        let emcy = Emcy {
            error_code: u16::from_le_bytes([d[0], d[1]]),
            error_register: d[2],
            vendor: [d[3], d[4], d[5], d[6], d[7]],
        };
        Some(Ok(((id - cob::EMCY_BASE) as u8, emcy)))
    }

    /// Whether this is the "error reset" emergency (code 0x0000).
    pub fn is_reset(&self) -> bool {
        self.error_code == codes::ERROR_RESET
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_heartbeat_emcy_from_node_4() {
        let e = Emcy::new(codes::HEARTBEAT);
        let f = e.encode(4);
        assert_eq!(cob::cob_id(&f), 0x084);
        assert_eq!(f.data(), &[0x30, 0x81, 0x11, 0, 0, 0, 0, 0]);
        assert_eq!(Emcy::decode(&f), Some(Ok((4, e))));
        let vendor = Emcy { error_code: 0x2310, error_register: 0x03, vendor: [1, 2, 3, 4, 5] };
        assert_eq!(vendor.encode(0x7F).data(), &[0x10, 0x23, 0x03, 1, 2, 3, 4, 5]);
        assert_eq!(cob::cob_id(&vendor.encode(0x7F)), 0x0FF);
    }

    #[test]
    fn sync_and_short_frames_are_not_emcys() {
        assert_eq!(Emcy::decode(&CanFrame::new(0x080, &[]).unwrap()), None);
        assert_eq!(Emcy::decode(&CanFrame::new(0x184, &[0; 8]).unwrap()), None);
        assert!(matches!(Emcy::decode(&CanFrame::new(0x084, &[0; 3]).unwrap()), Some(Err(_))));
        assert!(Emcy::new(0).is_reset());
        assert_eq!(Emcy::new(0).error_register, 0);
    }

    #[test]
    fn codes_map_to_their_register_bits_and_descriptions() {
        assert_eq!(error_register_for(codes::CONTINUOUS_OVER_CURRENT), 0x03);
        assert_eq!(error_register_for(codes::DC_LINK_OVER_VOLTAGE), 0x05);
        assert_eq!(error_register_for(codes::CAN_OVERRUN), 0x11);
        assert_eq!(error_register_for(codes::FOLLOWING_ERROR), 0x21);
        assert_eq!(error_register_for(codes::DEVICE_HARDWARE), 0x01);
        assert_eq!(describe(codes::HEARTBEAT), "life guard error or heartbeat error");
        assert_eq!(describe(0x5123), "device hardware");
        assert_eq!(describe(0xFF01), "device specific");
        assert_eq!(describe(0x0001), "unknown error code");
    }
}
