//! Typed messages in SI units, and their pure encode/decode against the catalogue in [`crate::spec`].

use serde::{Deserialize, Serialize};

use crate::e2e::{e2e_crc, COUNTER_MAX};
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

/// A node's state as reported in `Status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeState {
    /// Starting, not yet in the loop.
    Init,
    /// In the loop.
    Running,
    /// A watchdog fired: pump stopped or stopping.
    SafeStop,
    /// Not able to run.
    Fault,
}

impl NodeState {
    /// Lower-case name, as in the DBC value table.
    pub fn name(self) -> &'static str {
        match self {
            NodeState::Init => "init",
            NodeState::Running => "running",
            NodeState::SafeStop => "safe_stop",
            NodeState::Fault => "fault",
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

/// Encodes a message under the configured identifiers. `counter` (0..=14) is used by
/// E2E-protected messages and ignored by the others.
pub fn encode(message: &Message, counter: u8, ids: &CanIds) -> Result<CanFrame, ProtocolError> {
    let kind = message.kind();
    let spec = kind.spec();
    let mut w = Writer { spec, data: [0u8; 8] };
    match *message {
        Message::Sync(m) => w.put(&spec::STEP, f64::from(m.step))?,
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
            w.put(&spec::STATE, s.state as u8 as f64)?;
            w.put(&spec::FAULT_CODE, f64::from(s.fault_code))?;
        }
    }
    let len = usize::from(spec.dlc);
    if let Some(data_id) = spec.e2e_data_id {
        w.put(&spec::COUNTER, f64::from(counter))?;
        w.data[0] = e2e_crc(data_id, &w.data[..len]);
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

fn enum_out_of_range(spec: &MessageSpec, signal: &SignalSpec, value: u64) -> ProtocolError {
    ProtocolError::OutOfRange {
        message: spec.name,
        signal: signal.name,
        value: value as f64,
        min: signal.min,
        max: signal.max,
    }
}

/// Decodes a frame under the configured identifiers: identifier, length, E2E CRC and every
/// signal's range are checked. The alive-counter sequence is [`crate::E2eReceiver`]'s job.
pub fn decode(frame: &CanFrame, ids: &CanIds) -> Result<Decoded, ProtocolError> {
    let kind = ids.kind_of(frame.id()).ok_or(ProtocolError::UnknownId { id: frame.id() })?;
    let spec = kind.spec();
    if frame.len() != spec.dlc {
        return Err(ProtocolError::WrongLength { message: spec.name, expected: spec.dlc, got: frame.len() });
    }
    let r = Reader { spec, data: frame.padded() };
    let mut counter = None;
    if let Some(data_id) = spec.e2e_data_id {
        let computed = e2e_crc(data_id, frame.data());
        let received = frame.data()[0];
        if computed != received {
            return Err(ProtocolError::BadCrc { message: spec.name, received, computed });
        }
        let c = frame.data()[1] & 0x0F;
        if c > COUNTER_MAX {
            return Err(ProtocolError::OutOfRange {
                message: spec.name,
                signal: "Counter",
                value: f64::from(c),
                min: 0.0,
                max: f64::from(COUNTER_MAX),
            });
        }
        counter = Some(c);
    }
    let message = match kind {
        MessageKind::Sync => Message::Sync(Sync { step: r.get(&spec::STEP)? as u32 }),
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
            let state = match r.get_enum(&spec::STATE)? {
                0 => NodeState::Init,
                1 => NodeState::Running,
                2 => NodeState::SafeStop,
                _ => NodeState::Fault,
            };
            let node = if kind == MessageKind::StatusPlant { NodeId::Plant } else { NodeId::Controller };
            Message::Status(Status { node, state, fault_code: r.get(&spec::FAULT_CODE)? as u16 })
        }
    };
    Ok(Decoded { message, counter })
}
