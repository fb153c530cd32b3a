//! The protocol crate's one error type.

/// Everything that can go wrong when building, encoding, decoding or checking a frame.
///
/// Decoding never panics: every malformed input maps to one of these variants, so a receiver can
/// count frames by kind of fault (see [`crate::FrameClass`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    /// The identifier does not fit in 11 bits (classic CAN base frame format).
    #[error("CAN ID 0x{id:X} does not fit in 11 bits (max 0x7FF)")]
    InvalidId {
        /// The identifier given.
        id: u32,
    },
    /// More than 8 data bytes were given for a classic CAN frame.
    #[error("a classic CAN frame carries at most 8 data bytes, got {len}")]
    FrameTooLong {
        /// The length given.
        len: usize,
    },
    /// The frame's identifier is not one of the protocol's messages (under the configured IDs;
    /// an extended frame never is).
    #[error("unknown CAN ID 0x{id:03X}")]
    UnknownId {
        /// The identifier received (11 or 29 bits).
        id: u32,
    },
    /// The data length code does not match the message's length.
    #[error("{message}: wrong length {got} bytes, expected {expected}")]
    WrongLength {
        /// Message name as in the DBC.
        message: &'static str,
        /// The message's length.
        expected: u8,
        /// The frame's length.
        got: u8,
    },
    /// The E2E CRC in byte 0 does not match the one computed over payload and data ID.
    #[error("{message}: bad CRC 0x{received:02X}, computed 0x{computed:02X}")]
    BadCrc {
        /// Message name as in the DBC.
        message: &'static str,
        /// CRC carried by the frame.
        received: u8,
        /// CRC computed by the receiver.
        computed: u8,
    },
    /// The counter equals the last accepted frame's (AUTOSAR's REPEATED: no new data): the
    /// sender is stuck or the frame is a copy.
    #[error("{message}: counter {counter} repeated (no new data)")]
    RepeatedCounter {
        /// Message name as in the DBC.
        message: &'static str,
        /// The repeated counter value.
        counter: u8,
    },
    /// The counter jumped by more than the receiver's `max_delta_counter` since the last accepted
    /// frame (AUTOSAR's WRONGSEQUENCE): too many frames lost, or a stale or replayed frame. The
    /// frame is not used and the receiver's history stays as it was.
    #[error("{message}: counter {counter} after {previous} jumps by more than {max_delta_counter} (wrong sequence)")]
    WrongSequence {
        /// Message name as in the DBC.
        message: &'static str,
        /// The counter of the last accepted frame.
        previous: u8,
        /// The counter received.
        counter: u8,
        /// The largest jump the receiver accepts.
        max_delta_counter: u8,
    },
    /// An E2E receiver configuration outside what profile 2 allows.
    #[error("e2e.max_delta_counter = {max_delta_counter} is outside 1..=15")]
    BadE2eConfig {
        /// The value given.
        max_delta_counter: u8,
    },
    /// A signal's physical value lies outside its declared range (on decode), or cannot be
    /// represented (on encode).
    #[error("{message}.{signal} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Message name as in the DBC.
        message: &'static str,
        /// Signal name as in the DBC.
        signal: &'static str,
        /// The offending physical value (NaN when the input was not a finite number).
        value: f64,
        /// Lowest allowed physical value.
        min: f64,
        /// Highest allowed physical value.
        max: f64,
    },
    /// A configuration of CAN IDs maps two messages onto one identifier.
    #[error("CAN ID 0x{id:03X} is configured for both {first} and {second}")]
    DuplicateId {
        /// The shared identifier.
        id: u16,
        /// One message using it.
        first: &'static str,
        /// The other message using it.
        second: &'static str,
    },
    /// A candump log line could not be parsed (the caller, which reads the file, names the line).
    #[error("not a candump log line: {reason}")]
    BadLogLine {
        /// What is wrong with it.
        reason: String,
    },
}
