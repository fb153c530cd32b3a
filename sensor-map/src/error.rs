//! The crate's one error type: everything wrong with a map, its DBC, or the combination.

use std::path::PathBuf;

use crate::Role;

/// Why a sensor map could not be built (or, for [`SensorMapError::Frame`], a frame not encoded).
///
/// Every variant names what is wrong (role, message, signal, unit, file) so that the message alone
/// tells the user what to fix; the binaries exit with code 2 on any of them.
#[derive(Debug, thiserror::Error)]
pub enum SensorMapError {
    /// The map file or its DBC could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The map is not valid TOML, misses a key, has a value of the wrong type, or has a key it
    /// does not know (every table denies unknown keys).
    #[error("sensor map {origin}: {reason}")]
    MapSyntax {
        /// The map file (or the origin given to [`crate::SensorMap::parse`]).
        origin: String,
        /// The TOML parser's message, with line and column.
        reason: String,
    },
    /// The DBC does not parse.
    #[error("DBC {dbc} does not parse: {reason}")]
    DbcSyntax {
        /// The DBC file, as the map names it or as resolved.
        dbc: String,
        /// The DBC parser's message.
        reason: String,
    },
    /// A message the map names is not in the DBC.
    #[error("{context}: message {message:?} is not in DBC {dbc}")]
    UnknownMessage {
        /// Where the map names it (`position`, `p1`, `p2` or `messages.<Name>`).
        context: String,
        /// The message name.
        message: String,
        /// The DBC file.
        dbc: String,
    },
    /// Two messages of the DBC have the name the map uses.
    #[error("message {message:?} is defined more than once in DBC {dbc}")]
    AmbiguousMessage {
        /// The message name.
        message: String,
        /// The DBC file.
        dbc: String,
    },
    /// A signal the map names is not in its message.
    #[error("{context}: signal {signal:?} is not in message {message} of DBC {dbc}")]
    UnknownSignal {
        /// Where the map names it (a role, or `messages.<Name>.e2e.crc_signal` / `counter_signal`).
        context: String,
        /// The message.
        message: String,
        /// The signal name.
        signal: String,
        /// The DBC file.
        dbc: String,
    },
    /// A signal the map uses is multiplexed (or a multiplexor): not supported.
    #[error(
        "{context}: signal {message}.{signal} is multiplexed ({indicator}); multiplexed signals are not supported"
    )]
    Multiplexed {
        /// Where the map names it.
        context: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The DBC multiplex indicator (`M`, `m3`, `m3M`, or `extended multiplexing`).
        indicator: String,
    },
    /// A signal the map uses cannot be read as described (outside the frame, a float of the wrong
    /// size, factor 0, ...).
    #[error("{context}: signal {message}.{signal}: {reason}")]
    UnsupportedSignal {
        /// Where the map names it.
        context: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A message the map uses cannot travel on classic CAN as described (more than 8 bytes).
    #[error("message {message}: {reason}")]
    UnsupportedMessage {
        /// The message.
        message: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An identifier that is not a valid 11-bit or 29-bit CAN identifier, or is used twice.
    #[error("message {message}: {reason}")]
    BadId {
        /// The message.
        message: String,
        /// What is wrong with the identifier.
        reason: String,
    },
    /// A role's signal has a unit this crate does not convert to SI, and the role gives no
    /// `scale`.
    #[error(
        "{role} ({message}.{signal}): unit {unit:?} is not a {kind} unit this map converts ({known}); \
         give `scale` (SI = physical * scale + offset)"
    )]
    UnitNotConvertible {
        /// The role.
        role: Role,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The unit string of the DBC (may be empty).
        unit: String,
        /// `length` or `pressure`.
        kind: &'static str,
        /// The units that do convert.
        known: &'static str,
    },
    /// A role's `scale` or `offset` is not a finite number, or `scale` is 0.
    #[error("{role}: {key} = {value} must be a finite number{extra}")]
    BadScale {
        /// The role.
        role: Role,
        /// `scale` or `offset`.
        key: &'static str,
        /// The value given.
        value: f64,
        /// `" other than 0"` for a zero scale, else empty.
        extra: &'static str,
    },
    /// Two roles (or a role and the E2E CRC or counter) use the same signal.
    #[error("signal {message}.{signal} is used twice: by {first} and by {second}")]
    DuplicateSignal {
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// The first user (a role, `CRC` or `counter`).
        first: String,
        /// The second user.
        second: String,
    },
    /// A `[messages.<Name>]` table for a message that no role uses.
    #[error("[messages.{message}] configures a message that no role (position, p1, p2) uses")]
    UnusedMessage {
        /// The message.
        message: String,
    },
    /// An E2E profile other than `autosar_p02`.
    #[error("[messages.{message}.e2e]: profile {profile:?} is not supported (only \"autosar_p02\")")]
    UnknownE2eProfile {
        /// The message.
        message: String,
        /// The profile given.
        profile: String,
    },
    /// The E2E signals do not sit where AUTOSAR profile 2 puts them, or a role's signal overlaps
    /// them.
    #[error("[messages.{message}.e2e]: {reason}")]
    E2eLayout {
        /// The message.
        message: String,
        /// What is wrong.
        reason: String,
    },
    /// The data ID list is missing, has not 16 entries, or an entry is not a byte.
    #[error("[messages.{message}.e2e]: bad data ID list: {reason}")]
    BadDataIdList {
        /// The message.
        message: String,
        /// What is wrong.
        reason: String,
    },
    /// `max_delta_counter` outside 1..=15.
    #[error("[messages.{message}.e2e]: max_delta_counter = {value} is outside 1..=15")]
    BadMaxDeltaCounter {
        /// The message.
        message: String,
        /// The value given.
        value: i64,
    },
    /// `timeout_s` not a finite number in (0, 3600] s or below 1 µs.
    #[error("[messages.{message}]: timeout_s = {value} must be a number of seconds in [1e-6, 3600]")]
    BadTimeout {
        /// The message.
        message: String,
        /// The value given.
        value: f64,
    },
    /// A frame could not be built (only for an identifier or length the map let through, which
    /// its checks prevent).
    #[error("message {message}: {source}")]
    Frame {
        /// The message.
        message: String,
        /// The protocol's error.
        source: ehps_protocol::ProtocolError,
    },
}
