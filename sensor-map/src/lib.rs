//! The user's own sensor frames, described by the user's DBC, as the controller's
//! [`ehps_protocol::Sensors`] — and back.
//!
//! What it does: reads a small TOML *sensor map* that names, for each of the three roles
//! (`position`, `p1`, `p2`), a message and signal of a DBC file; parses that DBC at run time;
//! decodes the signals (Intel and Motorola byte order, signed, unsigned, IEEE float32/float64,
//! factor and offset, the DBC's `[min|max]`, 11- and 29-bit identifiers), converts them to SI
//! (m; Pa **absolute**) and checks AUTOSAR E2E profile 2 (CRC, counter sequence) with the same
//! rules and [`ehps_protocol::FrameClass`]es as [`ehps_protocol::E2eReceiver`]
//! ([`SensorDecoder`]); assembles a complete [`SensorSample`] from one or several messages;
//! reports per-message timeouts; and encodes [`ehps_protocol::Sensors`] into the same frames for
//! the plant emulator ([`SensorEncoder`]). The native protocol is one such map
//! ([`SensorMap::native`]).
//!
//! What it does not: open sockets, read clocks (time is passed in, in µs) or files other than in
//! [`SensorMap::load`]; decode multiplexed signals (refused when a role uses one); E2E profiles
//! other than 2; CAN FD (messages over 8 bytes are refused); signals the map does not name (the
//! encoder sends them as 0). Wiring the map into the controller, plant and gateway is theirs.
//!
//! # The map file
//!
//! ```toml
//! dbc = "sensors.dbc"        # relative to the map file
//!
//! [position]
//! message = "RigSensors"
//! signal = "CylPosition"
//! [p1]
//! message = "RigSensors"
//! signal = "PressureA"
//! [p2]
//! message = "RigSensors"
//! signal = "PressureB"
//! # offset = 1.01325e5      # optional: SI = physical * scale + offset
//! # scale = 1e5             # optional: replaces the unit's factor
//!
//! [messages.RigSensors]      # optional, per message
//! timeout_s = 0.01
//! [messages.RigSensors.e2e]
//! profile = "autosar_p02"
//! crc_signal = "CRC"         # must be byte 0
//! counter_signal = "Counter" # must be the low nibble of byte 1
//! # data_id_list = [0x40, 0x46, ...] # 16 bytes; default: the DBC's BA_ "E2EDataIDList"
//! # max_delta_counter = 3
//! ```
//!
//! Units come from the DBC: position `m`, `mm`, `um`/`µm`; pressure `Pa`, `kPa`, `MPa`, `bar`,
//! `mbar`, `psi`. Any other unit (or none) needs `scale`. **The controller wants absolute
//! pressures**: a gauge sensor (0 at ambient) needs `offset = 1.01325e5` (Pa).
//! Every table denies unknown keys; every mistake is one [`SensorMapError`] naming it.
//!
//! # Why can-dbc
//!
//! The DBC is parsed with [`can_dbc`] 9 (the maintained parser of the oxibus project, a pest
//! grammar): it gives every field this crate needs — byte order, sign, `SIG_VALTYPE_`, factor,
//! offset, min/max, unit, multiplex indicators, `SG_MUL_VAL_`, and message attributes
//! (`E2EDataIDList`); it is used without default features (no serde, no encoding_rs: a DBC that
//! is not UTF-8 is read one character per byte, which gets cp1252's `µ` right). `can_decode` is a
//! wrapper over can-dbc that decodes a frame to a name → value map; it was not taken: it has no
//! range check, no access to attributes and no E2E, builds a `HashMap` of `String`s per frame, and
//! its 0.3-era source (later releases not re-checked) keys messages by number without the
//! extended flag (a standard and an extended frame of one number collide) and walks Motorola bits
//! in a linear order its own comment doubts.
//! The bit layout here is a shift and a mask on one 64-bit word (see the `layout` module's
//! notes), checked against cantools for both byte orders (the golden files and
//! `tests/python/test_sensor_map.py`). One can-dbc quirk is worked around: it keeps only 16 bits
//! of a standard identifier, so the map reads the `BO_` identifiers as written and refuses one
//! above 0x7FF without bit 31.
//!
//! # Example
//!
//! ```
//! use ehps_protocol::{CanFrame, E2eSender, CanIds, Message, Sensors};
//! use ehps_sensor_map::SensorMap;
//!
//! let map = SensorMap::native();
//! let mut decoder = map.decoder();
//! let sensors = Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 };
//! let frame = E2eSender::new(CanIds::default()).encode(&Message::Sensors(sensors))?;
//! assert!(decoder.on_frame(1_000, &frame).expect("a Sensors frame").is_ok());
//! assert_eq!(decoder.take_sample().expect("complete").sensors, sensors);
//! let other = CanFrame::new_extended(0x101, frame.data())?; // not the same message
//! assert!(decoder.on_frame(2_000, &other).is_none());
//! # Ok::<(), ehps_protocol::ProtocolError>(())
//! ```
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod decoder;
mod encoder;
mod error;
mod layout;
mod map;
pub mod units;

pub use decoder::{Decoded, Rejected, Roles, SensorDecoder, SensorSample, Timeout, Update};
pub use encoder::SensorEncoder;
pub use error::SensorMapError;
pub use map::{
    E2eInfo, MessageInfo, RoleBinding, SensorMap, DATA_ID_LIST_ATTRIBUTE, DEFAULT_MAX_DELTA_COUNTER, PROFILE_P02,
};

/// What a signal measures for the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// Piston position, m (`Sensors::x_m`).
    Position,
    /// Bore-side (chamber 1) pressure, Pa absolute (`Sensors::p1_pa`).
    P1,
    /// Rod-side (chamber 2) pressure, Pa absolute (`Sensors::p2_pa`).
    P2,
}

impl Role {
    /// Every role, in the map file's order.
    pub const ALL: [Role; 3] = [Role::Position, Role::P1, Role::P2];

    /// The map file's table name: `position`, `p1`, `p2`.
    pub fn name(self) -> &'static str {
        match self {
            Role::Position => "position",
            Role::P1 => "p1",
            Role::P2 => "p2",
        }
    }

    /// Position in [`Role::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
