//! Typed messages in SI units, and their pure encode/decode against the catalogue in [`crate::spec`].

use serde::{Deserialize, Serialize};

use crate::e2e::p02_crc;
use crate::ids::CanIds;
use crate::signal::SignalSpec;
use crate::spec::{self, MessageKind, MessageSpec, PA_PER_BAR};
use crate::{CanFrame, ProtocolError};

/// Plant measurements, once per control period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sensors {
    /// Piston position in m.
    pub x_m: f64,
    /// Bore-side pressure in Pa, absolute.
    pub p1_pa: f64,
    /// Rod-side pressure in Pa, absolute.
    pub p2_pa: f64,
}

/// Pump speed command, once per control period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PumpCommand {
    /// Pump shaft speed in rad/s; positive extends.
    pub speed_rad_s: f64,
    /// False stops the pump whatever the speed says.
    pub enable: bool,
}

/// The node that sends a `Status` frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeId {
    /// The plant emulator.
    Plant,
    /// The controller.
    Controller,
}

impl NodeId {
    /// Lower-case name, as in telemetry keys.
    pub fn name(self) -> &'static str {
        match self {
            NodeId::Plant => "plant",
            NodeId::Controller => "controller",
        }
    }
}

/// A node's state as reported in `Status` (the discriminant is the `State` signal's value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeState {
    /// Starting, not yet in the loop.
    Init = 0,
    /// In the loop.
    Running = 1,
    /// A watchdog fired: pump stopped or stopping.
    SafeStop = 2,
    /// Not able to run (a trip, latched until reset: `Status.TripCause` says why).
    Fault = 3,
    /// Not armed: zero command with `Enable` = 0.
    Disabled = 4,
    /// The plant is not ready: the controller holds.
    Holding = 5,
}

impl NodeState {
    /// Every state, in `State` value order.
    pub const ALL: [NodeState; 6] = [
        NodeState::Init,
        NodeState::Running,
        NodeState::SafeStop,
        NodeState::Fault,
        NodeState::Disabled,
        NodeState::Holding,
    ];

    /// Lower-case name, as in the DBC value table.
    pub fn name(self) -> &'static str {
        match self {
            NodeState::Init => "init",
            NodeState::Running => "running",
            NodeState::SafeStop => "safe_stop",
            NodeState::Fault => "fault",
            NodeState::Disabled => "disabled",
            NodeState::Holding => "holding",
        }
    }
}

/// Why a node tripped, as reported in `Status.TripCause` (the discriminant is the signal's value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TripCause {
    /// Not tripped.
    #[default]
    None = 0,
    /// No valid `Sensors` for the watchdog's periods.
    SensorsTimeout = 1,
    /// No valid `PumpCommand` for the watchdog's periods.
    CommandTimeout = 2,
    /// Bore-side pressure above its limit.
    OverPressureP1 = 3,
    /// Rod-side pressure above its limit.
    OverPressureP2 = 4,
    /// Position outside the allowed stroke.
    OutOfStroke = 5,
    /// Implausible position change between frames.
    PositionJump = 6,
    /// E2E counter out of sequence (frames not used).
    WrongSequence = 7,
    /// The plant reported a fault.
    PlantFault = 8,
    /// The control algorithm failed (non-finite output, say).
    AlgorithmFault = 9,
    /// A frame could not be encoded; from the native plant emulator also: its model diverged, so
    /// its measurement could not be (see the README's "The plant").
    EncodeFailure = 10,
    /// A speed beyond the pump's limit.
    SpeedLimit = 11,
    /// The CANopen drive's heartbeat stopped (or it left operational).
    DriveHeartbeatLost = 12,
    /// The CANopen drive sent an emergency (EMCY) message.
    DriveEmergency = 13,
    /// The CANopen drive's statusword shows a fault, or it would not enable.
    DriveFault = 14,
    /// The CANopen drive booted again mid-run: it lost its configuration.
    DriveRebooted = 15,
}

impl TripCause {
    /// Every cause, in `TripCause` value order.
    pub const ALL: [TripCause; 16] = [
        TripCause::None,
        TripCause::SensorsTimeout,
        TripCause::CommandTimeout,
        TripCause::OverPressureP1,
        TripCause::OverPressureP2,
        TripCause::OutOfStroke,
        TripCause::PositionJump,
        TripCause::WrongSequence,
        TripCause::PlantFault,
        TripCause::AlgorithmFault,
        TripCause::EncodeFailure,
        TripCause::SpeedLimit,
        TripCause::DriveHeartbeatLost,
        TripCause::DriveEmergency,
        TripCause::DriveFault,
        TripCause::DriveRebooted,
    ];

    /// snake_case name, as in the DBC value table, telemetry and logs.
    pub fn name(self) -> &'static str {
        match self {
            TripCause::None => "none",
            TripCause::SensorsTimeout => "sensors_timeout",
            TripCause::CommandTimeout => "command_timeout",
            TripCause::OverPressureP1 => "over_pressure_p1",
            TripCause::OverPressureP2 => "over_pressure_p2",
            TripCause::OutOfStroke => "out_of_stroke",
            TripCause::PositionJump => "position_jump",
            TripCause::WrongSequence => "wrong_sequence",
            TripCause::PlantFault => "plant_fault",
            TripCause::AlgorithmFault => "algorithm_fault",
            TripCause::EncodeFailure => "encode_failure",
            TripCause::SpeedLimit => "speed_limit",
            TripCause::DriveHeartbeatLost => "drive_heartbeat_lost",
            TripCause::DriveEmergency => "drive_emergency",
            TripCause::DriveFault => "drive_fault",
            TripCause::DriveRebooted => "drive_rebooted",
        }
    }
}

/// A node's status, about 10 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Status {
    /// Sender.
    pub node: NodeId,
    /// State.
    pub state: NodeState,
    /// Bits of [`crate::spec::fault`].
    pub fault_code: u16,
    /// Why the node tripped ([`TripCause::None`] unless it did; `none` when a serialised status
    /// from before the field lacks it).
    #[serde(default)]
    pub trip_cause: TripCause,
}

/// What the operator asks of the rig (the discriminant is the `Command` signal's value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigCommandKind {
    /// Arm: the controller may drive the pump.
    Arm = 1,
    /// Disarm: zero command with `Enable` = 0.
    Disarm = 2,
    /// Reset a latched trip (does not arm).
    Reset = 3,
}

impl RigCommandKind {
    /// Every command, in `Command` value order.
    pub const ALL: [RigCommandKind; 3] = [RigCommandKind::Arm, RigCommandKind::Disarm, RigCommandKind::Reset];

    /// Lower-case name, as in the DBC value table and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            RigCommandKind::Arm => "arm",
            RigCommandKind::Disarm => "disarm",
            RigCommandKind::Reset => "reset",
        }
    }
}

/// The operator's command to the controller and the plant (event-driven, E2E-protected).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RigCommand {
    /// What to do.
    pub command: RigCommandKind,
}

/// Which algorithm the controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlgorithmId {
    /// PID.
    Pid,
    /// Actor-critic PID.
    Acpid,
    /// Adaptive backstepping sliding mode (model-based).
    Bsmc,
    /// The paper's model-free BSM-RBF.
    Proposed,
}

impl AlgorithmId {
    /// Every algorithm, in DBC value order.
    pub const ALL: [AlgorithmId; 4] = [AlgorithmId::Pid, AlgorithmId::Acpid, AlgorithmId::Bsmc, AlgorithmId::Proposed];

    /// Lower-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            AlgorithmId::Pid => "pid",
            AlgorithmId::Acpid => "acpid",
            AlgorithmId::Bsmc => "bsmc",
            AlgorithmId::Proposed => "proposed",
        }
    }
}

/// Controller internals for telemetry: reference, error and sliding surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerDiag {
    /// Active algorithm.
    pub algorithm: AlgorithmId,
    /// Reference position x_d in m.
    pub x_ref_m: f64,
    /// Tracking error x_d − x in m.
    pub error_m: f64,
    /// Sliding surface s in m/s (0 for the PID family).
    pub sliding_surface_m_s: f64,
}

impl ControllerDiag {
    /// Clamps each field to its signal's range, so that a diverging run still reports (as the
    /// saturated limit) instead of failing to encode.
    pub fn saturated(self) -> Self {
        Self {
            x_ref_m: spec::REF_POSITION.clamp(self.x_ref_m),
            error_m: spec::TRACKING_ERROR.clamp(self.error_m),
            sliding_surface_m_s: spec::SLIDING_SURFACE.clamp(self.sliding_surface_m_s),
            ..self
        }
    }
}

/// A pair of active gains (outer loop: K and η; inner loop: K_3 and η_3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainPair {
    /// Proportional-type gain.
    pub k: f64,
    /// Switching-type gain.
    pub eta: f64,
}

impl GainPair {
    /// Clamps each gain to its float signal's range (NaN becomes 0), so that it always
    /// encodes.
    pub fn saturated(self) -> Self {
        Self { k: spec::GAIN_K.clamp(self.k), eta: spec::GAIN_ETA.clamp(self.eta) }
    }
}

impl PumpCommand {
    /// Clamps the speed to the `Speed` signal's range (NaN becomes 0), so that it always encodes.
    pub fn saturated(self) -> Self {
        Self { speed_rad_s: spec::SPEED.clamp(self.speed_rad_s), ..self }
    }
}

/// Lock-step period marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Sync {
    /// Period number.
    pub step: u32,
}

/// Any message of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "message", rename_all = "snake_case")]
pub enum Message {
    /// See [`Sync`].
    Sync(Sync),
    /// See [`RigCommand`].
    RigCommand(RigCommand),
    /// See [`PumpCommand`].
    PumpCommand(PumpCommand),
    /// See [`Sensors`].
    Sensors(Sensors),
    /// See [`ControllerDiag`].
    ControllerDiag(ControllerDiag),
    /// Outer-loop gains.
    OuterGains(GainPair),
    /// Inner-loop gains.
    InnerGains(GainPair),
    /// See [`Status`].
    Status(Status),
}

impl Message {
    /// The catalogue entry this message is sent as.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Sync(_) => MessageKind::Sync,
            Message::RigCommand(_) => MessageKind::RigCommand,
            Message::PumpCommand(_) => MessageKind::PumpCommand,
            Message::Sensors(_) => MessageKind::Sensors,
            Message::ControllerDiag(_) => MessageKind::ControllerDiag,
            Message::OuterGains(_) => MessageKind::ControllerDiagOuterGains,
            Message::InnerGains(_) => MessageKind::ControllerDiagInnerGains,
            Message::Status(s) => match s.node {
                NodeId::Plant => MessageKind::StatusPlant,
                NodeId::Controller => MessageKind::StatusController,
            },
        }
    }
}

/// A frame decoded and checked for length, CRC and ranges (not yet for counter sequence).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// The message.
    pub message: Message,
    /// The alive counter, for E2E-protected messages.
    pub counter: Option<u8>,
}

struct Writer<'a> {
    spec: &'a MessageSpec,
    data: [u8; 8],
}

impl Writer<'_> {
    fn put(&mut self, signal: &SignalSpec, value: f64) -> Result<(), ProtocolError> {
        signal.encode(self.spec.name, value, &mut self.data)
    }
}

/// Encodes a message under the configured identifiers. `counter` (0..=15) is used by
/// E2E-protected messages (profile 2: the CRC covers bytes 1..len and `DataIDList[counter]`) and
/// ignored by the others.
pub fn encode(message: &Message, counter: u8, ids: &CanIds) -> Result<CanFrame, ProtocolError> {
    let kind = message.kind();
    let spec = kind.spec();
    let mut w = Writer { spec, data: [0u8; 8] };
    match *message {
        Message::Sync(m) => w.put(&spec::STEP, f64::from(m.step))?,
        Message::RigCommand(m) => w.put(&spec::COMMAND, f64::from(m.command as u8))?,
        Message::PumpCommand(m) => {
            w.put(&spec::ENABLE, if m.enable { 1.0 } else { 0.0 })?;
            w.put(&spec::SPEED, m.speed_rad_s)?;
        }
        Message::Sensors(m) => {
            w.put(&spec::POSITION, m.x_m)?;
            w.put(&spec::P1, m.p1_pa / PA_PER_BAR)?;
            w.put(&spec::P2, m.p2_pa / PA_PER_BAR)?;
        }
        Message::ControllerDiag(m) => {
            w.put(&spec::ALGORITHM, m.algorithm as u8 as f64)?;
            w.put(&spec::REF_POSITION, m.x_ref_m)?;
            w.put(&spec::TRACKING_ERROR, m.error_m)?;
            w.put(&spec::SLIDING_SURFACE, m.sliding_surface_m_s)?;
        }
        Message::OuterGains(g) => {
            w.put(&spec::GAIN_K, g.k)?;
            w.put(&spec::GAIN_ETA, g.eta)?;
        }
        Message::InnerGains(g) => {
            w.put(&spec::GAIN_K3, g.k)?;
            w.put(&spec::GAIN_ETA3, g.eta)?;
        }
        Message::Status(s) => {
            let node = match s.node {
                NodeId::Plant => spec::node::PLANT,
                NodeId::Controller => spec::node::CONTROLLER,
            };
            w.put(&spec::NODE, f64::from(node))?;
            w.put(&spec::STATE, f64::from(s.state as u8))?;
            w.put(&spec::TRIP_CAUSE, f64::from(s.trip_cause as u8))?;
            w.put(&spec::FAULT_CODE, f64::from(s.fault_code))?;
        }
    }
    let len = usize::from(spec.dlc);
    if let Some(list) = &spec.e2e_data_id_list {
        w.put(&spec::COUNTER, f64::from(counter))?;
        w.data[0] = p02_crc(list, &w.data[..len]);
    }
    CanFrame::new(u32::from(ids.id_of(kind)), &w.data[..len])
}

struct Reader<'a> {
    spec: &'a MessageSpec,
    data: &'a [u8; 8],
}

impl Reader<'_> {
    fn get(&self, signal: &SignalSpec) -> Result<f64, ProtocolError> {
        signal.decode(self.spec.name, self.data)
    }
    fn get_enum(&self, signal: &SignalSpec) -> Result<u64, ProtocolError> {
        Ok(self.get(signal)? as u64)
    }
}

/// The entry of a value table whose values are its indices (the signal's range check keeps `raw`
/// within it; beyond, the last entry).
fn by_value<T: Copy, const N: usize>(table: &[T; N], raw: u64) -> T {
    table[usize::try_from(raw).unwrap_or(N - 1).min(N - 1)]
}

fn enum_out_of_range(spec: &MessageSpec, signal: &SignalSpec, value: u64) -> ProtocolError {
    ProtocolError::OutOfRange {
        message: spec.name,
        signal: signal.name,
        value: value as f64,
        min: signal.min,
        max: signal.max,
    }
}

/// Decodes a frame under the configured identifiers: identifier, length, E2E CRC (profile 2,
/// with the message's data ID list) and every signal's range are checked. The counter sequence is
/// [`crate::E2eReceiver`]'s job.
pub fn decode(frame: &CanFrame, ids: &CanIds) -> Result<Decoded, ProtocolError> {
    let kind = frame.standard_id().and_then(|id| ids.kind_of(id)).ok_or(ProtocolError::UnknownId { id: frame.id() })?;
    let spec = kind.spec();
    if frame.len() != spec.dlc {
        return Err(ProtocolError::WrongLength { message: spec.name, expected: spec.dlc, got: frame.len() });
    }
    let r = Reader { spec, data: frame.padded() };
    let mut counter = None;
    if let Some(list) = &spec.e2e_data_id_list {
        // every protected message is at least 2 bytes long (CRC, counter), and the length matched
        let computed = p02_crc(list, frame.data());
        let received = frame.data()[0];
        if computed != received {
            return Err(ProtocolError::BadCrc { message: spec.name, received, computed });
        }
        counter = Some(crate::e2e::counter_of(frame.data()));
    }
    let message = match kind {
        MessageKind::Sync => Message::Sync(Sync { step: r.get(&spec::STEP)? as u32 }),
        MessageKind::RigCommand => {
            // the range check leaves 1..=3
            let command = match r.get_enum(&spec::COMMAND)? {
                1 => RigCommandKind::Arm,
                2 => RigCommandKind::Disarm,
                _ => RigCommandKind::Reset,
            };
            Message::RigCommand(RigCommand { command })
        }
        MessageKind::PumpCommand => Message::PumpCommand(PumpCommand {
            enable: r.get(&spec::ENABLE)? != 0.0,
            speed_rad_s: r.get(&spec::SPEED)?,
        }),
        MessageKind::Sensors => Message::Sensors(Sensors {
            x_m: r.get(&spec::POSITION)?,
            p1_pa: r.get(&spec::P1)? * PA_PER_BAR,
            p2_pa: r.get(&spec::P2)? * PA_PER_BAR,
        }),
        MessageKind::ControllerDiag => {
            let algorithm = match r.get_enum(&spec::ALGORITHM)? {
                0 => AlgorithmId::Pid,
                1 => AlgorithmId::Acpid,
                2 => AlgorithmId::Bsmc,
                _ => AlgorithmId::Proposed,
            };
            Message::ControllerDiag(ControllerDiag {
                algorithm,
                x_ref_m: r.get(&spec::REF_POSITION)?,
                error_m: r.get(&spec::TRACKING_ERROR)?,
                sliding_surface_m_s: r.get(&spec::SLIDING_SURFACE)?,
            })
        }
        MessageKind::ControllerDiagOuterGains => {
            Message::OuterGains(GainPair { k: r.get(&spec::GAIN_K)?, eta: r.get(&spec::GAIN_ETA)? })
        }
        MessageKind::ControllerDiagInnerGains => {
            Message::InnerGains(GainPair { k: r.get(&spec::GAIN_K3)?, eta: r.get(&spec::GAIN_ETA3)? })
        }
        MessageKind::StatusPlant | MessageKind::StatusController => {
            let expected_node =
                if kind == MessageKind::StatusPlant { spec::node::PLANT } else { spec::node::CONTROLLER };
            let node_raw = r.get_enum(&spec::NODE)?;
            if node_raw != u64::from(expected_node) {
                return Err(enum_out_of_range(spec, &spec::NODE, node_raw));
            }
            // the range checks leave values that every table has
            let state = by_value(&NodeState::ALL, r.get_enum(&spec::STATE)?);
            let trip_cause = by_value(&TripCause::ALL, r.get_enum(&spec::TRIP_CAUSE)?);
            let node = if kind == MessageKind::StatusPlant { NodeId::Plant } else { NodeId::Controller };
            Message::Status(Status { node, state, fault_code: r.get(&spec::FAULT_CODE)? as u16, trip_cause })
        }
    };
    Ok(Decoded { message, counter })
}
