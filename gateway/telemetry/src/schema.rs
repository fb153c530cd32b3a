//! The telemetry schema: the keys under `ehps/<rig>/` and, for each, the typed payload that the
//! gateway serialises and that readers deserialise.
//!
//! What it does: name the keys ([`Key`]); define one serde struct per key's payload
//! ([`SensorsPayload`], [`CommandPayload`], [`ControllerPayload`], [`StatusPayload`] for both
//! `status/<node>` keys, [`DrivePayload`], [`BusPayload`], [`RawPayload`]), every field
//! documented with its unit;
//! turn a payload into the text that goes on the wire and back ([`Payload`]); and generate each
//! key's JSON Schema from those structs ([`Key::json_schema`]). The generated schemas are checked
//! in under `gateway/telemetry/schema/<key>.json` (`/` in a key becomes `-`,
//! [`Key::schema_file`]); `tests/schema.rs` fails when they differ from what the structs generate
//! (`UPDATE_GOLDEN=1 cargo test -p ehps-telemetry --test schema` rewrites them), and the Python
//! test of `gateway demo` validates every live sample against them.
//!
//! What it does not do: translate frames (that is [`crate::telemetry`]), publish anything
//! ([`crate::gateway`]) or validate samples against the schemas in Rust (the structs' own
//! deserialisation is the Rust reader's check; schema validation is the Python test's).
//!
//! The JSON shape is the one the gateway has always published: units in the field names, `null`
//! for gains not yet seen, names (not numbers) for algorithm, node, state, trip cause, fault bits
//! and frame classes. Closed objects reject unknown fields (`additionalProperties: false`).
//! A field that can be unknown is `null` then, and present all the same: every field is required.

use std::collections::BTreeMap;

use ehps_canopen::cia402::DriveState;
use ehps_canopen::nmt::NmtState;
use ehps_protocol::spec::fault;
use ehps_protocol::{AlgorithmId, FrameClass, GainPair, NodeId, NodeState, TripCause};
use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde::{Deserialize, Serialize};

/// The keys under `ehps/<rig>/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Key {
    /// `sensors`: [`SensorsPayload`].
    Sensors,
    /// `command`: [`CommandPayload`].
    Command,
    /// `controller` (diagnostics): [`ControllerPayload`].
    Controller,
    /// `status/plant`: [`StatusPayload`].
    StatusPlant,
    /// `status/controller`: [`StatusPayload`].
    StatusController,
    /// `drive` (the CiA 402 drive, when there is one): [`DrivePayload`].
    Drive,
    /// `bus` (statistics): [`BusPayload`].
    Bus,
    /// `raw` (each frame as candump text): [`RawPayload`].
    Raw,
}

impl Key {
    /// Number of keys.
    pub const COUNT: usize = 8;

    /// Every key, in declaration order (`Key::ALL[k.index()] == k`).
    pub const ALL: [Key; Key::COUNT] = [
        Key::Sensors,
        Key::Command,
        Key::Controller,
        Key::StatusPlant,
        Key::StatusController,
        Key::Drive,
        Key::Bus,
        Key::Raw,
    ];

    /// The key's suffix after `ehps/<rig>/`.
    pub fn suffix(self) -> &'static str {
        match self {
            Key::Sensors => "sensors",
            Key::Command => "command",
            Key::Controller => "controller",
            Key::StatusPlant => "status/plant",
            Key::StatusController => "status/controller",
            Key::Drive => "drive",
            Key::Bus => "bus",
            Key::Raw => "raw",
        }
    }

    /// The key with this [`Key::suffix`].
    pub fn from_suffix(suffix: &str) -> Option<Key> {
        Key::ALL.into_iter().find(|k| k.suffix() == suffix)
    }

    /// Position in [`Key::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The file name of the key's checked-in JSON Schema under `gateway/telemetry/schema/`:
    /// the suffix with `/` as `-`, and `.json`.
    pub fn schema_file(self) -> String {
        format!("{}.json", self.suffix().replace('/', "-"))
    }

    /// The key's JSON Schema (draft 2020-12), generated from its payload struct.
    pub fn json_schema(self) -> Schema {
        match self {
            Key::Sensors => schemars::schema_for!(SensorsPayload),
            Key::Command => schemars::schema_for!(CommandPayload),
            Key::Controller => schemars::schema_for!(ControllerPayload),
            Key::StatusPlant | Key::StatusController => schemars::schema_for!(StatusPayload),
            Key::Drive => schemars::schema_for!(DrivePayload),
            Key::Bus => schemars::schema_for!(BusPayload),
            Key::Raw => schemars::schema_for!(RawPayload),
        }
    }
}

/// `sensors`: one complete set of measurements from the sensor map's messages, checked as the
/// controller checks them (length, E2E profile 2 where the map protects a message, the DBC's
/// ranges) and converted to SI. With the native map (the default), one `Sensors` frame as the
/// plant emulator sent it; with a user's map (`--sensor-map`), one sample each time every role
/// (position, p1, p2) has a fresh value, which may take several messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorsPayload {
    /// Arrival at the gateway of the frame that completed the set, Unix time in s.
    pub t_s: f64,
    /// An E2E (profile 2) counter, 0..=15 wrapping (a count, no unit): the last accepted one of
    /// the map's first E2E-protected message (the position's, else p1's, else p2's; with the
    /// native map the `Sensors` frame's own). `null` when the map protects no message, so there
    /// is no counter on the wire.
    #[schemars(schema_with = "nullable_counter_schema")]
    pub counter: Option<u8>,
    /// Piston position in m.
    pub x_m: f64,
    /// Bore-side (chamber 1) pressure in Pa, absolute.
    pub p1_pa: f64,
    /// Rod-side (chamber 2) pressure in Pa, absolute.
    pub p2_pa: f64,
    /// Frames missed just before the ones that make up this set, from the counter jumps (the
    /// most of any of its messages; 0 for messages without E2E) (a count).
    pub lost_frames: u8,
}

/// `command`: one `PumpCommand` frame (E2E-checked), as the controller sent it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CommandPayload {
    /// Arrival of the frame at the gateway, Unix time in s.
    pub t_s: f64,
    /// The frame's E2E (profile 2) counter, 0..=15 wrapping (a count, no unit).
    #[schemars(range(max = 15))]
    pub counter: u8,
    /// Pump shaft speed command in rad/s; positive extends.
    pub speed_rad_s: f64,
    /// False stops the pump whatever the speed says (no unit).
    pub enable: bool,
    /// Frames of this message missed just before this one, from the counter jump (a count).
    pub lost_frames: u8,
}

/// A pair of active gains as the controller last reported them (`OuterGains`, `InnerGains`).
/// Their units depend on the algorithm and the loop, as on the bus, where the DBC gives none.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Proportional-type gain: outer K_s (BSMC, proposed) or K_P (PID, ACPID); inner K_3 or K_D.
    pub k: f64,
    /// Switching-type gain: outer η, inner η_3 (0 for PID).
    pub eta: f64,
}

impl From<GainPair> for Gains {
    fn from(g: GainPair) -> Self {
        Self { k: g.k, eta: g.eta }
    }
}

/// `controller`: one `ControllerDiag` frame, with the gains last seen on the bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerPayload {
    /// Arrival of the frame at the gateway, Unix time in s.
    pub t_s: f64,
    /// The active algorithm, by name (`pid`, `acpid`, `bsmc`, `proposed`).
    #[schemars(schema_with = "algorithm_schema")]
    pub algorithm: AlgorithmId,
    /// Reference position x_d in m.
    pub x_ref_m: f64,
    /// Tracking error x_d − x in m.
    pub error_m: f64,
    /// Sliding surface s in m/s (0 for the PID family).
    pub sliding_surface_m_s: f64,
    /// The last `OuterGains` frame seen; `null` before the first one.
    #[schemars(schema_with = "nullable_gains_schema")]
    pub outer_gains: Option<Gains>,
    /// The last `InnerGains` frame seen; `null` before the first one.
    #[schemars(schema_with = "nullable_gains_schema")]
    pub inner_gains: Option<Gains>,
}

/// `status/plant` and `status/controller`: one `Status` frame of that node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StatusPayload {
    /// Arrival of the frame at the gateway, Unix time in s.
    pub t_s: f64,
    /// The sending node, by name (`plant`, `controller`); the key's last chunk.
    #[schemars(schema_with = "node_schema")]
    pub node: NodeId,
    /// The node's state, by name (`init`, `running`, `safe_stop`, `fault`, `disabled`, `holding`).
    #[schemars(schema_with = "state_schema")]
    pub state: NodeState,
    /// Why the node tripped, by name (`none` unless it did; `sensors_timeout`,
    /// `over_pressure_p1`, …: `ehps_protocol::TripCause`).
    #[schemars(schema_with = "trip_cause_schema")]
    pub trip_cause: TripCause,
    /// The fault bits as sent (a bit set, `ehps_protocol::spec::fault`; no unit).
    pub fault_code: u16,
    /// The names of the bits set in `fault_code`, lowest bit first.
    #[schemars(schema_with = "faults_schema")]
    pub faults: Vec<String>,
}

/// The drive's last emergency message (EMCY, CiA 301 §7.2.7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DriveEmcy {
    /// The emergency error code as sent (CiA 301 table 21, CiA 402 additions; `0` is "error
    /// reset or no error", sent when the drive's errors are cleared) (no unit).
    pub code: u16,
    /// What the code means, by the most specific entry of the tables (`ehps_canopen::emcy::describe`).
    pub description: String,
    /// The drive's error register 0x1001 at the time, a bit set (bit 0 generic, 1 current,
    /// 2 voltage, 3 temperature, 4 communication, 5 device profile, 7 manufacturer; no unit).
    pub error_register: u8,
    /// Arrival of the EMCY frame at the gateway, Unix time in s.
    pub t_s: f64,
}

/// `drive`: the CiA 402 drive's state as the bus shows it (with `--drive cia402`; no samples
/// without a drive): its NMT state from its heartbeat, its power drive state and velocity from
/// the TPDO the master maps statusword (0x6041) and velocity actual value (0x606C) into, and its
/// last EMCY. Published on every such TPDO (decimated by `--rate` like `sensors`, except a TPDO
/// whose statusword differs from the one before), and at once on a heartbeat that changes the
/// NMT state, a boot-up and an EMCY.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DrivePayload {
    /// Arrival at the gateway of the frame that made this sample (TPDO, heartbeat or EMCY),
    /// Unix time in s.
    pub t_s: f64,
    /// The drive's CANopen node-id, 1..=127 (no unit).
    #[schemars(range(min = 1, max = 127))]
    pub node_id: u8,
    /// The NMT state of the drive's last heartbeat, by name (`boot_up`, `pre_operational`,
    /// `operational`, `stopped`); `null` before the first heartbeat or boot-up.
    #[schemars(schema_with = "nmt_state_schema")]
    pub nmt_state: Option<String>,
    /// The power drive system state the last TPDO's statusword shows (CiA 402 figure 16), by name
    /// (`not_ready_to_switch_on`, `switch_on_disabled`, `ready_to_switch_on`, `switched_on`,
    /// `operation_enabled`, `quick_stop_active`, `fault_reaction_active`, `fault`); `null` before
    /// the first TPDO, or when the statusword shows none of the states of CiA 402 table 30.
    #[schemars(schema_with = "drive_state_schema")]
    pub state: Option<String>,
    /// The statusword 0x6041 of the last TPDO as sent, a bit set (no unit); `null` before the
    /// first TPDO.
    #[schemars(schema_with = "nullable_u16_schema")]
    pub statusword: Option<u16>,
    /// The velocity actual value 0x606C of the last TPDO in rad/s of the pump shaft (the drive's
    /// units divided by the drive configuration's `velocity_units_per_rad_s`); positive extends;
    /// `null` before the first TPDO.
    #[schemars(schema_with = "nullable_f64_schema")]
    pub velocity_actual_rad_s: Option<f64>,
    /// The drive's last EMCY since the gateway started; `null` before the first.
    #[schemars(schema_with = "nullable_emcy_schema")]
    pub last_emcy: Option<DriveEmcy>,
}

/// Frames received, by decode result: the [`FrameClass`] names.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FramesByClass {
    /// Valid, nothing lost (frames).
    pub ok: u64,
    /// Valid, but the counter jumped: frames were lost before it (frames).
    pub lost_frames: u64,
    /// Length does not match the message (frames).
    pub wrong_length: u64,
    /// CRC mismatch (frames).
    pub bad_crc: u64,
    /// Same counter as the last accepted frame: no new data (frames).
    pub repeated_counter: u64,
    /// The counter jumped by more than the receiver's `max_delta_counter`: not used (frames).
    pub wrong_sequence: u64,
    /// A signal outside its range (frames).
    pub out_of_range: u64,
    /// Identifier not in the protocol (frames).
    pub unknown_id: u64,
}

impl FramesByClass {
    fn slot(&mut self, class: FrameClass) -> &mut u64 {
        match class {
            FrameClass::Ok => &mut self.ok,
            FrameClass::LostFrames => &mut self.lost_frames,
            FrameClass::WrongLength => &mut self.wrong_length,
            FrameClass::BadCrc => &mut self.bad_crc,
            FrameClass::RepeatedCounter => &mut self.repeated_counter,
            FrameClass::WrongSequence => &mut self.wrong_sequence,
            FrameClass::OutOfRange => &mut self.out_of_range,
            FrameClass::UnknownId => &mut self.unknown_id,
        }
    }

    /// From counts indexed by [`FrameClass::index`].
    pub fn from_counts(counts: &[u64; FrameClass::COUNT]) -> Self {
        let mut by_class = Self::default();
        for class in FrameClass::ALL {
            *by_class.slot(class) = counts[class.index()];
        }
        by_class
    }

    /// The count of one class.
    pub fn get(&self, class: FrameClass) -> u64 {
        let mut copy = *self;
        *copy.slot(class)
    }
}

/// `bus`: the bus statistics, about once a second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BusPayload {
    /// When the window closed, Unix time in s.
    pub t_s: f64,
    /// Length of the window the rates and the load are over, in s (about 1).
    pub window_s: f64,
    /// Frames per second over the window, by identifier (`0x101`: three upper-case hex
    /// digits for an 11-bit identifier, eight for a 29-bit one), in 1/s; identifiers outside the
    /// protocol included.
    #[schemars(extend("propertyNames" = { "pattern": "^0x([0-9A-F]{3}|[0-9A-F]{8})$" }))]
    pub frames_per_s: BTreeMap<String, f64>,
    /// Worst-case (maximally stuffed) bus load over the window at `bitrate_bit_s`, as a fraction
    /// (1 = saturated; no unit).
    pub bus_load: f64,
    /// The bitrate the load assumes, in bit/s.
    pub bitrate_bit_s: f64,
    /// Frames received since the gateway started, by decode result (frames).
    pub frames_by_class: FramesByClass,
    /// Samples the gateway's publisher queue dropped since it started (samples).
    pub queue_drops: u64,
}

/// `raw`: one frame as a line of `candump -L` text, `(secs.micros) iface ID#DATA` with a
/// 3-digit (11-bit) or 8-digit (29-bit) identifier and up to 8 data bytes in upper-case hex; published as `text/plain`, not
/// JSON (the schema describes the text as a JSON string).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(transparent)]
pub struct RawPayload(
    /// The candump line, without a newline.
    #[schemars(pattern(r"^\([0-9]+\.[0-9]{6}\) [^ ]+ ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]{2}){0,8}$"))]
    pub String,
);

fn names_schema(names: impl IntoIterator<Item = &'static str>) -> Schema {
    let names: Vec<&str> = names.into_iter().collect();
    json_schema!({ "type": "string", "enum": names })
}

/// Every node, as [`StatusPayload::node`] names them.
const NODES: [NodeId; 2] = [NodeId::Plant, NodeId::Controller];

/// Every node state, as [`StatusPayload::state`] names them.
const STATES: [NodeState; 6] = NodeState::ALL;

/// Every NMT state a heartbeat carries, as [`DrivePayload::nmt_state`] names them.
pub const NMT_STATES: [NmtState; 4] =
    [NmtState::BootUp, NmtState::PreOperational, NmtState::Operational, NmtState::Stopped];

/// The name of an NMT state in [`DrivePayload::nmt_state`].
pub fn nmt_state_name(state: NmtState) -> &'static str {
    match state {
        NmtState::BootUp => "boot_up",
        NmtState::PreOperational => "pre_operational",
        NmtState::Operational => "operational",
        NmtState::Stopped => "stopped",
    }
}

/// Every CiA 402 power drive system state, as [`DrivePayload::state`] names them.
pub const DRIVE_STATES: [DriveState; 8] = [
    DriveState::NotReadyToSwitchOn,
    DriveState::SwitchOnDisabled,
    DriveState::ReadyToSwitchOn,
    DriveState::SwitchedOn,
    DriveState::OperationEnabled,
    DriveState::QuickStopActive,
    DriveState::FaultReactionActive,
    DriveState::Fault,
];

/// The name of a CiA 402 state in [`DrivePayload::state`]: the canopen crate's own name
/// (`Display`), in snake case.
pub fn drive_state_name(state: DriveState) -> &'static str {
    match state {
        DriveState::NotReadyToSwitchOn => "not_ready_to_switch_on",
        DriveState::SwitchOnDisabled => "switch_on_disabled",
        DriveState::ReadyToSwitchOn => "ready_to_switch_on",
        DriveState::SwitchedOn => "switched_on",
        DriveState::OperationEnabled => "operation_enabled",
        DriveState::QuickStopActive => "quick_stop_active",
        DriveState::FaultReactionActive => "fault_reaction_active",
        DriveState::Fault => "fault",
    }
}

/// A name of `names` or `null`.
fn nullable_names_schema(names: impl IntoIterator<Item = &'static str>) -> Schema {
    let mut names: Vec<serde_json::Value> = names.into_iter().map(serde_json::Value::from).collect();
    names.push(serde_json::Value::Null);
    json_schema!({ "type": ["string", "null"], "enum": names })
}

fn nmt_state_schema(_: &mut SchemaGenerator) -> Schema {
    nullable_names_schema(NMT_STATES.map(nmt_state_name))
}

fn drive_state_schema(_: &mut SchemaGenerator) -> Schema {
    nullable_names_schema(DRIVE_STATES.map(drive_state_name))
}

/// The E2E counter or `null`, and required (see [`nullable_gains_schema`]).
fn nullable_counter_schema(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": ["integer", "null"], "format": "uint8", "minimum": 0, "maximum": 15 })
}

fn nullable_u16_schema(generator: &mut SchemaGenerator) -> Schema {
    generator.subschema_for::<Option<u16>>()
}

fn nullable_f64_schema(generator: &mut SchemaGenerator) -> Schema {
    generator.subschema_for::<Option<f64>>()
}

fn nullable_emcy_schema(generator: &mut SchemaGenerator) -> Schema {
    generator.subschema_for::<Option<DriveEmcy>>()
}

/// `Gains` or `null`, and required all the same (schemars leaves an `Option` field out of
/// `required`; the gateway always writes both gains, `null` until the first frame).
fn nullable_gains_schema(generator: &mut SchemaGenerator) -> Schema {
    generator.subschema_for::<Option<Gains>>()
}

fn algorithm_schema(_: &mut SchemaGenerator) -> Schema {
    names_schema(AlgorithmId::ALL.map(AlgorithmId::name))
}

fn node_schema(_: &mut SchemaGenerator) -> Schema {
    names_schema(NODES.map(NodeId::name))
}

fn state_schema(_: &mut SchemaGenerator) -> Schema {
    names_schema(STATES.map(NodeState::name))
}

fn trip_cause_schema(_: &mut SchemaGenerator) -> Schema {
    names_schema(TripCause::ALL.map(TripCause::name))
}

fn faults_schema(_: &mut SchemaGenerator) -> Schema {
    let item = names_schema(fault::ALL.map(|(_, name)| name));
    json_schema!({ "type": "array", "items": item, "uniqueItems": true })
}

/// A sample's payload, typed by its key.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// `sensors`.
    Sensors(SensorsPayload),
    /// `command`.
    Command(CommandPayload),
    /// `controller`.
    Controller(ControllerPayload),
    /// `status/plant` or `status/controller`, by [`StatusPayload::node`].
    Status(StatusPayload),
    /// `drive`.
    Drive(DrivePayload),
    /// `bus`.
    Bus(BusPayload),
    /// `raw`.
    Raw(RawPayload),
}

fn json(value: &impl Serialize) -> String {
    // Cannot fail: every map has string keys and every Serialize impl is derived (a non-finite
    // number would become `null`, which the schema rejects).
    serde_json::to_string(value).unwrap_or_default()
}

impl Payload {
    /// The key this payload is published under.
    pub fn key(&self) -> Key {
        match self {
            Payload::Sensors(_) => Key::Sensors,
            Payload::Command(_) => Key::Command,
            Payload::Controller(_) => Key::Controller,
            Payload::Status(s) => match s.node {
                NodeId::Plant => Key::StatusPlant,
                NodeId::Controller => Key::StatusController,
            },
            Payload::Drive(_) => Key::Drive,
            Payload::Bus(_) => Key::Bus,
            Payload::Raw(_) => Key::Raw,
        }
    }

    /// The text that goes on the wire: compact JSON, or for [`Key::Raw`] the candump line
    /// itself.
    pub fn to_text(&self) -> String {
        match self {
            Payload::Sensors(p) => json(p),
            Payload::Command(p) => json(p),
            Payload::Controller(p) => json(p),
            Payload::Status(p) => json(p),
            Payload::Drive(p) => json(p),
            Payload::Bus(p) => json(p),
            Payload::Raw(p) => p.0.clone(),
        }
    }

    /// Reads a sample received under `key` (JSON, or candump text for [`Key::Raw`]). A
    /// `status/<node>` payload must name the key's node.
    pub fn decode(key: Key, bytes: &[u8]) -> Result<Payload, serde_json::Error> {
        let payload = match key {
            Key::Sensors => Payload::Sensors(serde_json::from_slice(bytes)?),
            Key::Command => Payload::Command(serde_json::from_slice(bytes)?),
            Key::Controller => Payload::Controller(serde_json::from_slice(bytes)?),
            Key::StatusPlant | Key::StatusController => Payload::Status(serde_json::from_slice(bytes)?),
            Key::Drive => Payload::Drive(serde_json::from_slice(bytes)?),
            Key::Bus => Payload::Bus(serde_json::from_slice(bytes)?),
            Key::Raw => Payload::Raw(RawPayload(
                std::str::from_utf8(bytes).map_err(<serde_json::Error as serde::de::Error>::custom)?.to_string(),
            )),
        };
        if payload.key() != key {
            return Err(serde::de::Error::custom(format!(
                "a {} payload under {}",
                payload.key().suffix(),
                key.suffix()
            )));
        }
        Ok(payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_index_their_own_position_and_round_trip_their_suffix() {
        for (i, key) in Key::ALL.into_iter().enumerate() {
            assert_eq!(key.index(), i);
            assert_eq!(Key::from_suffix(key.suffix()), Some(key));
        }
        assert_eq!(Key::StatusPlant.schema_file(), "status-plant.json");
        assert_eq!(Key::from_suffix("alive/gateway"), None);
    }

    /// The schemas list names from the protocol's own lists; serde must spell them the same.
    #[test]
    fn enum_names_in_the_schema_are_the_ones_serde_writes() {
        // exhaustive: a new node or state fails to compile here until NODES or STATES has it
        let _ = |n: NodeId| match n {
            NodeId::Plant | NodeId::Controller => (),
        };
        let _ = |s: NodeState| match s {
            NodeState::Init
            | NodeState::Running
            | NodeState::SafeStop
            | NodeState::Fault
            | NodeState::Disabled
            | NodeState::Holding => (),
        };
        for n in NODES {
            assert_eq!(serde_json::to_value(n).ok(), Some(serde_json::json!(n.name())));
        }
        for s in STATES {
            assert_eq!(serde_json::to_value(s).ok(), Some(serde_json::json!(s.name())));
        }
        for a in AlgorithmId::ALL {
            assert_eq!(serde_json::to_value(a).ok(), Some(serde_json::json!(a.name())));
        }
        for c in TripCause::ALL {
            assert_eq!(serde_json::to_value(c).ok(), Some(serde_json::json!(c.name())));
        }
        let classes = serde_json::to_value(FramesByClass::default()).unwrap_or_default();
        let fields: Vec<&str> = classes.as_object().map(|o| o.keys().map(String::as_str).collect()).unwrap_or_default();
        let mut names: Vec<&str> = FrameClass::ALL.map(FrameClass::name).to_vec();
        names.sort_unstable();
        assert_eq!(fields, names, "FramesByClass has one field per FrameClass, named alike");
    }

    /// The drive's names: one per state of the canopen crate, the crate's own names in snake
    /// case, and each list complete.
    #[test]
    fn drive_and_nmt_names_cover_every_state() {
        // exhaustive: a new state fails to compile here until the lists have it
        let _ = |s: DriveState| match s {
            DriveState::NotReadyToSwitchOn
            | DriveState::SwitchOnDisabled
            | DriveState::ReadyToSwitchOn
            | DriveState::SwitchedOn
            | DriveState::OperationEnabled
            | DriveState::QuickStopActive
            | DriveState::FaultReactionActive
            | DriveState::Fault => (),
        };
        let _ = |s: NmtState| match s {
            NmtState::BootUp | NmtState::PreOperational | NmtState::Operational | NmtState::Stopped => (),
        };
        for s in DRIVE_STATES {
            assert_eq!(drive_state_name(s), s.to_string().replace(' ', "_"));
        }
        let mut names: Vec<&str> = DRIVE_STATES.map(drive_state_name).to_vec();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), DRIVE_STATES.len());
        for (s, byte) in NMT_STATES.into_iter().zip([0x00, 0x7F, 0x05, 0x04]) {
            assert_eq!(NmtState::from_byte(byte), Some(s));
        }
        let mut names: Vec<&str> = NMT_STATES.map(nmt_state_name).to_vec();
        names.sort_unstable();
        assert_eq!(names, ["boot_up", "operational", "pre_operational", "stopped"]);
    }

    #[test]
    fn frames_by_class_follow_the_class_index() {
        let counts: [u64; FrameClass::COUNT] = std::array::from_fn(|i| 10 + i as u64);
        let by_class = FramesByClass::from_counts(&counts);
        for class in FrameClass::ALL {
            assert_eq!(by_class.get(class), counts[class.index()]);
        }
    }

    #[test]
    fn a_payload_decodes_only_under_its_own_key() {
        let status = Payload::Status(StatusPayload {
            t_s: 1.0,
            node: NodeId::Plant,
            state: NodeState::Running,
            trip_cause: TripCause::None,
            fault_code: 0,
            faults: vec![],
        });
        let text = status.to_text();
        assert_eq!(Payload::decode(Key::StatusPlant, text.as_bytes()).ok(), Some(status));
        assert!(Payload::decode(Key::StatusController, text.as_bytes()).is_err());
        assert!(Payload::decode(Key::Sensors, text.as_bytes()).is_err(), "unknown fields are rejected");
        let drive = Payload::Drive(DrivePayload {
            t_s: 2.0,
            node_id: 4,
            nmt_state: None,
            state: Some("fault".into()),
            statusword: Some(0x0008),
            velocity_actual_rad_s: Some(-1.5),
            last_emcy: Some(DriveEmcy {
                code: 0x3210,
                description: "DC link over-voltage".into(),
                error_register: 5,
                t_s: 1.5,
            }),
        });
        let text = drive.to_text();
        assert!(text.contains(r#""nmt_state":null"#), "unknown fields are written as null: {text}");
        assert_eq!(Payload::decode(Key::Drive, text.as_bytes()).ok(), Some(drive));
        assert!(Payload::decode(Key::Drive, br#"{"t_s":1.0,"node_id":4,"rpm":3}"#).is_err(), "unknown fields");
        let raw = Payload::decode(Key::Raw, b"(1.000000) vcan0 101#00").ok();
        assert_eq!(raw, Some(Payload::Raw(RawPayload("(1.000000) vcan0 101#00".into()))));
    }
}
