//! The message catalogue: every message's identifier, length, sender and signals. The codec, the
//! range checks, the bus-load figures and `ehps.dbc` are all derived from these tables.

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
    /// E2E data ID for protected messages: CRC in byte 0, counter in the low nibble of byte 1.
    pub e2e_data_id: Option<u16>,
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
pub const CRC: SignalSpec = uint("CRC", 0, 8, 1.0, 255.0, "", "E2E CRC-8 SAE J1850 over data ID and bytes 1..len");
/// `Counter` of E2E-protected messages (low nibble of byte 1).
pub const COUNTER: SignalSpec = uint("Counter", 8, 4, 1.0, 14.0, "", "E2E alive counter, 0..14 wrapping");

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
    values: &[(0, "init"), (1, "running"), (2, "safe_stop"), (3, "fault")],
    ..uint("State", 8, 4, 1.0, 3.0, "", "Node state")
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

/// `Step` in `Sync`.
pub const STEP: SignalSpec = uint("Step", 0, 32, 1.0, 4294967295.0, "", "Control period number in lock-step runs");

const CONTROLLER_RX: &[&str] = &["Controller", "Gateway"];
const PLANT_RX: &[&str] = &["Plant", "Gateway"];
const GATEWAY_RX: &[&str] = &["Gateway"];

/// `Sync`: lock-step period marker.
pub const SYNC: MessageSpec = MessageSpec {
    name: "Sync",
    default_id: 0x080,
    dlc: 4,
    sender: "Plant",
    receivers: CONTROLLER_RX,
    cycle_time_ms: 0,
    e2e_data_id: None,
    signals: &[STEP],
    comment: "Start of a control period in lock-step runs (virtual time)",
};
/// `PumpCommand`: controller to plant, once per period.
pub const PUMP_COMMAND: MessageSpec = MessageSpec {
    name: "PumpCommand",
    default_id: 0x100,
    dlc: 5,
    sender: "Controller",
    receivers: PLANT_RX,
    cycle_time_ms: 1,
    e2e_data_id: Some(0x1100),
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
    e2e_data_id: Some(0x1101),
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
    e2e_data_id: None,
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
    e2e_data_id: None,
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
    e2e_data_id: None,
    signals: &[GAIN_K3, GAIN_ETA3],
    comment: "Controller diagnostics: active inner-loop gains",
};
const STATUS_SIGNALS: &[SignalSpec] = &[NODE, STATE, FAULT_CODE];
/// `Status_Plant`: the plant emulator's status, about 10 Hz.
pub const STATUS_PLANT: MessageSpec = MessageSpec {
    name: "Status_Plant",
    default_id: 0x701,
    dlc: 4,
    sender: "Plant",
    receivers: CONTROLLER_RX,
    cycle_time_ms: 100,
    e2e_data_id: None,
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
    e2e_data_id: None,
    signals: STATUS_SIGNALS,
    comment: "Status of the controller node (one identifier per node: two nodes never send one ID)",
};

/// Which message a frame is, independent of the identifier it is configured under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MessageKind {
    /// [`SYNC`]
    Sync,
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
    pub const COUNT: usize = 8;
    /// Every kind, in identifier order of the defaults.
    pub const ALL: [MessageKind; Self::COUNT] = [
        MessageKind::Sync,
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
            assert_eq!(spec.e2e_data_id.is_some(), spec.signal("CRC").is_some());
        }
    }
}
