//! The `raw` key's candump text as a JSON message of its own: [`CanFrame`], its JSON Schema
//! ([`CanFrame::json_schema`], schema name [`CAN_FRAME_SCHEMA`]) and the parser of one line of
//! `candump -L` text ([`CanFrame::parse_candump`]).

use std::fmt::Write;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The MCAP schema name of the raw frames' channel.
pub const CAN_FRAME_SCHEMA: &str = "ehps.can_frame";

/// One classic CAN data frame as the gateway saw it on the bus (the `raw` key's candump line,
/// decoded). The message of the recording's `ehps/<rig>/raw` channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "CanFrame")]
pub struct CanFrame {
    /// Time stamp of the frame on the candump line, Unix time in s (microsecond resolution).
    pub t_s: f64,
    /// The CAN interface the gateway read the frame from (`vcan0`, `can0`, `inproc`, …).
    pub interface: String,
    /// The identifier (11-bit, or 29-bit when `extended`), as a number (no unit).
    #[schemars(range(max = 0x1FFF_FFFF))]
    pub id: u32,
    /// The identifier is a 29-bit (extended) one: 8 hex digits on the candump line, not 3.
    pub extended: bool,
    /// Data length code: the number of data bytes, 0..=8 (bytes).
    #[schemars(range(max = 8))]
    pub dlc: u8,
    /// The data bytes, first byte on the wire first.
    #[schemars(length(max = 8))]
    pub data: Vec<u8>,
    /// The same bytes as upper-case hex, as on the candump line (`0011223344556677`).
    #[schemars(pattern(r"^([0-9A-F]{2}){0,8}$"))]
    pub hex: String,
}

/// Why a candump line is not a classic CAN data frame (see [`CanFrame::parse_candump`]): the
/// reason [`ehps_protocol::candump::parse_line`] gives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NotACandumpLine(pub String);

impl std::fmt::Display for NotACandumpLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "not a candump line: {}", self.0)
    }
}

impl std::error::Error for NotACandumpLine {}

impl CanFrame {
    /// Reads one line of `candump -L` text, `(secs.micros) iface ID#DATA`, with the protocol's
    /// parser ([`ehps_protocol::candump::parse_line`], the one that `controller replay` and the
    /// gateway's own recordings use: six fraction digits, a 3-digit (11-bit) or 8-digit (29-bit)
    /// hex identifier, up to 8 data bytes); a trailing newline is ignored. Returns the frame and
    /// its time stamp in ns of Unix time (exact, from the digits, not through `t_s`'s f64).
    /// Remote frames (`ID#R`) and CAN FD (`ID##…`) are not accepted: the gateway publishes
    /// neither.
    pub fn parse_candump(line: &str) -> Result<(CanFrame, u64), NotACandumpLine> {
        let line = line.trim_end_matches(['\n', '\r']);
        let entry = ehps_protocol::candump::parse_line(line).map_err(|e| match e {
            ehps_protocol::ProtocolError::BadLogLine { reason } => NotACandumpLine(reason),
            e => NotACandumpLine(e.to_string()),
        })?;
        let frac_ns = u64::from(entry.micros) * 1000;
        let stamp_ns = entry
            .secs
            .checked_mul(1_000_000_000)
            .and_then(|ns| ns.checked_add(frac_ns))
            .ok_or_else(|| NotACandumpLine("time stamp beyond u64 ns".into()))?;
        let data = entry.frame.data().to_vec();
        let mut hex = String::with_capacity(2 * data.len());
        for b in &data {
            // writing into a String cannot fail
            let _ = write!(hex, "{b:02X}");
        }
        let frame = CanFrame {
            t_s: entry.secs as f64 + frac_ns as f64 * 1e-9,
            interface: entry.interface,
            id: entry.frame.id(),
            extended: entry.frame.is_extended(),
            dlc: data.len() as u8,
            hex,
            data,
        };
        Ok((frame, stamp_ns))
    }

    /// The JSON Schema (draft 2020-12) of [`CanFrame`], as written into the recording (checked
    /// in as `gateway/recorder/schema/can_frame.json`).
    pub fn json_schema() -> schemars::Schema {
        schemars::schema_for!(CanFrame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_standard_and_an_extended_frame() {
        let (f, ns) = CanFrame::parse_candump("(1797226637.307213) vcan0 101#0011223344556677\n").unwrap();
        assert_eq!(ns, 1_797_226_637_307_213_000);
        assert_eq!((f.interface.as_str(), f.id, f.extended, f.dlc), ("vcan0", 0x101, false, 8));
        assert_eq!(f.data, [0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]);
        assert_eq!(f.hex, "0011223344556677");
        assert!((f.t_s - 1_797_226_637.307_213).abs() < 1e-6);
        let (f, ns) = CanFrame::parse_candump("(1.500000) inproc 1FFFFFFF#").unwrap();
        assert_eq!(ns, 1_500_000_000);
        assert_eq!((f.id, f.extended, f.dlc, f.data.len()), (0x1FFF_FFFF, true, 0, 0));
    }

    #[test]
    fn what_is_not_a_classic_data_frame_is_refused() {
        for line in [
            "",
            "101#00",
            "(1.000000) vcan0",
            "(1.000000) vcan0 101#0",
            "(1.000000) vcan0 800#00",
            "(1.000000) vcan0 20000000#00",
            "(1.000000) vcan0 1010#00",
            "(1.000000) vcan0 101#R",
            "(1.000000) vcan0 101##100",
            "(1.000000) vcan0 101#001122334455667788",
            "(1.0000000000) vcan0 101#00",
            // the protocol's rule: six fraction digits, as candump writes
            "(1.5) vcan0 101#00",
            "(1.000000000) vcan0 101#00",
            "(x.000000) vcan0 101#00",
            "(1.000000) vcan0 101#0G",
            "(+1.000000) vcan0 101#00",
            "(1.000000) vcan0 +01#00",
            "(1.000000) vcan0 +0000101#00",
        ] {
            assert!(CanFrame::parse_candump(line).is_err(), "{line:?}");
        }
    }
}
