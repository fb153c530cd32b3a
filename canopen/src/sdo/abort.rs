//! SDO abort codes (CiA 301 §7.2.4.3.17, table 22), each with its meaning.

use std::fmt;

use serde::{Deserialize, Serialize};

/// An SDO abort code, as carried little-endian in bytes 4..8 of an abort frame.
///
/// Any `u32` is representable (a server may send a vendor code); [`AbortCode::meaning`] names the
/// ones CiA 301 defines and says "unknown abort code" for the rest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct AbortCode(pub u32);

/// `(code, meaning)` for every abort code of CiA 301 table 22, in the table's order.
const TABLE: &[(u32, &str)] = &[
    (0x0503_0000, "toggle bit not alternated"),
    (0x0504_0000, "SDO protocol timed out"),
    (0x0504_0001, "client/server command specifier not valid or unknown"),
    (0x0504_0002, "invalid block size (block mode only)"),
    (0x0504_0003, "invalid sequence number (block mode only)"),
    (0x0504_0004, "CRC error (block mode only)"),
    (0x0504_0005, "out of memory"),
    (0x0601_0000, "unsupported access to an object"),
    (0x0601_0001, "attempt to read a write only object"),
    (0x0601_0002, "attempt to write a read only object"),
    (0x0602_0000, "object does not exist in the object dictionary"),
    (0x0604_0041, "object cannot be mapped to the PDO"),
    (0x0604_0042, "PDO length exceeded: the number and length of the objects to be mapped would exceed the PDO length"),
    (0x0604_0043, "general parameter incompatibility reason"),
    (0x0604_0047, "general internal incompatibility in the device"),
    (0x0606_0000, "access failed due to a hardware error"),
    (0x0607_0010, "data type does not match, length of service parameter does not match"),
    (0x0607_0012, "data type does not match, length of service parameter too high"),
    (0x0607_0013, "data type does not match, length of service parameter too low"),
    (0x0609_0011, "sub-index does not exist"),
    (0x0609_0030, "value range of parameter exceeded (only for write access)"),
    (0x0609_0031, "value of parameter written too high (download only)"),
    (0x0609_0032, "value of parameter written too low (download only)"),
    (0x0609_0036, "maximum value is less than minimum value"),
    (0x060A_0023, "resource not available: SDO connection"),
    (0x0800_0000, "general error"),
    (0x0800_0020, "data cannot be transferred or stored to the application"),
    (0x0800_0021, "data cannot be transferred because of local control"),
    (0x0800_0022, "data cannot be transferred because of the present device state"),
    (0x0800_0023, "object dictionary dynamic generation fails or no object dictionary is present"),
    (0x0800_0024, "no data available"),
];

impl AbortCode {
    /// 0x05030000: the toggle bit of a segment did not alternate.
    pub const TOGGLE_NOT_ALTERNATED: Self = Self(0x0503_0000);
    /// 0x05040000: no response within the SDO timeout.
    pub const TIMEOUT: Self = Self(0x0504_0000);
    /// 0x05040001: a command specifier that is not valid here, or unknown (also: block transfer
    /// requested from a server that does not support it).
    pub const INVALID_COMMAND: Self = Self(0x0504_0001);
    /// 0x05040005: the transfer is too large for the receiver.
    pub const OUT_OF_MEMORY: Self = Self(0x0504_0005);
    /// 0x06010000: unsupported access (CANopenNode: a PDO mapping changed while the PDO is valid).
    pub const UNSUPPORTED_ACCESS: Self = Self(0x0601_0000);
    /// 0x06010001: read of a write-only object.
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    /// 0x06010002: write of a read-only or constant object.
    pub const READ_ONLY: Self = Self(0x0601_0002);
    /// 0x06020000: no object at this index.
    pub const NO_OBJECT: Self = Self(0x0602_0000);
    /// 0x06040041: the object cannot be mapped into this PDO.
    pub const NOT_MAPPABLE: Self = Self(0x0604_0041);
    /// 0x06040042: the mapping would exceed the PDO's 64 bits.
    pub const PDO_LENGTH_EXCEEDED: Self = Self(0x0604_0042);
    /// 0x06040043: general parameter incompatibility (e.g. a response for another object).
    pub const PARAMETER_INCOMPATIBLE: Self = Self(0x0604_0043);
    /// 0x06070010: the data length does not match the object's type.
    pub const LENGTH_MISMATCH: Self = Self(0x0607_0010);
    /// 0x06070012: more data than the object's type holds.
    pub const LENGTH_TOO_HIGH: Self = Self(0x0607_0012);
    /// 0x06070013: less data than the object's type holds.
    pub const LENGTH_TOO_LOW: Self = Self(0x0607_0013);
    /// 0x06090011: the index exists, this sub-index does not.
    pub const NO_SUB_INDEX: Self = Self(0x0609_0011);
    /// 0x06090030: the value written is outside the parameter's range.
    pub const VALUE_RANGE: Self = Self(0x0609_0030);
    /// 0x08000000: general error.
    pub const GENERAL: Self = Self(0x0800_0000);
    /// 0x08000022: not in the present device state.
    pub const DEVICE_STATE: Self = Self(0x0800_0022);

    /// The meaning CiA 301 gives the code, or "unknown abort code".
    pub fn meaning(self) -> &'static str {
        TABLE.iter().find(|(c, _)| *c == self.0).map_or("unknown abort code", |(_, m)| m)
    }

    /// Whether CiA 301 defines the code.
    pub fn is_standard(self) -> bool {
        TABLE.iter().any(|(c, _)| *c == self.0)
    }

    /// Every code CiA 301 defines, in the table's order.
    pub fn all() -> impl Iterator<Item = AbortCode> {
        TABLE.iter().map(|(c, _)| AbortCode(*c))
    }
}

impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:08X} {}", self.0, self.meaning())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_print_with_their_cia_301_meaning() {
        assert_eq!(
            AbortCode::VALUE_RANGE.to_string(),
            "0x06090030 value range of parameter exceeded (only for write access)"
        );
        assert_eq!(AbortCode::NO_OBJECT.to_string(), "0x06020000 object does not exist in the object dictionary");
        assert_eq!(AbortCode::UNSUPPORTED_ACCESS.to_string(), "0x06010000 unsupported access to an object");
        assert_eq!(
            AbortCode::DEVICE_STATE.to_string(),
            "0x08000022 data cannot be transferred because of the present device state"
        );
        assert_eq!(AbortCode::TIMEOUT.to_string(), "0x05040000 SDO protocol timed out");
        assert!(AbortCode::NOT_MAPPABLE.to_string().starts_with("0x06040041 object cannot be mapped"));
        assert!(AbortCode::PDO_LENGTH_EXCEEDED.to_string().starts_with("0x06040042 PDO length exceeded"));
        assert_eq!(AbortCode(0x1234_5678).to_string(), "0x12345678 unknown abort code");
        assert!(!AbortCode(0x1234_5678).is_standard());
    }

    #[test]
    fn the_table_has_every_cia_301_code_once() {
        let codes: Vec<u32> = AbortCode::all().map(|c| c.0).collect();
        assert_eq!(codes.len(), 31);
        let mut sorted = codes.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted, codes, "sorted, no duplicates");
        for c in [AbortCode::READ_ONLY, AbortCode::LENGTH_TOO_LOW, AbortCode::NO_SUB_INDEX, AbortCode::OUT_OF_MEMORY] {
            assert!(c.is_standard(), "{c}");
        }
    }
}
