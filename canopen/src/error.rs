//! The crate's one error type.

use std::fmt;

use ehps_protocol::ProtocolError;

use crate::cia402::{mode_name, DriveState};
use crate::master::TripCause;
use crate::sdo::AbortCode;

/// Which side of an SDO transfer aborted it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortedBy {
    /// The server (the drive) sent the abort frame.
    Server,
    /// This client sent it: a timeout, a toggle error, an unexpected response.
    Client,
}

impl fmt::Display for AbortedBy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AbortedBy::Server => "the server",
            AbortedBy::Client => "this client",
        })
    }
}

/// Everything that can go wrong in the CANopen layer. Messages name the object as `0x6060:00`
/// and an SDO abort code with its CiA 301 meaning.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CanopenError {
    /// A node-id outside CiA 301's 1..=127.
    #[error("node-id {node_id} is outside 1..=127")]
    InvalidNodeId {
        /// The node-id given.
        node_id: u8,
    },
    /// A PDO number outside 1..=4 (the predefined connection set's).
    #[error("PDO number {number} is outside 1..=4")]
    InvalidPdoNumber {
        /// The number given.
        number: u8,
    },
    /// An SDO transfer ended in an abort frame.
    #[error("SDO 0x{index:04X}:{sub:02X} on node {node} aborted by {by}: {code}")]
    SdoAborted {
        /// The server's node-id.
        node: u8,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The abort code.
        code: AbortCode,
        /// Who sent the abort.
        by: AbortedBy,
    },
    /// A transfer was requested while another one is in progress (one at a time, CiA 301 §7.2.4.3).
    #[error("SDO 0x{index:04X}:{sub:02X} on node {node} refused: 0x{busy_index:04X}:{busy_sub:02X} is in progress")]
    SdoBusy {
        /// The server's node-id.
        node: u8,
        /// Object requested.
        index: u16,
        /// Sub-index requested.
        sub: u8,
        /// Object of the transfer in progress.
        busy_index: u16,
        /// Its sub-index.
        busy_sub: u8,
    },
    /// A frame whose length does not fit its CANopen service.
    #[error("{what} frame 0x{id:03X} with {len} data bytes, expected {expected}")]
    MalformedFrame {
        /// The service (EMCY, NMT, heartbeat, SYNC, TPDO …).
        what: &'static str,
        /// Its COB-ID.
        id: u32,
        /// Its data length.
        len: usize,
        /// What the service carries.
        expected: &'static str,
    },
    /// A frame could not be built (a COB-ID beyond 11 bits, from a PDO's configuration).
    #[error("CAN frame: {0}")]
    Frame(#[from] ProtocolError),
    /// A PDO mapping that breaks CiA 301's rules (at most 8 entries, 64 bits, whole bytes here).
    #[error("PDO mapping: {reason} ({code})")]
    PdoMapping {
        /// What is wrong.
        reason: String,
        /// The abort code a device answers the same mapping with.
        code: AbortCode,
    },
    /// PDO data whose length does not match its mapping.
    #[error("PDO data of {got} bytes for a mapping of {expected} bytes")]
    PdoLength {
        /// Bytes the mapping needs.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// A value that does not fit the bits of its mapping entry.
    #[error("value {value:#X} does not fit the {bits} bits of 0x{index:04X}:{sub:02X}")]
    ValueTooWide {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Bits of the entry.
        bits: u8,
        /// The raw value.
        value: u64,
    },
    /// An uploaded object whose size is not its type's.
    #[error("0x{index:04X}:{sub:02X} returned {got} bytes, expected {expected}")]
    UnexpectedSize {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// 0x1000 does not describe a CiA 402 drive.
    #[error("0x1000:00 device type is 0x{found:08X}: low word 0x{:04X} is not 0x0192 (CiA 402 drive)", found & 0xFFFF)]
    NotADrive {
        /// The device type read.
        found: u32,
    },
    /// 0x6502 lacks the bit of the configured mode (CiA 402: bit mode − 1).
    #[error("0x6502:00 supported drive modes = 0x{supported:08X} lacks bit {} for mode {mode} ({})", mode - 1, mode_name(*mode))]
    ModeNotSupported {
        /// The mode configured.
        mode: i8,
        /// The modes the drive reports.
        supported: u32,
    },
    /// 0x6061 does not show the mode just written to 0x6060.
    #[error("0x6061:00 modes of operation display shows {displayed} ({}) after 0x6060:00 = {requested} ({})", mode_name(*displayed), mode_name(*requested))]
    ModeNotApplied {
        /// The mode written.
        requested: i8,
        /// The mode displayed.
        displayed: i8,
    },
    /// No boot-up frame from the drive within the boot timeout.
    #[error("no boot-up frame (0x{:03X} = 00) from node {node} within {} s", 0x700 + u32::from(*node), *timeout_us as f64 / 1e6)]
    BootUpTimeout {
        /// The drive's node-id.
        node: u8,
        /// How long the master waited, µs.
        timeout_us: u64,
    },
    /// The drive sent a boot-up frame during the start-up: it reset and lost what was written.
    #[error("node {node} sent a boot-up frame (0x{:03X} = 00) during the start-up: it reset", 0x700 + u32::from(*node))]
    RebootedDuringStartup {
        /// The drive's node-id.
        node: u8,
    },
    /// The drive's heartbeat stopped during the start-up.
    #[error("heartbeat of node {node} lost (no 0x{:03X} within {} s)", 0x700 + u32::from(*node), *timeout_us as f64 / 1e6)]
    HeartbeatLost {
        /// The drive's node-id.
        node: u8,
        /// The consumer timeout, µs.
        timeout_us: u64,
    },
    /// A CiA 402 transition did not happen within its timeout and retries.
    #[error("CiA 402 transition from {} with controlword 0x{controlword:04X}: statusword {} after {tries} tries", state_name(*from), statusword_text(*statusword))]
    TransitionTimeout {
        /// The state it started from (`None`: no statusword received yet).
        from: Option<DriveState>,
        /// The controlword sent.
        controlword: u16,
        /// The last statusword received.
        statusword: Option<u16>,
        /// Attempts made.
        tries: u32,
    },
    /// A start-up step failed.
    #[error("start-up step '{step}' failed: {source}")]
    Startup {
        /// The step's name (it names the object).
        step: String,
        /// Why.
        source: Box<CanopenError>,
    },
    /// The configuration is invalid.
    #[error("drive configuration: {0}")]
    Config(String),
    /// An action that needs the master in another phase.
    #[error("cannot {action} while the master is {phase}")]
    WrongPhase {
        /// What was asked.
        action: &'static str,
        /// The master's phase.
        phase: &'static str,
    },
    /// `enable` on a tripped master: the trip has to be acknowledged first.
    #[error("the master is tripped ({cause}): call fault_reset before enable")]
    Tripped {
        /// The latched trip.
        cause: TripCause,
    },
    /// A target that is not a number.
    #[error("target velocity {value} rad/s is not a finite number")]
    InvalidTarget {
        /// The target given.
        value: f64,
    },
}

fn state_name(state: Option<DriveState>) -> String {
    state.map_or_else(|| "no statusword yet".to_string(), |s| s.to_string())
}

fn statusword_text(statusword: Option<u16>) -> String {
    statusword.map_or_else(|| "never received".to_string(), |s| format!("0x{s:04X}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_object_and_the_abort_code() {
        let e = CanopenError::SdoAborted {
            node: 4,
            index: 0x6060,
            sub: 0,
            code: AbortCode::VALUE_RANGE,
            by: AbortedBy::Server,
        };
        assert_eq!(
            e.to_string(),
            "SDO 0x6060:00 on node 4 aborted by the server: 0x06090030 value range of parameter exceeded (only for write access)"
        );
        let step = CanopenError::Startup { step: "write 0x6060:00 modes of operation = 9".into(), source: Box::new(e) };
        assert!(step
            .to_string()
            .starts_with("start-up step 'write 0x6060:00 modes of operation = 9' failed: SDO 0x6060:00"));
        assert_eq!(
            CanopenError::ModeNotSupported { mode: 9, supported: 0x4 }.to_string(),
            "0x6502:00 supported drive modes = 0x00000004 lacks bit 8 for mode 9 (cyclic synchronous velocity)"
        );
        assert_eq!(
            CanopenError::NotADrive { found: 0x0002_0191 }.to_string(),
            "0x1000:00 device type is 0x00020191: low word 0x0191 is not 0x0192 (CiA 402 drive)"
        );
        assert_eq!(
            CanopenError::BootUpTimeout { node: 4, timeout_us: 5_000_000 }.to_string(),
            "no boot-up frame (0x704 = 00) from node 4 within 5 s"
        );
    }
}
