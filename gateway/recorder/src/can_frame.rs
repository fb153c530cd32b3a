//! The `raw` key's candump text as a JSON message of its own: [`CanFrame`], its JSON Schema
//! ([`CanFrame::json_schema`], schema name [`CAN_FRAME_SCHEMA`]) and the parser of one line of
//! `candump -L` text ([`CanFrame::parse_candump`]).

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

/// Why a candump line is not a classic CAN data frame (see [`CanFrame::parse_candump`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NotACandumpLine(pub &'static str);

impl std::fmt::Display for NotACandumpLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "not a candump line: {}", self.0)
    }
}

impl std::error::Error for NotACandumpLine {}

fn hex_nibble(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'A'..=b'F' => Some(c - b'A' + 10),
        b'a'..=b'f' => Some(c - b'a' + 10),
        _ => None,
    }
}

impl CanFrame {
    /// Reads one line of `candump -L` text, `(secs.frac) iface ID#DATA`: a 3-digit (11-bit,
    /// ≤ 0x7FF) or 8-digit (29-bit) hex identifier and up to 8 data bytes in hex; a trailing
    /// newline is ignored. Returns the frame and its time stamp in ns of Unix time (exact, from
    /// the digits, not through `t_s`'s f64). Remote frames (`ID#R`) and CAN FD (`ID##…`) are
    /// not accepted: the gateway publishes neither.
    pub fn parse_candump(line: &str) -> Result<(CanFrame, u64), NotACandumpLine> {
        let line = line.trim_end_matches(['\n', '\r']);
        let rest = line.strip_prefix('(').ok_or(NotACandumpLine("no '(' before the time stamp"))?;
        let (stamp, rest) = rest.split_once(") ").ok_or(NotACandumpLine("no ') ' after the time stamp"))?;
        let (secs, frac) = stamp.split_once('.').ok_or(NotACandumpLine("no '.' in the time stamp"))?;
        // `parse` and `from_str_radix` take a leading `+`, which candump never writes
        if secs.is_empty() || !secs.bytes().all(|b| b.is_ascii_digit()) {
            return Err(NotACandumpLine("time stamp seconds"));
        }
        let secs: u64 = secs.parse().map_err(|_| NotACandumpLine("time stamp seconds"))?;
        if frac.is_empty() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
            return Err(NotACandumpLine("time stamp fraction: 1 to 9 digits"));
        }
        let frac_ns: u64 =
            frac.parse::<u64>().map_err(|_| NotACandumpLine("time stamp fraction"))? * 10u64.pow(9 - frac.len() as u32);
        let stamp_ns = secs
            .checked_mul(1_000_000_000)
            .and_then(|ns| ns.checked_add(frac_ns))
            .ok_or(NotACandumpLine("time stamp beyond u64 ns"))?;
        let (interface, frame) = rest.split_once(' ').ok_or(NotACandumpLine("no frame after the interface"))?;
        if interface.is_empty() || frame.contains(' ') {
            return Err(NotACandumpLine("expected `iface ID#DATA`"));
        }
        let (id_text, data_text) = frame.split_once('#').ok_or(NotACandumpLine("no '#' in the frame"))?;
        let extended = match id_text.len() {
            3 => false,
            8 => true,
            _ => return Err(NotACandumpLine("identifier: 3 or 8 hex digits")),
        };
        if !id_text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(NotACandumpLine("identifier is not hex"));
        }
        let id = u32::from_str_radix(id_text, 16).map_err(|_| NotACandumpLine("identifier is not hex"))?;
        if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
            return Err(NotACandumpLine("identifier out of range"));
        }
        let bytes = data_text.as_bytes();
        if bytes.len() % 2 != 0 || bytes.len() > 16 {
            return Err(NotACandumpLine("data: up to 8 bytes as pairs of hex digits"));
        }
        let data = bytes
            .chunks(2)
            .map(|pair| Some((hex_nibble(pair[0])? << 4) | hex_nibble(pair[1])?))
            .collect::<Option<Vec<u8>>>()
            .ok_or(NotACandumpLine("data is not hex"))?;
        let frame = CanFrame {
            t_s: secs as f64 + frac_ns as f64 * 1e-9,
            interface: interface.to_string(),
            id,
            extended,
            dlc: data.len() as u8,
            hex: data_text.to_ascii_uppercase(),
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
        let (f, _) = CanFrame::parse_candump("(1.5) inproc 1FFFFFFF#").unwrap();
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
