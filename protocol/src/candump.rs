//! candump's log format (`candump -L`): `(1700000000.123456) vcan0 123#DEADBEEF`, one frame a line,
//! as can-utils' canplayer and python-can read it.

use crate::{CanFrame, ProtocolError};

/// One line of a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogEntry {
    /// Seconds since the Unix epoch.
    pub secs: u64,
    /// Microseconds within the second.
    pub micros: u32,
    /// Interface name.
    pub interface: String,
    /// The frame.
    pub frame: CanFrame,
}

/// Formats one line, without the newline.
pub fn format_line(secs: u64, micros: u32, interface: &str, frame: &CanFrame) -> String {
    let mut line = Vec::with_capacity(48);
    // writing into a Vec cannot fail
    let _ = write_line(&mut line, secs, micros, interface, frame);
    line.pop(); // the newline
    String::from_utf8_lossy(&line).into_owned()
}

/// Writes one line with its newline, without allocating (recordings go through this).
pub fn write_line(
    out: &mut impl std::io::Write,
    secs: u64,
    micros: u32,
    interface: &str,
    frame: &CanFrame,
) -> std::io::Result<()> {
    if frame.is_extended() {
        write!(out, "({secs}.{micros:06}) {interface} {:08X}#", frame.id())?;
    } else {
        write!(out, "({secs}.{micros:06}) {interface} {:03X}#", frame.id())?;
    }
    for b in frame.data() {
        write!(out, "{b:02X}")?;
    }
    out.write_all(b"\n")
}

fn bad(reason: impl Into<String>) -> ProtocolError {
    ProtocolError::BadLogLine { reason: reason.into() }
}

/// `from_str_radix` and `parse` take a leading `+`, which candump never writes: only digits
/// of the radix are a number here.
fn digits(s: &str, radix: u32) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_digit(radix))
}

/// Parses one line: 3 hex digits are an 11-bit identifier, 8 a 29-bit one (candump's own rule).
/// Remote and CAN FD frames are reported as errors: the protocol has none.
pub fn parse_line(line: &str) -> Result<LogEntry, ProtocolError> {
    let mut parts = line.split_whitespace();
    let (ts, interface, frame) = match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(t), Some(i), Some(f), None) => (t, i, f),
        _ => return Err(bad("expected `(secs.micros) iface ID#DATA`")),
    };
    let ts =
        ts.strip_prefix('(').and_then(|t| t.strip_suffix(')')).ok_or_else(|| bad("timestamp not in parentheses"))?;
    let (secs, micros) = ts.split_once('.').ok_or_else(|| bad("timestamp without a fraction"))?;
    if !digits(secs, 10) {
        return Err(bad("timestamp seconds not a number"));
    }
    let secs: u64 = secs.parse().map_err(|_| bad("timestamp seconds not a number"))?;
    if micros.len() != 6 || !digits(micros, 10) {
        return Err(bad("timestamp fraction must have 6 digits"));
    }
    let micros: u32 = micros.parse().map_err(|_| bad("timestamp fraction not a number"))?;
    let (id, data) = frame.split_once('#').ok_or_else(|| bad("frame without `#`"))?;
    if data.starts_with('#') || data.starts_with('R') {
        return Err(bad("CAN FD and remote frames are not part of the protocol"));
    }
    let extended = match id.len() {
        3 => false,
        8 => true,
        _ => return Err(bad("an identifier is 3 hex digits (11-bit) or 8 (29-bit)")),
    };
    if !digits(id, 16) {
        return Err(bad("identifier is not hexadecimal"));
    }
    let id = u32::from_str_radix(id, 16).map_err(|_| bad("identifier is not hexadecimal"))?;
    if !(data.is_empty() || digits(data, 16)) {
        return Err(bad("data is not hexadecimal"));
    }
    if data.len() % 2 != 0 || data.len() > 16 {
        return Err(bad("data must be 0 to 8 bytes in hex pairs"));
    }
    let mut bytes = [0u8; 8];
    for (i, pair) in data.as_bytes().chunks(2).enumerate() {
        let s = std::str::from_utf8(pair).map_err(|_| bad("data is not hexadecimal"))?;
        bytes[i] = u8::from_str_radix(s, 16).map_err(|_| bad("data is not hexadecimal"))?;
    }
    let data = &bytes[..data.len() / 2];
    let frame = if extended { CanFrame::new_extended(id, data)? } else { CanFrame::new(id, data)? };
    Ok(LogEntry { secs, micros, interface: interface.to_string(), frame })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_and_parses_candump_lines() {
        let frame = CanFrame::new(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).expect("valid");
        let line = format_line(1_700_000_000, 123_456, "vcan0", &frame);
        assert_eq!(line, "(1700000000.123456) vcan0 123#DEADBEEF");
        let parsed = parse_line(&line).expect("parses");
        assert_eq!(
            (parsed.secs, parsed.micros, parsed.interface.as_str(), parsed.frame),
            (1_700_000_000, 123_456, "vcan0", frame)
        );
        let empty = CanFrame::new(0x7FF, &[]).expect("valid");
        assert_eq!(format_line(0, 5, "can0", &empty), "(0.000005) can0 7FF#");
        let j1939 = CanFrame::new_extended(0x18FE_F100, &[1, 2]).expect("valid");
        assert_eq!(format_line(2, 0, "can0", &j1939), "(2.000000) can0 18FEF100#0102");
        assert_eq!(parse_line("(2.000000) can0 18FEF100#0102").expect("parses").frame, j1939);
        assert_eq!(parse_line("(2.000000) can0 00000101#").expect("parses").frame.standard_id(), None);
        for bad_line in [
            "",
            "(1.000000) vcan0",
            "(1.0) vcan0 123#00",
            "(1.000000) vcan0 1234#00",
            "(1.000000) vcan0 3FFFFFFF#00",
            "(1.000000) vcan0 123#0",
            "(1.000000) vcan0 123##100",
            "(1.000000) vcan0 123#ZZ",
            "(1.000000) vcan0 123#000000000000000000",
            // signs that `from_str_radix` and `parse` would take
            "(1.000000) vcan0 +01#0102",
            "(1.000000) vcan0 101#+1+2",
            "(+1.000000) vcan0 101#01",
            "(1.+00000) vcan0 101#01",
        ] {
            assert!(parse_line(bad_line).is_err(), "{bad_line:?}");
        }
    }
}
