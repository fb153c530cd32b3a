//! The map file, and building a [`SensorMap`] from it and its DBC.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, OnceLock};

use can_dbc::{AttributeValue, Dbc, MessageId, MultiplexIndicator};
use ehps_protocol::e2e::{DataIdList, COUNTER_MAX, COUNTER_MODULUS};
use ehps_protocol::{MAX_EXTENDED_ID, MAX_STANDARD_ID};
use serde::Deserialize;

use crate::layout::SignalLayout;
use crate::units::{length_factor, pressure_factor, LENGTH_UNITS, PRESSURE_UNITS};
use crate::{Role, SensorDecoder, SensorEncoder, SensorMapError};

/// The DBC message attribute that carries a profile 2 data ID list: 16 hex bytes separated by
/// spaces, `DataIDList[0]` first (as `ehps_protocol::dbc` writes it).
pub const DATA_ID_LIST_ATTRIBUTE: &str = "E2EDataIDList";

/// The only E2E profile supported.
pub const PROFILE_P02: &str = "autosar_p02";

/// The default largest counter jump still used (as `ehps_protocol::E2eConfig`'s).
pub const DEFAULT_MAX_DELTA_COUNTER: u8 = 3;

const NATIVE_MAP: &str = include_str!("../../config/sensor-map-native.toml");
const NATIVE_DBC: &str = include_str!("../../protocol/ehps.dbc");

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    dbc: String,
    position: RoleFile,
    p1: RoleFile,
    p2: RoleFile,
    #[serde(default)]
    messages: BTreeMap<String, MessageFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RoleFile {
    message: String,
    signal: String,
    scale: Option<f64>,
    offset: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct MessageFile {
    timeout_s: Option<f64>,
    e2e: Option<E2eFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct E2eFile {
    profile: String,
    crc_signal: String,
    counter_signal: String,
    data_id_list: Option<Vec<i64>>,
    max_delta_counter: Option<i64>,
}

/// One message the map listens to (and the encoder sends).
#[derive(Debug, Clone, PartialEq)]
pub struct MessageInfo {
    /// Name as in the DBC.
    pub name: Arc<str>,
    /// The identifier: 11 bits, or 29 bits when `extended`.
    pub id: u32,
    /// True for a 29-bit identifier (the DBC writes it with bit 31 set).
    pub extended: bool,
    /// Data length in bytes (the DBC's message size, at most 8).
    pub size: u8,
    /// AUTOSAR E2E profile 2 protection, when configured.
    pub e2e: Option<E2eInfo>,
    /// The timeout (`timeout_s`) in µs, when configured.
    pub timeout_us: Option<u64>,
}

/// A message's E2E profile 2 settings (CRC in byte 0, counter in the low nibble of byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2eInfo {
    /// `DataIDList[counter]`, the byte appended to the CRC.
    pub data_id_list: DataIdList,
    /// Largest counter jump still used, 1..=15.
    pub max_delta_counter: u8,
}

/// Where a role's value comes from and how it becomes SI.
#[derive(Debug, Clone, PartialEq)]
pub struct RoleBinding {
    /// The role.
    pub role: Role,
    /// The message (DBC name).
    pub message: Arc<str>,
    /// The signal (DBC name).
    pub signal: String,
    /// The signal's unit as the DBC writes it.
    pub unit: String,
    /// SI = physical · scale + offset: the map's `scale`, or else the unit's factor.
    pub scale: f64,
    /// SI = physical · scale + offset: the map's `offset`, or else 0.
    pub offset: f64,
}

#[derive(Debug, Clone)]
pub(crate) struct RoleSignal {
    pub role: Role,
    pub layout: SignalLayout,
    pub scale: f64,
    pub offset: f64,
}

#[derive(Debug, Clone)]
pub(crate) struct CompiledMessage {
    pub info: MessageInfo,
    pub roles: Vec<RoleSignal>,
    /// The CRC and counter signals, only to report their values (the codec reads byte 0 and the
    /// low nibble of byte 1 directly, which the layout check makes the same).
    pub e2e_signals: Vec<SignalLayout>,
}

#[derive(Debug, Clone)]
pub(crate) struct Compiled {
    pub origin: String,
    pub dbc: String,
    pub messages: Vec<CompiledMessage>,
    pub bindings: Vec<RoleBinding>,
    /// Built by [`SensorMap::native`]: its `Sensors` identifier is the node's `[ids] sensors`,
    /// not a DBC of the user's.
    pub native: bool,
}

impl Compiled {
    pub fn find(&self, id: u32, extended: bool) -> Option<usize> {
        self.messages.iter().position(|m| m.info.id == id && m.info.extended == extended)
    }
}

/// The user's sensor layout: which DBC signal carries the position and each chamber pressure,
/// how each converts to SI, and the E2E protection and timeout of each message.
///
/// Cheap to clone (shared); build decoders and encoders from it.
#[derive(Debug, Clone)]
pub struct SensorMap {
    inner: Arc<Compiled>,
}

/// The text of a DBC file: UTF-8, or else (a DBC written by the usual tools is cp1252) one
/// character per byte, which reads `µ` (0xB5) right.
fn dbc_text(bytes: Vec<u8>) -> String {
    match String::from_utf8(bytes) {
        Ok(text) => text,
        Err(e) => e.into_bytes().iter().map(|&b| char::from(b)).collect(),
    }
}

impl SensorMap {
    /// Reads the map file at `path` and the DBC it names (`dbc`, relative to the map file's
    /// directory) and builds the map.
    pub fn load(path: &Path) -> Result<SensorMap, SensorMapError> {
        let map_text =
            std::fs::read_to_string(path).map_err(|source| SensorMapError::Io { path: path.to_path_buf(), source })?;
        let origin = path.display().to_string();
        let file = parse_map_file(&map_text, &origin)?;
        let dbc_path = path.parent().unwrap_or(Path::new(".")).join(&file.dbc);
        let bytes = std::fs::read(&dbc_path).map_err(|source| SensorMapError::Io { path: dbc_path.clone(), source })?;
        compile(file, &dbc_text(bytes), origin, dbc_path.display().to_string())
    }

    /// Builds the map from the map file's text and the DBC's text; `origin` names the map in
    /// errors (the DBC is named as the map's `dbc` key writes it).
    pub fn parse(map_toml: &str, dbc_text: &str, origin: &str) -> Result<SensorMap, SensorMapError> {
        let file = parse_map_file(map_toml, origin)?;
        let dbc = file.dbc.clone();
        compile(file, dbc_text, origin.to_string(), dbc)
    }

    /// The native protocol as a map: `config/sensor-map-native.toml` over `protocol/ehps.dbc`
    /// (both compiled in): message `Sensors` (0x101), E2E profile 2 with the DBC's data ID list,
    /// `max_delta_counter` 3, no timeout. Decodes exactly as `ehps_protocol::E2eReceiver` does.
    pub fn native() -> SensorMap {
        static NATIVE: OnceLock<SensorMap> = OnceLock::new();
        NATIVE
            .get_or_init(|| {
                // both texts are compiled in and a unit test parses them
                let map = SensorMap::parse(NATIVE_MAP, NATIVE_DBC, "config/sensor-map-native.toml")
                    .expect("the native sensor map parses");
                SensorMap { inner: Arc::new(Compiled { native: true, ..(*map.inner).clone() }) }
            })
            .clone()
    }

    /// The native map with `Sensors` under another 11-bit identifier (a node whose
    /// `[ids] sensors` moved); the data ID list stays the message's.
    pub fn native_at(sensors_id: u16) -> Result<SensorMap, SensorMapError> {
        SensorMap::native().with_message_id("Sensors", u32::from(sensors_id), false)
    }

    /// The same map with `message` under another identifier (11-bit, or 29-bit when
    /// `extended`); fails for an identifier out of range or already used by another message of
    /// the map, or a message the map does not use.
    pub fn with_message_id(&self, message: &str, id: u32, extended: bool) -> Result<SensorMap, SensorMapError> {
        let Some(index) = self.inner.messages.iter().position(|m| &*m.info.name == message) else {
            return Err(SensorMapError::UnknownMessage {
                context: "with_message_id".into(),
                message: message.into(),
                dbc: self.inner.dbc.clone(),
            });
        };
        check_id_range(message, id, extended)?;
        if let Some(other) = self.inner.messages.iter().find(|m| m.info.id == id && m.info.extended == extended) {
            if &*other.info.name != message {
                return Err(duplicate_id(message, &other.info));
            }
        }
        let mut messages = self.inner.messages.clone();
        messages[index].info.id = id;
        messages[index].info.extended = extended;
        let inner = Compiled {
            origin: self.inner.origin.clone(),
            dbc: self.inner.dbc.clone(),
            messages,
            bindings: self.inner.bindings.clone(),
            native: self.inner.native,
        };
        Ok(SensorMap { inner: Arc::new(inner) })
    }

    /// The same map with every E2E-protected message taking `max_delta_counter` (1..=15) as its
    /// largest counter jump (a node's `[e2e]` setting applied to the native map).
    pub fn with_max_delta_counter(&self, max_delta_counter: u8) -> Result<SensorMap, SensorMapError> {
        let mut messages = self.inner.messages.clone();
        for m in &mut messages {
            if let Some(e2e) = &mut m.info.e2e {
                if !(1..=COUNTER_MAX).contains(&max_delta_counter) {
                    return Err(SensorMapError::BadMaxDeltaCounter {
                        message: m.info.name.to_string(),
                        value: i64::from(max_delta_counter),
                    });
                }
                e2e.max_delta_counter = max_delta_counter;
            }
        }
        let inner = Compiled {
            origin: self.inner.origin.clone(),
            dbc: self.inner.dbc.clone(),
            messages,
            bindings: self.inner.bindings.clone(),
            native: self.inner.native,
        };
        Ok(SensorMap { inner: Arc::new(inner) })
    }

    /// Whether this is the native protocol's map ([`SensorMap::native`] or
    /// [`SensorMap::native_at`]), whose `Sensors` identifier a node's settings choose, rather than
    /// a map loaded from the user's files (the shipped `config/sensor-map-native.toml` among them).
    pub fn is_native(&self) -> bool {
        self.inner.native
    }

    /// The messages the map listens to and sends, in the order the encoder sends them (the
    /// position's first), for collision checks against the other users of the bus.
    pub fn messages(&self) -> impl ExactSizeIterator<Item = &MessageInfo> + '_ {
        self.inner.messages.iter().map(|m| &m.info)
    }

    /// Where `role` comes from and how it converts.
    pub fn binding(&self, role: Role) -> &RoleBinding {
        &self.inner.bindings[role.index()]
    }

    /// The map's name in messages (its path, or the origin given to [`SensorMap::parse`]).
    pub fn origin(&self) -> &str {
        &self.inner.origin
    }

    /// The DBC's name in messages.
    pub fn dbc(&self) -> &str {
        &self.inner.dbc
    }

    /// Whether `frame` is one of the map's messages (same identifier and format).
    pub fn is_mine(&self, frame: &ehps_protocol::CanFrame) -> bool {
        self.inner.find(frame.id(), frame.is_extended()).is_some()
    }

    /// The physical values (DBC units, before the role's conversion) of the map's signals in a
    /// frame — roles, then CRC and counter — unchecked, for diagnostics and golden files; `None`
    /// for a frame that is not the map's.
    pub fn signal_values(&self, frame: &ehps_protocol::CanFrame) -> Option<Vec<(&str, f64)>> {
        let m = &self.inner.messages[self.inner.find(frame.id(), frame.is_extended())?];
        let data = frame.padded();
        let roles = m.roles.iter().map(|r| &r.layout);
        Some(roles.chain(m.e2e_signals.iter()).map(|s| (s.name.as_str(), s.physical(s.read_raw(data)))).collect())
    }

    /// A decoder with no history.
    pub fn decoder(&self) -> SensorDecoder {
        SensorDecoder::new(self.inner.clone())
    }

    /// An encoder with every counter at 0.
    pub fn encoder(&self) -> SensorEncoder {
        SensorEncoder::new(self.inner.clone())
    }
}

fn parse_map_file(text: &str, origin: &str) -> Result<MapFile, SensorMapError> {
    toml::from_str(text).map_err(|e| SensorMapError::MapSyntax {
        origin: origin.to_string(),
        reason: e.to_string().trim_end().to_string(),
    })
}

fn check_id_range(message: &str, id: u32, extended: bool) -> Result<(), SensorMapError> {
    let (max, what) = if extended { (MAX_EXTENDED_ID, "29") } else { (u32::from(MAX_STANDARD_ID), "11") };
    if id > max {
        return Err(SensorMapError::BadId {
            message: message.into(),
            reason: format!("identifier 0x{id:X} does not fit in {what} bits (max 0x{max:X})"),
        });
    }
    Ok(())
}

fn duplicate_id(message: &str, other: &MessageInfo) -> SensorMapError {
    SensorMapError::BadId {
        message: message.into(),
        reason: format!(
            "identifier 0x{:X} ({}) is also message {}'s",
            other.id,
            if other.extended { "29-bit" } else { "11-bit" },
            other.name
        ),
    }
}

/// The identifiers of `BO_` lines as written, by message name: can-dbc keeps only 16 bits of a
/// standard identifier, so one above 0x7FF written without bit 31 would silently become another.
fn raw_ids(dbc_text: &str) -> HashMap<&str, u64> {
    let mut ids = HashMap::new();
    for line in dbc_text.lines() {
        let mut words = line.split_whitespace();
        if words.next() != Some("BO_") {
            continue;
        }
        let (Some(id), Some(name)) = (words.next(), words.next()) else { continue };
        let name = name.split(':').next().unwrap_or(name);
        if let Ok(id) = id.parse::<u64>() {
            ids.entry(name).or_insert(id);
        }
    }
    ids
}

/// The identifier of a message, checked against what the DBC line says.
fn message_id(name: &str, parsed: MessageId, raw: Option<u64>) -> Result<(u32, bool), SensorMapError> {
    const EXTENDED_FLAG: u64 = 1 << 31;
    let bad = |reason: String| SensorMapError::BadId { message: name.into(), reason };
    match raw {
        Some(raw) if raw & EXTENDED_FLAG != 0 => {
            let id = raw & !EXTENDED_FLAG;
            if id > u64::from(MAX_EXTENDED_ID) {
                return Err(bad(format!(
                    "DBC identifier {raw} (0x{raw:X}) without bit 31 is 0x{id:X}, more than 29 bits"
                )));
            }
            Ok((id as u32, true))
        }
        Some(raw) if raw > u64::from(MAX_STANDARD_ID) => Err(bad(format!(
            "DBC identifier {raw} (0x{raw:X}) is above 0x7FF without bit 31 set; a 29-bit identifier is \
             written as 0x80000000 + id ({})",
            raw | EXTENDED_FLAG
        ))),
        Some(raw) => Ok((raw as u32, false)),
        None => match parsed {
            MessageId::Standard(id) if id > MAX_STANDARD_ID => {
                Err(bad(format!("standard identifier 0x{id:X} is above 0x7FF")))
            }
            MessageId::Standard(id) => Ok((u32::from(id), false)),
            MessageId::Extended(id) => Ok((id, true)),
        },
    }
}

struct Context<'a> {
    dbc: &'a Dbc,
    dbc_name: &'a str,
}

impl<'a> Context<'a> {
    fn message(&self, context: &str, name: &str) -> Result<&'a can_dbc::Message, SensorMapError> {
        let mut found = self.dbc.messages.iter().filter(|m| m.name == name);
        let first = found.next().ok_or_else(|| SensorMapError::UnknownMessage {
            context: context.into(),
            message: name.into(),
            dbc: self.dbc_name.into(),
        })?;
        if found.next().is_some() {
            return Err(SensorMapError::AmbiguousMessage { message: name.into(), dbc: self.dbc_name.into() });
        }
        Ok(first)
    }

    /// The layout of a plain (not multiplexed) signal of `message`.
    fn signal(&self, context: &str, message: &can_dbc::Message, name: &str) -> Result<SignalLayout, SensorMapError> {
        let signal = message.signals.iter().find(|s| s.name == name).ok_or_else(|| SensorMapError::UnknownSignal {
            context: context.into(),
            message: message.name.clone(),
            signal: name.into(),
            dbc: self.dbc_name.into(),
        })?;
        let indicator = match signal.multiplexer_indicator {
            MultiplexIndicator::Plain => None,
            MultiplexIndicator::Multiplexor => Some("M, the multiplexor".to_string()),
            MultiplexIndicator::MultiplexedSignal(v) => Some(format!("m{v}")),
            MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => Some(format!("m{v}M")),
        };
        let extended_mux =
            self.dbc.extended_multiplex.iter().any(|x| x.message_id == message.id && x.signal_name == name);
        if let Some(indicator) = indicator.or(extended_mux.then(|| "extended multiplexing, SG_MUL_VAL_".into())) {
            return Err(SensorMapError::Multiplexed {
                context: context.into(),
                message: message.name.clone(),
                signal: name.into(),
                indicator,
            });
        }
        let value_type = self.dbc.extended_value_type_for_signal(message.id, name).copied();
        SignalLayout::new(signal, value_type, message.size).map_err(|reason| SensorMapError::UnsupportedSignal {
            context: context.into(),
            message: message.name.clone(),
            signal: name.into(),
            reason,
        })
    }

    fn data_id_attribute(&self, message: &can_dbc::Message) -> Option<&'a AttributeValue> {
        self.dbc
            .attribute_values_message
            .iter()
            .find(|a| a.name == DATA_ID_LIST_ATTRIBUTE && a.message_id == message.id)
            .map(|a| &a.value)
    }
}

fn role_signal(
    ctx: &Context<'_>,
    role: Role,
    file: &RoleFile,
    message: &can_dbc::Message,
) -> Result<RoleSignal, SensorMapError> {
    let layout = ctx.signal(role.name(), message, &file.signal)?;
    for (key, value) in [("scale", file.scale), ("offset", file.offset)] {
        if let Some(v) = value {
            if !v.is_finite() || (key == "scale" && v == 0.0) {
                let extra = if key == "scale" { " other than 0" } else { "" };
                return Err(SensorMapError::BadScale { role, key, value: v, extra });
            }
        }
    }
    let scale = match file.scale {
        Some(scale) => scale,
        None => {
            let (factor, kind, known) = match role {
                Role::Position => (length_factor(&layout.unit), "length", LENGTH_UNITS),
                Role::P1 | Role::P2 => (pressure_factor(&layout.unit), "pressure", PRESSURE_UNITS),
            };
            factor.ok_or_else(|| SensorMapError::UnitNotConvertible {
                role,
                message: message.name.clone(),
                signal: file.signal.clone(),
                unit: layout.unit.clone(),
                kind,
                known,
            })?
        }
    };
    Ok(RoleSignal { role, layout, scale, offset: file.offset.unwrap_or(0.0) })
}

fn parse_data_id_list(message: &str, values: &[i64], source: &str) -> Result<DataIdList, SensorMapError> {
    let bad = |reason: String| SensorMapError::BadDataIdList { message: message.into(), reason };
    if values.len() != COUNTER_MODULUS {
        return Err(bad(format!(
            "{source} has {} entries, profile 2 needs {COUNTER_MODULUS} (one per counter value)",
            values.len()
        )));
    }
    let mut list = [0u8; COUNTER_MODULUS];
    for (i, (slot, &v)) in list.iter_mut().zip(values).enumerate() {
        *slot = u8::try_from(v).map_err(|_| bad(format!("{source}[{i}] = {v} is not a byte (0..=255)")))?;
    }
    Ok(list)
}

fn dbc_data_id_list(ctx: &Context<'_>, message: &can_dbc::Message) -> Result<DataIdList, SensorMapError> {
    let name = message.name.as_str();
    let source = format!("the DBC's {DATA_ID_LIST_ATTRIBUTE} attribute");
    let bad = |reason: String| SensorMapError::BadDataIdList { message: name.into(), reason };
    let text = match ctx.data_id_attribute(message) {
        Some(AttributeValue::String(text)) => text,
        Some(other) => return Err(bad(format!("{source} is {other:?}, not a string of 16 hex bytes"))),
        None => {
            return Err(bad(format!(
                "no data_id_list in the map and no BA_ \"{DATA_ID_LIST_ATTRIBUTE}\" BO_ {} \"..\" in DBC {}",
                message.id.raw(),
                ctx.dbc_name
            )))
        }
    };
    let mut values = Vec::new();
    for word in text.split_whitespace() {
        let digits = word.strip_prefix("0x").or_else(|| word.strip_prefix("0X")).unwrap_or(word);
        let v = u8::from_str_radix(digits, 16)
            .map_err(|_| bad(format!("{source} {text:?}: {word:?} is not a hex byte")))?;
        values.push(i64::from(v));
    }
    parse_data_id_list(name, &values, &format!("{source} {text:?}"))
}

/// Checks that the CRC and counter signals sit where profile 2 puts them.
fn check_p02_signal(
    message: &str,
    key: &str,
    layout: &SignalLayout,
    bytes: [u8; 8],
    place: &str,
) -> Result<(), SensorMapError> {
    if layout.byte_masks() != bytes || !layout.is_raw_unsigned() {
        return Err(SensorMapError::E2eLayout {
            message: message.into(),
            reason: format!(
                "{key} {:?} must be {place}, unsigned, factor 1, offset 0 (AUTOSAR profile 2 fixes this layout); \
                 it covers bytes {:02X?}",
                layout.name,
                layout.byte_masks()
            ),
        });
    }
    Ok(())
}

fn compile(file: MapFile, dbc_text: &str, origin: String, dbc_name: String) -> Result<SensorMap, SensorMapError> {
    let dbc = Dbc::try_from(dbc_text).map_err(|e| SensorMapError::DbcSyntax {
        dbc: dbc_name.clone(),
        reason: e.to_string().trim_end().to_string(),
    })?;
    let raw = raw_ids(dbc_text);
    let ctx = Context { dbc: &dbc, dbc_name: &dbc_name };

    let mut messages: Vec<(&can_dbc::Message, CompiledMessage)> = Vec::new();
    let mut bindings = Vec::new();
    for (role, role_file) in [(Role::Position, &file.position), (Role::P1, &file.p1), (Role::P2, &file.p2)] {
        let dbc_message = ctx.message(role.name(), &role_file.message)?;
        let index = match messages.iter().position(|(m, _)| std::ptr::eq(*m, dbc_message)) {
            Some(i) => i,
            None => {
                let name = dbc_message.name.as_str();
                if dbc_message.size > 8 {
                    return Err(SensorMapError::UnsupportedMessage {
                        message: name.into(),
                        reason: format!("{} bytes; classic CAN carries at most 8", dbc_message.size),
                    });
                }
                let (id, extended) = message_id(name, dbc_message.id, raw.get(name).copied())?;
                let info = MessageInfo {
                    name: Arc::from(name),
                    id,
                    extended,
                    size: dbc_message.size as u8,
                    e2e: None,
                    timeout_us: None,
                };
                messages.push((dbc_message, CompiledMessage { info, roles: Vec::new(), e2e_signals: Vec::new() }));
                messages.len() - 1
            }
        };
        let signal = role_signal(&ctx, role, role_file, dbc_message)?;
        let compiled = &mut messages[index].1;
        if let Some(first) = compiled.roles.iter().find(|r| r.layout.name == signal.layout.name) {
            return Err(SensorMapError::DuplicateSignal {
                message: dbc_message.name.clone(),
                signal: signal.layout.name.clone(),
                first: first.role.name().into(),
                second: role.name().into(),
            });
        }
        bindings.push(RoleBinding {
            role,
            message: compiled.info.name.clone(),
            signal: signal.layout.name.clone(),
            unit: signal.layout.unit.clone(),
            scale: signal.scale,
            offset: signal.offset,
        });
        compiled.roles.push(signal);
    }

    for (name, settings) in &file.messages {
        let context = format!("messages.{name}");
        let dbc_message = ctx.message(&context, name)?;
        let Some((_, compiled)) = messages.iter_mut().find(|(m, _)| std::ptr::eq(*m, dbc_message)) else {
            return Err(SensorMapError::UnusedMessage { message: name.clone() });
        };
        if let Some(t) = settings.timeout_s {
            let us = (t * 1e6).round();
            if !t.is_finite() || !(1.0..=3.6e9).contains(&us) {
                return Err(SensorMapError::BadTimeout { message: name.clone(), value: t });
            }
            compiled.info.timeout_us = Some(us as u64);
        }
        if let Some(e2e) = &settings.e2e {
            if e2e.profile != PROFILE_P02 {
                return Err(SensorMapError::UnknownE2eProfile { message: name.clone(), profile: e2e.profile.clone() });
            }
            let crc = ctx.signal(&format!("{context}.e2e.crc_signal"), dbc_message, &e2e.crc_signal)?;
            let counter = ctx.signal(&format!("{context}.e2e.counter_signal"), dbc_message, &e2e.counter_signal)?;
            if crc.name == counter.name {
                return Err(SensorMapError::DuplicateSignal {
                    message: name.clone(),
                    signal: crc.name.clone(),
                    first: "crc_signal".into(),
                    second: "counter_signal".into(),
                });
            }
            check_p02_signal(name, "crc_signal", &crc, [0xFF, 0, 0, 0, 0, 0, 0, 0], "byte 0 (8 bits)")?;
            check_p02_signal(
                name,
                "counter_signal",
                &counter,
                [0, 0x0F, 0, 0, 0, 0, 0, 0],
                "the low nibble of byte 1 (4 bits)",
            )?;
            for r in &compiled.roles {
                if r.layout.name == crc.name || r.layout.name == counter.name {
                    let what = if r.layout.name == crc.name { "crc_signal" } else { "counter_signal" };
                    return Err(SensorMapError::DuplicateSignal {
                        message: name.clone(),
                        signal: r.layout.name.clone(),
                        first: r.role.name().into(),
                        second: what.into(),
                    });
                }
                let overlap = r.layout.byte_masks().iter().take(2).zip([0xFFu8, 0x0F]).any(|(a, b)| a & b != 0);
                if overlap {
                    return Err(SensorMapError::E2eLayout {
                        message: name.clone(),
                        reason: format!(
                            "{} signal {:?} overlaps the CRC (byte 0) or the counter (low nibble of byte 1)",
                            r.role.name(),
                            r.layout.name
                        ),
                    });
                }
            }
            let data_id_list = match &e2e.data_id_list {
                Some(values) => parse_data_id_list(name, values, "data_id_list")?,
                None => dbc_data_id_list(&ctx, dbc_message)?,
            };
            let max_delta_counter = match e2e.max_delta_counter {
                None => DEFAULT_MAX_DELTA_COUNTER,
                Some(v) => match u8::try_from(v) {
                    Ok(v) if (1..=COUNTER_MAX).contains(&v) => v,
                    _ => return Err(SensorMapError::BadMaxDeltaCounter { message: name.clone(), value: v }),
                },
            };
            compiled.info.e2e = Some(E2eInfo { data_id_list, max_delta_counter });
            compiled.e2e_signals = vec![crc, counter];
        }
    }

    let messages: Vec<CompiledMessage> = messages.into_iter().map(|(_, m)| m).collect();
    for (i, a) in messages.iter().enumerate() {
        if let Some(b) = messages[..i].iter().find(|b| b.info.id == a.info.id && b.info.extended == a.info.extended) {
            return Err(duplicate_id(&a.info.name, &b.info));
        }
    }
    Ok(SensorMap { inner: Arc::new(Compiled { origin, dbc: dbc_name, messages, bindings, native: false }) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_native_map_parses_and_reads_the_dbcs_data_id_list() {
        let map = SensorMap::native();
        let m: Vec<&MessageInfo> = map.messages().collect();
        assert_eq!(m.len(), 1);
        assert_eq!(
            (&*m[0].name, m[0].id, m[0].extended, m[0].size, m[0].timeout_us),
            ("Sensors", 0x101, false, 8, None)
        );
        let e2e = m[0].e2e.unwrap();
        assert_eq!(e2e.data_id_list, ehps_protocol::spec::SENSORS_DATA_IDS);
        assert_eq!(e2e.max_delta_counter, 3);
        assert_eq!(map.binding(Role::P2).scale, 1e5);
        assert_eq!(map.binding(Role::Position).signal, "Position");
        // the node's own map, moved or not; the same text loaded as a user's file is not
        assert!(map.is_native());
        assert!(SensorMap::native_at(0x123).unwrap().is_native());
        assert!(SensorMap::native().with_max_delta_counter(2).unwrap().is_native());
        assert!(!SensorMap::parse(NATIVE_MAP, NATIVE_DBC, "config/sensor-map-native.toml").unwrap().is_native());
    }

    #[test]
    fn a_nodes_e2e_setting_moves_the_largest_counter_jump() {
        let map = SensorMap::native().with_max_delta_counter(1).unwrap();
        assert_eq!(map.messages().next().unwrap().e2e.unwrap().max_delta_counter, 1);
        assert!(SensorMap::native().with_max_delta_counter(16).is_err());
        assert!(SensorMap::native().with_max_delta_counter(0).is_err());
    }

    #[test]
    fn raw_ids_are_read_as_written() {
        let ids =
            raw_ids("BO_ 2566868993 RigPosition: 8 X\n  BO_ 257 Sensors : 8 Plant\nBO_ x Y: 1 Z\nBO_ 3 Tight:8 Z\n");
        assert_eq!(ids.get("Tight"), Some(&3));
        assert_eq!(ids.get("RigPosition"), Some(&2_566_868_993));
        assert_eq!(ids.get("Sensors"), Some(&257));
        assert_eq!(message_id("M", MessageId::Standard(0), Some(0x9FFF_FFFF)).unwrap(), (0x1FFF_FFFF, true));
        assert!(message_id("M", MessageId::Standard(0x100), Some(0x10100)).is_err());
        assert!(message_id("M", MessageId::Extended(0), Some(0xC000_0000)).is_err());
    }
}
