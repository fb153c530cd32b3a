//! The message catalogue: every message's identifier, length, sender and signals. The codec, the
//! range checks, the bus-load figures and `ehps.dbc` are all derived from these tables.

use crate::e2e::DataIdList;
use crate::signal::{RawKind, SignalSpec};

/// Bits of `Status.FaultCode`.
pub mod fault {
    /// No valid `Sensors` frame for the watchdog's number of periods (controller).
    pub const SENSORS_TIMEOUT: u16 = 1 << 0;
    /// No valid `PumpCommand` frame for the watchdog's number of periods (plant).
    pub const COMMAND_TIMEOUT: u16 = 1 << 1;
    /// The CAN interface reported an error (missing, down, bus-off, buffer full).
    pub const BUS_ERROR: u16 = 1 << 2;
    /// A control period overran its deadline.
    pub const OVERRUN: u16 = 1 << 3;
    /// Invalid frames (CRC, counter, length, range) were received since the last status.
    pub const INVALID_FRAMES: u16 = 1 << 4;

    /// Every bit with its snake_case name, as telemetry and logs show it (the `FaultCode`
    /// signal's DBC comment lists the same, which a test checks).
    pub const ALL: [(u16, &str); 5] = [
        (SENSORS_TIMEOUT, "sensors_timeout"),
        (COMMAND_TIMEOUT, "command_timeout"),
        (BUS_ERROR, "bus_error"),
        (OVERRUN, "overrun"),
        (INVALID_FRAMES, "invalid_frames"),
    ];

    /// The names of the bits set in `code`.
    pub fn names(code: u16) -> impl Iterator<Item = &'static str> {
        ALL.into_iter().filter(move |(bit, _)| code & bit != 0).map(|(_, name)| name)
    }
}

/// Node numbers carried in `Status.Node`.
pub mod node {
    /// The plant emulator (or the real pump driver's gateway).
    pub const PLANT: u8 = 1;
    /// The controller.
    pub const CONTROLLER: u8 = 2;
}

/// Static description of one message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageSpec {
    /// Name as in the DBC file.
    pub name: &'static str,
    /// Identifier used unless configured otherwise.
    pub default_id: u16,
    /// Data length in bytes.
    pub dlc: u8,
    /// Transmitting node, as in the DBC's `BU_` list.
    pub sender: &'static str,
    /// Receiving nodes.
    pub receivers: &'static [&'static str],
    /// Nominal cycle time in milliseconds at the default rates (0: event-driven).
    pub cycle_time_ms: u32,
    /// E2E profile 2 data ID list of protected messages (`DataIDList[Counter]`): CRC in byte 0,
    /// counter in the low nibble of byte 1. See [`crate::e2e`] and [`DATA_ID_LISTS`].
    pub e2e_data_id_list: Option<DataIdList>,
    /// Signals, in bit order.
    pub signals: &'static [SignalSpec],
    /// Human description, copied into the DBC.
    pub comment: &'static str,
}

impl MessageSpec {
    /// The signal with this DBC name.
    pub fn signal(&self, name: &str) -> Option<&'static SignalSpec> {
        self.signals.iter().find(|s| s.name == name)
    }
}

const fn uint(
    name: &'static str,
    start_bit: u8,
    length: u8,
    factor: f64,
    max: f64,
    unit: &'static str,
    comment: &'static str,
) -> SignalSpec {
    SignalSpec {
        name,
        start_bit,
        length,
        kind: RawKind::Unsigned,
        factor,
        offset: 0.0,
        min: 0.0,
        max,
        unit,
        comment,
        values: &[],
    }
}

const fn sint(
    name: &'static str,
    start_bit: u8,
    length: u8,
    factor: f64,
    limit: f64,
    unit: &'static str,
    comment: &'static str,
) -> SignalSpec {
    SignalSpec {
        name,
        start_bit,
        length,
        kind: RawKind::Signed,
        factor,
        offset: 0.0,
        min: -limit,
        max: limit,
        unit,
        comment,
        values: &[],
    }
}

const fn float(name: &'static str, start_bit: u8, unit: &'static str, comment: &'static str) -> SignalSpec {
    SignalSpec {
        name,
        start_bit,
        length: 32,
        kind: RawKind::Float32,
        factor: 1.0,
        offset: 0.0,
        min: -1.0e12,
        max: 1.0e12,
        unit,
        comment,
        values: &[],
    }
}

/// `CRC` of E2E-protected messages (byte 0).
pub const CRC: SignalSpec =
    uint("CRC", 0, 8, 1.0, 255.0, "", "E2E profile 2: CRC-8H2F (0x2F) over bytes 1..len, then DataIDList[Counter]");
/// `Counter` of E2E-protected messages (low nibble of byte 1).
pub const COUNTER: SignalSpec = uint("Counter", 8, 4, 1.0, 15.0, "", "E2E profile 2 counter, 0..15 wrapping");

/// The spacing of every data ID list: `DataIDList[c] = base ^ DATA_ID_STEP(c)`, with
/// `DATA_ID_STEP` linear in the counter's bits (c = 1, 2, 4, 8 map to 0x06, 0x05, 0x0A, 0x21).
///
/// Why these values: with a list whose entries differ, a bit error in the counter nibble makes
/// the receiver append a different data ID, and for most lists some 2- or 3-bit errors that
/// touch the counter then cancel in the CRC (the data ID difference acts as a fourth error).
/// For a linear spacing the data ID difference depends only on which counter bits flipped, and
/// this one, found by an exhaustive search over linear maps (the first in ascending order),
/// leaves CRC-8H2F's Hamming distance of 4 intact on frames of 3, 5 and 8 bytes whatever the
/// counter: every 1-, 2- and 3-bit error of a `Sensors`, `PumpCommand` or `RigCommand` frame fails
/// the CRC, with or without a counter bit among them (`tests/e2e_errors.rs` checks it
/// exhaustively; `examples/e2e_campaign.rs` measures it).
pub const DATA_ID_STEP: DataIdList =
    [0x00, 0x06, 0x05, 0x03, 0x0A, 0x0C, 0x0F, 0x09, 0x21, 0x27, 0x24, 0x22, 0x2B, 0x2D, 0x2E, 0x28];

/// `PumpCommand`'s data ID list: base 0x10 (bits 4, 6, 7 of the bases tell the lists apart, so no
/// two messages share a data ID).
pub const PUMP_COMMAND_DATA_IDS: DataIdList =
    [0x10, 0x16, 0x15, 0x13, 0x1A, 0x1C, 0x1F, 0x19, 0x31, 0x37, 0x34, 0x32, 0x3B, 0x3D, 0x3E, 0x38];
/// `Sensors`' data ID list: base 0x40.
pub const SENSORS_DATA_IDS: DataIdList =
    [0x40, 0x46, 0x45, 0x43, 0x4A, 0x4C, 0x4F, 0x49, 0x61, 0x67, 0x64, 0x62, 0x6B, 0x6D, 0x6E, 0x68];
/// `RigCommand`'s data ID list: base 0x80.
pub const RIG_COMMAND_DATA_IDS: DataIdList =
    [0x80, 0x86, 0x85, 0x83, 0x8A, 0x8C, 0x8F, 0x89, 0xA1, 0xA7, 0xA4, 0xA2, 0xAB, 0xAD, 0xAE, 0xA8];

/// Every protected message with its data ID list and the list's base.
pub const DATA_ID_LISTS: [(&str, u8, &DataIdList); 3] = [
    ("PumpCommand", 0x10, &PUMP_COMMAND_DATA_IDS),
    ("Sensors", 0x40, &SENSORS_DATA_IDS),
    ("RigCommand", 0x80, &RIG_COMMAND_DATA_IDS),
];

/// Bar in pascal: the bus carries bar, the code works in Pa.
pub const PA_PER_BAR: f64 = 1.0e5;

/// `Position` in `Sensors`.
pub const POSITION: SignalSpec =
    uint("Position", 12, 20, 1.0e-6, 1.0, "m", "Piston position from the retracted end stop");
/// `P1` in `Sensors`.
pub const P1: SignalSpec = uint("P1", 32, 16, 0.01, 400.0, "bar", "Bore-side (chamber 1) pressure, absolute");
/// `P2` in `Sensors`.
pub const P2: SignalSpec = uint("P2", 48, 16, 0.01, 400.0, "bar", "Rod-side (chamber 2) pressure, absolute");

/// `Enable` in `PumpCommand`.
pub const ENABLE: SignalSpec = SignalSpec {
    values: &[(0, "disabled"), (1, "enabled")],
    ..uint("Enable", 12, 1, 1.0, 1.0, "", "1: drive the pump at Speed; 0: pump stopped")
};
/// `Speed` in `PumpCommand`.
pub const SPEED: SignalSpec =
    sint("Speed", 16, 24, 0.001, 500.0, "rad/s", "Pump shaft speed command, positive extends the cylinder");

/// `Node` in `Status`.
pub const NODE: SignalSpec =
    SignalSpec { values: &[(1, "plant"), (2, "controller")], ..uint("Node", 0, 8, 1.0, 255.0, "", "Sending node") };
/// `State` in `Status`.
pub const STATE: SignalSpec = SignalSpec {
    values: &[(0, "init"), (1, "running"), (2, "safe_stop"), (3, "fault"), (4, "disabled"), (5, "holding")],
    ..uint(
        "State",
        8,
        4,
        1.0,
        5.0,
        "",
        "Node state; disabled: not armed, zero command with Enable = 0; holding: the plant is not ready, the controller holds",
    )
};
/// `TripCause` in `Status`: why the node tripped (latched until reset), `none` otherwise.
pub const TRIP_CAUSE: SignalSpec = SignalSpec {
    values: &[
        (0, "none"),
        (1, "sensors_timeout"),
        (2, "command_timeout"),
        (3, "over_pressure_p1"),
        (4, "over_pressure_p2"),
        (5, "out_of_stroke"),
        (6, "position_jump"),
        (7, "wrong_sequence"),
        (8, "plant_fault"),
        (9, "algorithm_fault"),
        (10, "encode_failure"),
        (11, "speed_limit"),
        (12, "drive_heartbeat_lost"),
        (13, "drive_emergency"),
        (14, "drive_fault"),
        (15, "drive_rebooted"),
    ],
    ..uint("TripCause", 12, 4, 1.0, 15.0, "", "Why the node tripped (latched until a reset); none otherwise")
};
/// `FaultCode` in `Status`.
pub const FAULT_CODE: SignalSpec = uint(
    "FaultCode",
    16,
    16,
    1.0,
    65535.0,
    "",
    "Bit field: 1 sensors timeout, 2 command timeout, 4 bus error, 8 overrun, 16 invalid frames",
);

/// `Algorithm` in `ControllerDiag`.
pub const ALGORITHM: SignalSpec = SignalSpec {
    values: &[(0, "pid"), (1, "acpid"), (2, "bsmc"), (3, "proposed")],
    ..uint("Algorithm", 0, 4, 1.0, 3.0, "", "Active control algorithm")
};
/// `RefPosition` in `ControllerDiag`.
pub const REF_POSITION: SignalSpec = uint("RefPosition", 8, 16, 1.0e-5, 0.65535, "m", "Reference position x_d");
/// `TrackingError` in `ControllerDiag`.
pub const TRACKING_ERROR: SignalSpec = sint("TrackingError", 24, 20, 1.0e-6, 0.524287, "m", "Tracking error x_d - x");
/// `SlidingSurface` in `ControllerDiag`.
pub const SLIDING_SURFACE: SignalSpec =
    sint("SlidingSurface", 44, 20, 1.0e-5, 5.24287, "m/s", "Sliding surface s = e2 + lambda e1 (0 for PID)");

/// `GainK` in `ControllerDiagOuterGains`.
pub const GAIN_K: SignalSpec = float("GainK", 0, "", "Outer-loop gain: K_s (BSMC, proposed) or K_P (PID, ACPID)");
/// `GainEta` in `ControllerDiagOuterGains`.
pub const GAIN_ETA: SignalSpec =
    float("GainEta", 32, "", "Outer-loop gain: eta_s (BSMC, proposed) or K_I (PID, ACPID)");
/// `GainK3` in `ControllerDiagInnerGains`.
pub const GAIN_K3: SignalSpec = float("GainK3", 0, "", "Inner-loop gain: K_3 (BSMC, proposed) or K_D (PID, ACPID)");
/// `GainEta3` in `ControllerDiagInnerGains`.
pub const GAIN_ETA3: SignalSpec = float("GainEta3", 32, "", "Inner-loop gain: eta_3 (BSMC, proposed), 0 for PID");

/// `Command` in `RigCommand`.
pub const COMMAND: SignalSpec = SignalSpec {
    values: &[(1, "arm"), (2, "disarm"), (3, "reset")],
    min: 1.0,
    ..uint("Command", 16, 4, 1.0, 3.0, "", "Operator command: arm, disarm, or reset a latched trip")
};

/// `Step` in `Sync`.
pub const STEP: SignalSpec = uint("Step", 0, 32, 1.0, 4294967295.0, "", "Control period number in lock-step runs");

const CONTROLLER_RX: &[&str] = &["Controller", "Gateway"];
const PLANT_RX: &[&str] = &["Plant", "Gateway"];
const GATEWAY_RX: &[&str] = &["Gateway"];
const RIG_RX: &[&str] = &["Controller", "Plant", "Gateway"];

/// `Sync`: lock-step period marker.
pub const SYNC: MessageSpec = MessageSpec {
    name: "Sync",
    default_id: 0x080,
    dlc: 4,
    sender: "Plant",
    receivers: CONTROLLER_RX,
    cycle_time_ms: 0,
    e2e_data_id_list: None,
    signals: &[STEP],
    comment: "Start of a control period in lock-step runs (virtual time)",
};
/// `RigCommand`: the operator's arm, disarm and reset, to the controller and the plant.
pub const RIG_COMMAND: MessageSpec = MessageSpec {
    name: "RigCommand",
    default_id: 0x0F0,
    dlc: 3,
    sender: "Operator",
    receivers: RIG_RX,
    cycle_time_ms: 0,
    e2e_data_id_list: Some(RIG_COMMAND_DATA_IDS),
    signals: &[CRC, COUNTER, COMMAND],
    comment: "Operator command (event-driven): arm, disarm, reset; below PumpCommand's ID so it wins arbitration",
};
/// `PumpCommand`: controller to plant, once per period.
pub const PUMP_COMMAND: MessageSpec = MessageSpec {
    name: "PumpCommand",
    default_id: 0x100,
    dlc: 5,
    sender: "Controller",
    receivers: PLANT_RX,
    cycle_time_ms: 1,
    e2e_data_id_list: Some(PUMP_COMMAND_DATA_IDS),
    signals: &[CRC, COUNTER, ENABLE, SPEED],
    comment: "Pump speed command, once per control period",
};
/// `Sensors`: plant to controller, once per period.
pub const SENSORS: MessageSpec = MessageSpec {
    name: "Sensors",
    default_id: 0x101,
    dlc: 8,
    sender: "Plant",
    receivers: CONTROLLER_RX,
    cycle_time_ms: 1,
    e2e_data_id_list: Some(SENSORS_DATA_IDS),
    signals: &[CRC, COUNTER, POSITION, P1, P2],
    comment: "Cylinder position and chamber pressures, once per control period",
};
/// `ControllerDiag`: tracking internals at a reduced rate.
pub const CONTROLLER_DIAG: MessageSpec = MessageSpec {
    name: "ControllerDiag",
    default_id: 0x200,
    dlc: 8,
    sender: "Controller",
    receivers: GATEWAY_RX,
    cycle_time_ms: 20,
    e2e_data_id_list: None,
    signals: &[ALGORITHM, REF_POSITION, TRACKING_ERROR, SLIDING_SURFACE],
    comment: "Controller diagnostics: reference, error, sliding surface",
};
/// `ControllerDiagOuterGains`: the active outer-loop gains.
pub const CONTROLLER_DIAG_OUTER: MessageSpec = MessageSpec {
    name: "ControllerDiagOuterGains",
    default_id: 0x201,
    dlc: 8,
    sender: "Controller",
    receivers: GATEWAY_RX,
    cycle_time_ms: 20,
    e2e_data_id_list: None,
    signals: &[GAIN_K, GAIN_ETA],
    comment: "Controller diagnostics: active outer-loop gains",
};
/// `ControllerDiagInnerGains`: the active inner-loop gains.
pub const CONTROLLER_DIAG_INNER: MessageSpec = MessageSpec {
    name: "ControllerDiagInnerGains",
    default_id: 0x202,
    dlc: 8,
    sender: "Controller",
    receivers: GATEWAY_RX,
    cycle_time_ms: 20,
    e2e_data_id_list: None,
    signals: &[GAIN_K3, GAIN_ETA3],
    comment: "Controller diagnostics: active inner-loop gains",
};
const STATUS_SIGNALS: &[SignalSpec] = &[NODE, STATE, TRIP_CAUSE, FAULT_CODE];
/// `Status_Plant`: the plant emulator's status, about 10 Hz.
pub const STATUS_PLANT: MessageSpec = MessageSpec {
    name: "Status_Plant",
    default_id: 0x701,
    dlc: 4,
    sender: "Plant",
    receivers: CONTROLLER_RX,
    cycle_time_ms: 100,
    e2e_data_id_list: None,
    signals: STATUS_SIGNALS,
    comment: "Status of the plant node (one identifier per node: two nodes never send one ID)",
};
/// `Status_Controller`: the controller's status, about 10 Hz.
pub const STATUS_CONTROLLER: MessageSpec = MessageSpec {
    name: "Status_Controller",
    default_id: 0x702,
    dlc: 4,
    sender: "Controller",
    receivers: PLANT_RX,
    cycle_time_ms: 100,
    e2e_data_id_list: None,
    signals: STATUS_SIGNALS,
    comment: "Status of the controller node (one identifier per node: two nodes never send one ID)",
};

/// Which message a frame is, independent of the identifier it is configured under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MessageKind {
    /// [`SYNC`]
    Sync,
    /// [`RIG_COMMAND`]
    RigCommand,
    /// [`PUMP_COMMAND`]
    PumpCommand,
    /// [`SENSORS`]
    Sensors,
    /// [`CONTROLLER_DIAG`]
    ControllerDiag,
    /// [`CONTROLLER_DIAG_OUTER`]
    ControllerDiagOuterGains,
    /// [`CONTROLLER_DIAG_INNER`]
    ControllerDiagInnerGains,
    /// [`STATUS_PLANT`]
    StatusPlant,
    /// [`STATUS_CONTROLLER`]
    StatusController,
}

impl MessageKind {
    /// Number of message kinds.
    pub const COUNT: usize = 9;
    /// Every kind, in identifier order of the defaults.
    pub const ALL: [MessageKind; Self::COUNT] = [
        MessageKind::Sync,
        MessageKind::RigCommand,
        MessageKind::PumpCommand,
        MessageKind::Sensors,
        MessageKind::ControllerDiag,
        MessageKind::ControllerDiagOuterGains,
        MessageKind::ControllerDiagInnerGains,
        MessageKind::StatusPlant,
        MessageKind::StatusController,
    ];

    /// Position in [`MessageKind::ALL`], for per-kind tables.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The static description of this message.
    pub fn spec(self) -> &'static MessageSpec {
        match self {
            MessageKind::Sync => &SYNC,
            MessageKind::RigCommand => &RIG_COMMAND,
            MessageKind::PumpCommand => &PUMP_COMMAND,
            MessageKind::Sensors => &SENSORS,
            MessageKind::ControllerDiag => &CONTROLLER_DIAG,
            MessageKind::ControllerDiagOuterGains => &CONTROLLER_DIAG_OUTER,
            MessageKind::ControllerDiagInnerGains => &CONTROLLER_DIAG_INNER,
            MessageKind::StatusPlant => &STATUS_PLANT,
            MessageKind::StatusController => &STATUS_CONTROLLER,
        }
    }
}

// The resolutions and ranges the design requires, checked when the crate compiles.
const _: () = assert!(POSITION.factor <= 10e-6 && POSITION.min <= 0.0 && POSITION.max >= 0.5);
const _: () = assert!(P1.factor <= 0.1 && P1.max >= 400.0 && P2.factor <= 0.1 && P2.max >= 400.0);
const _: () = assert!(SPEED.factor <= 0.01 && SPEED.min <= -100.0 * std::f64::consts::PI);
const _: () = assert!(SPEED.max >= 100.0 * std::f64::consts::PI);

#[cfg(test)]
mod tests {
    #[test]
    fn the_fault_code_comment_names_every_bit() {
        for (bit, name) in super::fault::ALL {
            let words = name.replace('_', " ");
            assert!(super::FAULT_CODE.comment.contains(&format!("{bit} {words}")), "{bit} {name}");
        }
        assert_eq!(super::fault::names(0b10100).collect::<Vec<_>>(), ["bus_error", "invalid_frames"]);
    }

    use super::*;

    #[test]
    fn every_signal_fits_its_frame_and_its_range_is_representable() {
        for kind in MessageKind::ALL {
            let spec = kind.spec();
            let mut used = 0u64;
            for s in spec.signals {
                let end = u32::from(s.start_bit) + u32::from(s.length);
                assert!(end <= u32::from(spec.dlc) * 8, "{}.{} overruns the frame", spec.name, s.name);
                let bits = ((1u128 << s.length) - 1) as u64;
                assert_eq!(used & (bits << s.start_bit), 0, "{}.{} overlaps", spec.name, s.name);
                used |= bits << s.start_bit;
                let (lo, hi) = s.representable_range();
                assert!(s.min >= lo && s.max <= hi + s.factor * 0.5, "{}.{} range", spec.name, s.name);
            }
            assert_eq!(spec.e2e_data_id_list.is_some(), spec.signal("CRC").is_some());
            if let Some(list) = spec.e2e_data_id_list {
                assert_eq!((spec.signals[0], spec.signals[1]), (CRC, COUNTER), "{}: profile 2 layout", spec.name);
                let (_, base, listed) = DATA_ID_LISTS.iter().find(|(n, _, _)| *n == spec.name).unwrap();
                assert_eq!(&list, *listed, "{}", spec.name);
                for c in 0..16 {
                    assert_eq!(list[c], base ^ DATA_ID_STEP[c], "{}[{c}]", spec.name);
                }
            }
        }
    }

    #[test]
    fn data_ids_are_distinct_within_and_across_messages_and_the_step_is_linear() {
        let mut all: Vec<u8> = DATA_ID_LISTS.iter().flat_map(|(_, _, l)| l.iter().copied()).collect();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), 16 * DATA_ID_LISTS.len());
        for a in 0..16 {
            for b in 0..16 {
                assert_eq!(DATA_ID_STEP[a ^ b], DATA_ID_STEP[a] ^ DATA_ID_STEP[b]);
            }
        }
        let protected: Vec<&str> =
            MessageKind::ALL.iter().filter(|k| k.spec().e2e_data_id_list.is_some()).map(|k| k.spec().name).collect();
        assert_eq!(protected, ["RigCommand", "PumpCommand", "Sensors"]);
    }

    #[test]
    fn value_tables_name_the_rust_enums() {
        use crate::{NodeState, RigCommandKind, TripCause};
        let table = |s: &SignalSpec| s.values.to_vec();
        assert_eq!(table(&STATE), NodeState::ALL.map(|v| (v as u64, v.name())).to_vec());
        assert_eq!(table(&TRIP_CAUSE), TripCause::ALL.map(|v| (v as u64, v.name())).to_vec());
        assert_eq!(table(&COMMAND), RigCommandKind::ALL.map(|v| (v as u64, v.name())).to_vec());
        assert_eq!(STATE.max as usize, NodeState::ALL.len() - 1);
        assert_eq!(TRIP_CAUSE.max as usize, TripCause::ALL.len() - 1);
    }
}
