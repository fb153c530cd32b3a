//! Bus frames to telemetry samples, sans IO: decode and check each frame, fill the typed payload
//! of its key ([`crate::schema`]), decimate per key, and keep the bus statistics published about
//! once a second.
//!
//! Who a frame is for, in this order: the sensor map's messages ([`TelemetryConfig::sensor_map`],
//! through `ehps_sensor_map::SensorDecoder`: one `sensors` sample per complete set), the CiA 402
//! drive's TPDO, heartbeat and EMCY ([`TelemetryConfig::drive`]: `drive`), then the native
//! protocol. Every frame is counted by its [`FrameClass`] in `bus`; with a drive, the rest of the
//! CANopen traffic between master and drive (NMT, SYNC, the drive's RPDOs and SDO channels, the
//! master's heartbeat) counts as `ok` rather than `unknown_id`. With a user's sensor map, a native
//! `Sensors` frame is counted but published only as `raw` (the map's messages are the sensors).
//!
//! What it does not do: serialise or publish (the payloads stay typed until [`crate::gateway`]
//! puts them on the wire), read clocks (the caller passes both times) or send anything on the bus.
//! Gains frames update the gains that the next `controller` sample carries and are not published
//! on their own; `Sync` and `RigCommand` frames have no key of their own and are published only as
//! `raw` text.

use std::collections::BTreeMap;

use ehps_canopen::config::DriveConfig;
use ehps_canopen::emcy::{self, Emcy};
use ehps_canopen::nmt::{self, NmtState};
use ehps_canopen::pdo::{self, PdoMapping};
use ehps_canopen::{cia402, cob, sync};
use ehps_protocol::busload::worst_case_frame_bits;
use ehps_protocol::spec::{self, fault};
use ehps_protocol::{CanFrame, CanIds, E2eReceiver, FrameClass, GainPair, Message};
use ehps_sensor_map::{Decoded, SensorDecoder, SensorMap};

use crate::schema::{
    drive_state_name, nmt_state_name, BusPayload, CommandPayload, ControllerPayload, DriveEmcy, DrivePayload,
    FramesByClass, RawPayload, SensorsPayload, StatusPayload,
};
pub use crate::schema::{Key, Payload};
use crate::GatewayError;

/// Status and statistics are never decimated: they are rare and each one matters. (`drive` is,
/// but a change of the drive's state passes: [`Telemetry::admit`]'s `changed`.)
fn decimated(key: Key) -> bool {
    !matches!(key, Key::StatusPlant | Key::StatusController | Key::Bus)
}

/// The counter of an E2E-protected frame (`PumpCommand`), read with the protocol's own `Counter`
/// signal. Only for frames the receiver accepted.
fn alive_counter(frame: &CanFrame) -> u8 {
    spec::COUNTER.read_raw(frame.padded()) as u8
}

/// One sample to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Where.
    pub key: Key,
    /// What, typed; [`Payload::to_text`] is what goes on the wire.
    pub payload: Payload,
}

impl Sample {
    fn new(payload: Payload) -> Self {
        Self { key: payload.key(), payload }
    }
}

/// Settings of the translation.
#[derive(Debug, Clone)]
pub struct TelemetryConfig {
    /// CAN identifiers.
    pub ids: CanIds,
    /// Bitrate assumed for the bus load, bit/s.
    pub bitrate: f64,
    /// Most samples per second per decimated key (`None`: every frame).
    pub max_rate_hz: Option<f64>,
    /// Interface name, for the raw candump text.
    pub interface: String,
    /// The sensor frames that make the `sensors` samples: the native `Sensors` frame
    /// ([`SensorMap::native_at`] `ids.sensors`, as [`TelemetryConfig::native`] sets it) or a
    /// user's DBC-mapped messages.
    pub sensor_map: SensorMap,
    /// The CiA 402 drive whose state `drive` publishes (its node-id, TPDO number and velocity
    /// scale are used); `None`: no drive on the bus, no `drive` samples.
    pub drive: Option<DriveConfig>,
}

impl TelemetryConfig {
    /// The native rig's settings: this project's `Sensors` frame under `ids.sensors`, no CiA 402
    /// drive, every frame published (no decimation), a 1 Mbit/s bus. Fails when `ids.sensors` is
    /// not an 11-bit identifier.
    pub fn native(ids: CanIds, interface: impl Into<String>) -> Result<Self, GatewayError> {
        let sensor_map = SensorMap::native_at(ids.sensors).map_err(|e| GatewayError::Config(e.to_string()))?;
        Ok(Self { ids, bitrate: 1e6, max_rate_hz: None, interface: interface.into(), sensor_map, drive: None })
    }

    /// Checks that every frame has one reader: the drive configuration is valid, and the
    /// identifiers the gateway reads from the drive (TPDO, heartbeat, EMCY) are none of the native
    /// protocol's (`ids`) nor of the sensor map's messages.
    pub fn validate(&self) -> Result<(), GatewayError> {
        let Some(drive) = &self.drive else { return Ok(()) };
        drive.validate().map_err(|e| GatewayError::Config(e.to_string()))?;
        let ids = DriveIds::of(drive).map_err(GatewayError::Config)?;
        for (what, id) in [("TPDO", ids.tpdo), ("heartbeat", ids.heartbeat), ("EMCY", ids.emcy)] {
            let clash = |other: String| {
                let fix = if what == "TPDO" { "another node_id or tpdo" } else { "another node_id" };
                GatewayError::Config(format!(
                    "the drive's (node {}) {what} 0x{id:03X} is also {other}: choose {fix} in the drive configuration",
                    drive.node_id
                ))
            };
            if let Some(kind) = u16::try_from(id).ok().and_then(|id| self.ids.kind_of(id)) {
                return Err(clash(format!("the native {} identifier", kind.spec().name)));
            }
            if let Some(m) = self.sensor_map.messages().find(|m| !m.extended && m.id == id) {
                return Err(clash(format!("the sensor map's message {}", m.name)));
            }
        }
        Ok(())
    }
}

/// The gains last seen on the bus, for the next `controller` sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ActiveGains {
    /// From `OuterGains`.
    outer: Option<GainPair>,
    /// From `InnerGains`.
    inner: Option<GainPair>,
}

/// The COB-IDs (11-bit) the gateway reads from the drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct DriveIds {
    tpdo: u32,
    heartbeat: u32,
    emcy: u32,
}

impl DriveIds {
    fn of(drive: &DriveConfig) -> Result<Self, String> {
        let tpdo = cob::tpdo(drive.tpdo, drive.node_id).map_err(|e| e.to_string())?;
        Ok(Self { tpdo, heartbeat: cob::heartbeat(drive.node_id), emcy: cob::emcy(drive.node_id) })
    }
}

/// Whether a drive frame's sample goes out at once or is decimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Publish {
    /// No sample (a heartbeat that changes nothing, a malformed frame).
    No,
    /// A sample, decimated by `max_rate_hz`.
    Decimated,
    /// A sample whatever the decimation: the drive's state changed.
    Now,
}

/// The drive as the bus last showed it.
#[derive(Debug)]
struct DriveTrack {
    node_id: u8,
    master_node_id: u8,
    velocity_units_per_rad_s: f64,
    ids: DriveIds,
    /// Statusword 0x6041 (16 bit), then velocity actual value 0x606C (32 bit), as the master maps
    /// them into the TPDO.
    tpdo_mapping: PdoMapping,
    nmt_state: Option<NmtState>,
    statusword: Option<u16>,
    velocity_actual_rad_s: Option<f64>,
    last_emcy: Option<DriveEmcy>,
}

impl DriveTrack {
    fn new(drive: &DriveConfig) -> Option<Self> {
        // a configuration that `TelemetryConfig::validate` refuses has no drive to track
        let ids = DriveIds::of(drive).ok()?;
        let tpdo_mapping = PdoMapping::new(vec![pdo::STATUSWORD, pdo::VELOCITY_ACTUAL]).ok()?;
        Some(Self {
            node_id: drive.node_id,
            master_node_id: drive.master_node_id,
            velocity_units_per_rad_s: drive.velocity_units_per_rad_s,
            ids,
            tpdo_mapping,
            nmt_state: None,
            statusword: None,
            velocity_actual_rad_s: None,
            last_emcy: None,
        })
    }

    /// The drive's TPDO, heartbeat or EMCY: its class and whether it makes a sample; a CANopen
    /// SYNC (0 or 1 byte on 0x080, which no native `Sync` frame is): valid, no sample; `None` for
    /// any other frame.
    fn on_frame(&mut self, t_s: f64, frame: &CanFrame) -> Option<(FrameClass, Publish)> {
        let id = if frame.is_extended() { return None } else { frame.id() };
        if let Some(Ok(_)) = sync::decode_sync(frame) {
            return Some((FrameClass::Ok, Publish::No));
        }
        if id == self.ids.tpdo {
            let Ok(raw) = self.tpdo_mapping.unpack(frame.data()) else {
                return Some((FrameClass::WrongLength, Publish::No));
            };
            let statusword = raw[0] as u16;
            let velocity = pdo::sign_extend(raw[1], pdo::VELOCITY_ACTUAL.bits) as f64;
            let changed = self.statusword != Some(statusword);
            self.statusword = Some(statusword);
            self.velocity_actual_rad_s = Some(velocity / self.velocity_units_per_rad_s);
            return Some((FrameClass::Ok, if changed { Publish::Now } else { Publish::Decimated }));
        }
        if id == self.ids.heartbeat {
            return Some(match nmt::decode_heartbeat(frame)? {
                Ok((_, state)) => {
                    let changed = self.nmt_state != Some(state) || state == NmtState::BootUp;
                    self.nmt_state = Some(state);
                    (FrameClass::Ok, if changed { Publish::Now } else { Publish::No })
                }
                Err(_) if frame.len() == 1 => (FrameClass::OutOfRange, Publish::No), // no NMT state
                Err(_) => (FrameClass::WrongLength, Publish::No),
            });
        }
        if id == self.ids.emcy {
            return Some(match Emcy::decode(frame)? {
                Ok((_, e)) => {
                    self.last_emcy = Some(DriveEmcy {
                        code: e.error_code,
                        description: emcy::describe(e.error_code).to_string(),
                        error_register: e.error_register,
                        t_s,
                    });
                    (FrameClass::Ok, Publish::Now)
                }
                Err(_) => (FrameClass::WrongLength, Publish::No),
            });
        }
        None
    }

    /// The rest of the CANopen traffic between master and drive, which the gateway does not
    /// decode: NMT commands, the drive's RPDOs and SDO channels, the master's heartbeat.
    fn is_canopen_traffic(&self, frame: &CanFrame) -> bool {
        if frame.is_extended() {
            return false;
        }
        if matches!(nmt::decode_nmt(frame), Some(Ok(_))) {
            return true;
        }
        if let Some(Ok((node, _))) = nmt::decode_heartbeat(frame) {
            return node == self.master_node_id;
        }
        match cob::function_of(frame.id()) {
            Some(cob::Function::Rpdo(_, node) | cob::Function::SdoRx(node) | cob::Function::SdoTx(node)) => {
                node == self.node_id
            }
            _ => false,
        }
    }

    fn payload(&self, t_s: f64) -> DrivePayload {
        DrivePayload {
            t_s,
            node_id: self.node_id,
            nmt_state: self.nmt_state.map(|s| nmt_state_name(s).to_string()),
            state: self.statusword.and_then(cia402::decode_statusword).map(|s| drive_state_name(s).to_string()),
            statusword: self.statusword,
            velocity_actual_rad_s: self.velocity_actual_rad_s,
            last_emcy: self.last_emcy.clone(),
        }
    }
}

/// The translation state.
#[derive(Debug)]
pub struct Telemetry {
    config: TelemetryConfig,
    rx: E2eReceiver,
    sensors: SensorDecoder,
    /// The map's first E2E-protected message, whose counter `sensors` carries.
    counter_message: Option<String>,
    drive: Option<DriveTrack>,
    next_allowed_us: [u64; Key::COUNT],
    gains: ActiveGains,
    window_start_us: Option<u64>,
    /// By (extended, identifier).
    frames_per_id: BTreeMap<(bool, u32), u64>,
    bits: u64,
    classes: [u64; FrameClass::COUNT],
}

impl Telemetry {
    /// A fresh translator. (A drive configuration that [`TelemetryConfig::validate`] refuses for
    /// a TPDO number outside 1..=4 gives no `drive` samples.)
    pub fn new(config: TelemetryConfig) -> Self {
        let counter_message = config.sensor_map.messages().find(|m| m.e2e.is_some()).map(|m| m.name.to_string());
        Self {
            rx: E2eReceiver::new(config.ids.clone()),
            sensors: config.sensor_map.decoder(),
            counter_message,
            drive: config.drive.as_ref().and_then(DriveTrack::new),
            config,
            next_allowed_us: [0; Key::COUNT],
            gains: ActiveGains::default(),
            window_start_us: None,
            frames_per_id: BTreeMap::new(),
            bits: 0,
            classes: [0; FrameClass::COUNT],
        }
    }

    /// Whether a sample of `key` goes out now: always for the keys that are not decimated and
    /// for a sample that shows a change (`changed`), else at most `max_rate_hz` a second.
    fn admit(&mut self, key: Key, now_us: u64, changed: bool) -> bool {
        let Some(rate) = self.config.max_rate_hz.filter(|_| decimated(key)) else { return true };
        let slot = &mut self.next_allowed_us[key.index()];
        if now_us < *slot && !changed {
            return false;
        }
        // saturating: a rate of 1e-14 Hz is a gap past the µs clock, i.e. never again
        *slot = now_us.saturating_add((1e6 / rate) as u64);
        true
    }

    /// Translates one frame seen at `now_us` (monotonic, for rates) with bus time `t_s` (Unix
    /// seconds). Invalid frames are counted for the statistics and published only as raw text.
    pub fn on_frame(&mut self, now_us: u64, t_s: f64, frame: &CanFrame, out: &mut Vec<Sample>) {
        self.window_start_us.get_or_insert(now_us);
        *self.frames_per_id.entry((frame.is_extended(), frame.id())).or_insert(0) += 1;
        self.bits += u64::from(worst_case_frame_bits(frame.len()));
        if self.admit(Key::Raw, now_us, false) {
            let secs = t_s.floor();
            let micros = ((t_s - secs) * 1e6).round().min(999_999.0) as u32;
            let line = ehps_protocol::candump::format_line(secs as u64, micros, &self.config.interface, frame);
            out.push(Sample::new(Payload::Raw(RawPayload(line))));
        }
        if let Some(decoded) = self.sensors.on_frame(now_us, frame) {
            return self.on_sensor_frame(now_us, t_s, decoded, out);
        }
        if let Some((class, publish)) = self.drive.as_mut().and_then(|d| d.on_frame(t_s, frame)) {
            self.classes[class.index()] += 1;
            if publish != Publish::No && self.admit(Key::Drive, now_us, publish == Publish::Now) {
                if let Some(drive) = &self.drive {
                    out.push(Sample::new(Payload::Drive(drive.payload(t_s))));
                }
            }
            return;
        }
        let result = self.rx.check(frame);
        let mut class = FrameClass::of(&result);
        if class == FrameClass::UnknownId && self.drive.as_ref().is_some_and(|d| d.is_canopen_traffic(frame)) {
            class = FrameClass::Ok;
        }
        self.classes[class.index()] += 1;
        let Ok(checked) = result else { return };
        let lost_frames = checked.lost_frames;
        let payload = match checked.message {
            // not the sensor map's (a user's map is in use): counted, raw only
            Message::Sensors(_) => return,
            Message::PumpCommand(c) => Payload::Command(CommandPayload {
                t_s,
                counter: alive_counter(frame),
                speed_rad_s: c.speed_rad_s,
                enable: c.enable,
                lost_frames,
            }),
            Message::OuterGains(g) => {
                self.gains.outer = Some(g);
                return;
            }
            Message::InnerGains(g) => {
                self.gains.inner = Some(g);
                return;
            }
            Message::ControllerDiag(d) => Payload::Controller(ControllerPayload {
                t_s,
                algorithm: d.algorithm,
                x_ref_m: d.x_ref_m,
                error_m: d.error_m,
                sliding_surface_m_s: d.sliding_surface_m_s,
                outer_gains: self.gains.outer.map(Into::into),
                inner_gains: self.gains.inner.map(Into::into),
            }),
            Message::Status(s) => Payload::Status(StatusPayload {
                t_s,
                node: s.node,
                state: s.state,
                trip_cause: s.trip_cause,
                fault_code: s.fault_code,
                faults: fault::names(s.fault_code).map(String::from).collect(),
            }),
            // the lock-step marker and the operator's commands have no key of their own: their raw
            // lines above are all of them
            Message::Sync(_) | Message::RigCommand(_) => return,
        };
        let sample = Sample::new(payload);
        if self.admit(sample.key, now_us, false) {
            out.push(sample);
        }
    }

    /// One of the sensor map's frames: counted by its class; a `sensors` sample when it completes
    /// a set.
    fn on_sensor_frame(&mut self, now_us: u64, t_s: f64, decoded: Decoded, out: &mut Vec<Sample>) {
        let class = match &decoded {
            Ok(update) => update.class(),
            Err(rejected) => rejected.class,
        };
        self.classes[class.index()] += 1;
        if decoded.is_err() {
            return;
        }
        let Some(sample) = self.sensors.take_sample() else { return };
        let counter = self.counter_message.as_deref().and_then(|m| self.sensors.last_counter(m));
        let payload = Payload::Sensors(SensorsPayload {
            t_s,
            counter,
            x_m: sample.sensors.x_m,
            p1_pa: sample.sensors.p1_pa,
            p2_pa: sample.sensors.p2_pa,
            lost_frames: sample.lost_frames,
        });
        if self.admit(Key::Sensors, now_us, false) {
            out.push(Sample::new(payload));
        }
    }

    /// When a second has passed since the window opened, the `bus` sample: frames per second by
    /// ID, the worst-case load at the configured bitrate, decode results by class, and the
    /// publisher queue's drops (`queue_drops`, counted by the caller).
    pub fn statistics(&mut self, now_us: u64, t_s: f64, queue_drops: u64, out: &mut Vec<Sample>) {
        let Some(start) = self.window_start_us else {
            self.window_start_us = Some(now_us);
            return;
        };
        let span_s = (now_us.saturating_sub(start)) as f64 * 1e-6;
        if span_s < 1.0 {
            return;
        }
        let frames_per_s = self
            .frames_per_id
            .iter()
            .map(|(&(extended, id), n)| {
                let key = if extended { format!("0x{id:08X}") } else { format!("0x{id:03X}") };
                (key, *n as f64 / span_s)
            })
            .collect();
        out.push(Sample::new(Payload::Bus(BusPayload {
            t_s,
            window_s: span_s,
            frames_per_s,
            bus_load: self.bits as f64 / span_s / self.config.bitrate,
            bitrate_bit_s: self.config.bitrate,
            frames_by_class: FramesByClass::from_counts(&self.classes),
            queue_drops,
        })));
        self.window_start_us = Some(now_us);
        self.frames_per_id.clear();
        self.bits = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_protocol::{
        E2eSender, NodeId, NodeState, PumpCommand, RigCommand, RigCommandKind, Sensors, Status, TripCause,
    };

    fn native(max_rate_hz: Option<f64>) -> TelemetryConfig {
        let config = TelemetryConfig::native(CanIds::default(), "vcan0").unwrap_or_else(|e| panic!("{e}"));
        TelemetryConfig { max_rate_hz, ..config }
    }

    fn telemetry(max_rate_hz: Option<f64>) -> Telemetry {
        Telemetry::new(native(max_rate_hz))
    }

    /// The example rig's map: position in one 29-bit message (no E2E), the pressures in another
    /// (E2E profile 2).
    fn rig_map() -> SensorMap {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sensor-map-rig.toml");
        SensorMap::load(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    fn drive_config() -> DriveConfig {
        DriveConfig { node_id: 4, tpdo: 1, velocity_units_per_rad_s: 100.0, ..DriveConfig::default() }
    }

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The TPDO of [`drive_config`]: statusword, velocity actual value (drive units), LE.
    fn tpdo(statusword: u16, velocity: i32) -> CanFrame {
        let mut data = statusword.to_le_bytes().to_vec();
        data.extend_from_slice(&velocity.to_le_bytes());
        frame(0x184, &data)
    }

    fn drive_samples(out: &[Sample]) -> Vec<DrivePayload> {
        out.iter()
            .filter_map(|s| match &s.payload {
                Payload::Drive(d) => Some(d.clone()),
                _ => None,
            })
            .collect()
    }

    fn classes_after(t: &mut Telemetry, now_us: u64) -> FramesByClass {
        let mut out = Vec::new();
        t.statistics(now_us, 0.0, 0, &mut out);
        match out.first().map(|s| &s.payload) {
            Some(Payload::Bus(b)) => b.frames_by_class,
            _ => panic!("no bus sample: {out:?}"),
        }
    }

    #[test]
    fn frames_become_samples_with_units_in_the_names() {
        let mut t = telemetry(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        let f = tx
            .encode(&Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1e5, p2_pa: 2e5 }))
            .unwrap_or_else(|e| panic!("{e}"));
        t.on_frame(0, 1_700_000_000.5, &f, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].key, Key::Raw);
        let raw = out[0].payload.to_text();
        assert!(raw.starts_with("(1700000000.500000) vcan0 101#"), "{raw}");
        let Payload::Sensors(s) = &out[1].payload else { panic!("{:?}", out[1]) };
        assert_eq!((s.x_m, s.p1_pa, s.counter), (0.25, 1e5, Some(0)));
        let v: serde_json::Value = serde_json::from_str(&out[1].payload.to_text()).unwrap_or_default();
        assert_eq!((v["x_m"].as_f64(), v["p1_pa"].as_f64(), v["counter"].as_u64()), (Some(0.25), Some(1e5), Some(0)));
        out.clear();
        let s = tx
            .encode(&Message::Status(Status {
                node: NodeId::Controller,
                state: NodeState::Fault,
                fault_code: 0x11,
                trip_cause: TripCause::OverPressureP2,
            }))
            .unwrap_or_else(|e| panic!("{e}"));
        t.on_frame(10, 1.0, &s, &mut out);
        assert_eq!(out[1].key, Key::StatusController);
        let Payload::Status(s) = &out[1].payload else { panic!("{:?}", out[1]) };
        assert_eq!(s.faults, ["sensors_timeout", "invalid_frames"]);
        assert_eq!((s.state, s.trip_cause), (NodeState::Fault, TripCause::OverPressureP2));
        let v: serde_json::Value = serde_json::from_str(&out[1].payload.to_text()).unwrap_or_default();
        assert_eq!(v["faults"], serde_json::json!(["sensors_timeout", "invalid_frames"]));
        assert_eq!(
            (&v["state"], &v["trip_cause"]),
            (&serde_json::json!("fault"), &serde_json::json!("over_pressure_p2"))
        );
        // the operator's command: raw only
        out.clear();
        let r = tx
            .encode(&Message::RigCommand(RigCommand { command: RigCommandKind::Arm }))
            .unwrap_or_else(|e| panic!("{e}"));
        t.on_frame(20, 2.0, &r, &mut out);
        assert_eq!(out.iter().map(|s| s.key).collect::<Vec<_>>(), [Key::Raw]);
    }

    /// The counter the samples carry is the one on the wire, wrapping 15 to 0.
    #[test]
    fn the_counter_follows_the_wire() {
        for kind in [ehps_protocol::MessageKind::Sensors, ehps_protocol::MessageKind::PumpCommand] {
            assert!(kind.spec().e2e_data_id_list.is_some() && kind.spec().signal(spec::COUNTER.name).is_some());
        }
        let mut t = telemetry(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..20u64 {
            let c = tx
                .encode(&Message::PumpCommand(PumpCommand { speed_rad_s: 1.0, enable: true }))
                .unwrap_or_else(|e| panic!("{e}"));
            t.on_frame(2 * k, 0.0, &c, &mut out);
            let s = tx
                .encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 }))
                .unwrap_or_else(|e| panic!("{e}"));
            t.on_frame(2 * k + 1, 0.0, &s, &mut out);
        }
        let counters: Vec<u8> = out
            .iter()
            .filter_map(|s| match &s.payload {
                Payload::Command(c) => Some(c.counter),
                _ => None,
            })
            .collect();
        let sensors: Vec<Option<u8>> = out
            .iter()
            .filter_map(|s| match &s.payload {
                Payload::Sensors(s) => Some(s.counter),
                _ => None,
            })
            .collect();
        let wire: Vec<u8> = (0..20u8).map(|k| k % (ehps_protocol::e2e::COUNTER_MAX + 1)).collect();
        assert_eq!(wire[15..], [15, 0, 1, 2, 3]);
        assert_eq!(counters, wire);
        assert_eq!(sensors, wire.iter().copied().map(Some).collect::<Vec<_>>());
    }

    #[test]
    fn decimation_limits_each_key_but_not_status() {
        let mut t = telemetry(Some(50.0));
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..1000u64 {
            let c = tx
                .encode(&Message::PumpCommand(PumpCommand { speed_rad_s: 1.0, enable: true }))
                .unwrap_or_else(|e| panic!("{e}"));
            t.on_frame(k * 1000, 0.0, &c, &mut out);
        }
        let commands = out.iter().filter(|s| s.key == Key::Command).count();
        assert_eq!(commands, 50, "1 s at 1 kHz decimated to 50 Hz");
        out.clear();
        for k in 0..10u64 {
            let s = tx
                .encode(&Message::Status(Status {
                    node: NodeId::Plant,
                    state: NodeState::Running,
                    fault_code: 0,
                    trip_cause: TripCause::None,
                }))
                .unwrap_or_else(|e| panic!("{e}"));
            t.on_frame(1_000_000 + k, 0.0, &s, &mut out);
        }
        assert_eq!(out.iter().filter(|s| s.key == Key::StatusPlant).count(), 10);
    }

    #[test]
    fn statistics_count_rates_load_and_errors() {
        let mut t = telemetry(None);
        let mut tx = E2eSender::new(CanIds::default());
        let mut out = Vec::new();
        for k in 0..1000u64 {
            let f = tx
                .encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 }))
                .unwrap_or_else(|e| panic!("{e}"));
            t.on_frame(k * 1000, 0.0, &f, &mut out);
        }
        let bad = CanFrame::new(0x101, &[0xFF; 8]).unwrap_or_else(|e| panic!("{e}"));
        t.on_frame(999_500, 0.0, &bad, &mut out);
        out.clear();
        t.statistics(1_000_000, 0.0, 7, &mut out);
        let Some(Payload::Bus(b)) = out.first().map(|s| &s.payload) else { panic!("{out:?}") };
        assert!((b.frames_per_s.get("0x101").copied().unwrap_or(0.0) - 1001.0).abs() < 1.0, "{b:?}");
        // 1001 frames of 135 worst-case bits in 1 s at 1 Mbit/s
        assert!((b.bus_load - 0.135).abs() < 0.001, "{b:?}");
        assert_eq!(b.frames_by_class.bad_crc, 1);
        assert_eq!(b.queue_drops, 7);
        // a stale frame (counter 3 after 999 % 16 = 7: a jump of 12) is a wrong sequence
        let mut stale = E2eSender::new(CanIds::default());
        let mut f = None;
        for _ in 0..4 {
            f = Some(stale.encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 })));
        }
        let f = f.and_then(Result::ok).unwrap_or_else(|| panic!("encodes"));
        t.on_frame(1_500_000, 0.0, &f, &mut out);
        out.clear();
        t.statistics(2_500_000, 0.0, 7, &mut out);
        let Some(Payload::Bus(b)) = out.first().map(|s| &s.payload) else { panic!("{out:?}") };
        assert_eq!((b.frames_by_class.wrong_sequence, b.frames_by_class.ok), (1, 1000));
    }
    /// A user's map: one sample per complete set (position and pressures in two messages), the
    /// counter of the map's E2E-protected message, invalid mapped frames counted by class, and
    /// the native `Sensors` frame no longer a source.
    #[test]
    fn mapped_sensor_frames_make_one_sample_per_complete_set() {
        let map = rig_map();
        let mut t = Telemetry::new(TelemetryConfig { sensor_map: map.clone(), ..native(None) });
        let mut encoder = map.encoder();
        let mut out = Vec::new();
        let mut frames = Vec::new();
        for k in 0..3u32 {
            let x = 0.1 + 0.01 * f64::from(k);
            encoder
                .encode(&Sensors { x_m: x, p1_pa: 20e5, p2_pa: 30e5 }, &mut frames)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        assert_eq!(frames.len(), 6, "two messages a set");
        for (i, f) in frames.iter().enumerate() {
            t.on_frame(i as u64 * 500, 10.0 + i as f64, f, &mut out);
        }
        let sensors: Vec<&SensorsPayload> = out
            .iter()
            .filter_map(|s| match &s.payload {
                Payload::Sensors(s) => Some(s),
                _ => None,
            })
            .collect();
        assert_eq!(sensors.len(), 3, "{out:?}");
        for (k, s) in sensors.iter().enumerate() {
            assert!((s.x_m - (0.1 + 0.01 * k as f64)).abs() < 1e-6, "{s:?}");
            assert!((s.p1_pa - 20e5).abs() < 1.0 && (s.p2_pa - 30e5).abs() < 1.0, "{s:?}");
            assert_eq!((s.counter, s.lost_frames), (Some(k as u8), 0), "the pressures' counter");
            assert_eq!(s.t_s, 11.0 + 2.0 * k as f64, "the arrival of the frame that completed the set");
        }
        assert!(out[0].payload.to_text().starts_with("(10.000000) vcan0 18FF5001#"), "{:?}", out[0]);
        // a repeated pressures frame, a bad CRC, a short position frame, a native Sensors frame
        out.clear();
        t.on_frame(10_000, 20.0, &frames[5], &mut out);
        let mut bad = frames[5].data().to_vec();
        bad[0] ^= 0xFF;
        t.on_frame(10_100, 20.1, &frames[5].with_data(&bad).unwrap_or_else(|e| panic!("{e}")), &mut out);
        t.on_frame(10_200, 20.2, &frames[4].with_data(&[0; 3]).unwrap_or_else(|e| panic!("{e}")), &mut out);
        let native = E2eSender::new(CanIds::default())
            .encode(&Message::Sensors(Sensors { x_m: 0.3, p1_pa: 1e5, p2_pa: 1e5 }))
            .unwrap_or_else(|e| panic!("{e}"));
        t.on_frame(10_300, 20.3, &native, &mut out);
        assert_eq!(out.iter().map(|s| s.key).collect::<Vec<_>>(), [Key::Raw; 4], "raw only");
        let classes = classes_after(&mut t, 1_100_000);
        assert_eq!(
            (classes.ok, classes.repeated_counter, classes.bad_crc, classes.wrong_length),
            (7, 1, 1, 1),
            "{classes:?}"
        );
    }

    /// A map without E2E has no counter: `null`.
    #[test]
    fn a_map_without_e2e_has_a_null_counter() {
        let dbc = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: S\n\nBO_ 784 All: 6 S\n \
                   SG_ X : 0|16@1+ (0.01,0) [0|500] \"mm\" S\n \
                   SG_ P1 : 16|16@1+ (0.01,0) [0|400] \"bar\" S\n \
                   SG_ P2 : 32|16@1+ (0.01,0) [0|400] \"bar\" S\n";
        let toml = "dbc = \"all.dbc\"\n[position]\nmessage = \"All\"\nsignal = \"X\"\n\
                    [p1]\nmessage = \"All\"\nsignal = \"P1\"\n[p2]\nmessage = \"All\"\nsignal = \"P2\"\n";
        let map = SensorMap::parse(toml, dbc, "all.toml").unwrap_or_else(|e| panic!("{e}"));
        let mut t = Telemetry::new(TelemetryConfig { sensor_map: map, ..native(None) });
        let mut out = Vec::new();
        // x 250.00 mm, p1 10.00 bar, p2 20.00 bar
        let f = frame(0x310, &[0xA8, 0x61, 0xE8, 0x03, 0xD0, 0x07]);
        t.on_frame(0, 1.0, &f, &mut out);
        let Some(Payload::Sensors(s)) = out.get(1).map(|s| &s.payload) else { panic!("{out:?}") };
        assert_eq!(s.counter, None);
        assert!((s.x_m - 0.25).abs() < 1e-9 && (s.p1_pa - 10e5).abs() < 1e-3 && (s.p2_pa - 20e5).abs() < 1e-3);
        assert!(out[1].payload.to_text().contains(r#""counter":null"#));
    }

    /// TPDO, heartbeat and EMCY of the drive make `drive` samples with names and SI units.
    #[test]
    fn the_drive_frames_make_drive_samples() {
        let mut t = Telemetry::new(TelemetryConfig { drive: Some(drive_config()), ..native(None) });
        let mut out = Vec::new();
        t.on_frame(0, 1.0, &nmt::encode_boot_up(4), &mut out);
        t.on_frame(10, 1.1, &nmt::encode_heartbeat(4, NmtState::PreOperational), &mut out);
        t.on_frame(20, 1.2, &nmt::encode_heartbeat(4, NmtState::PreOperational), &mut out); // no change
        t.on_frame(30, 1.3, &nmt::encode_heartbeat(4, NmtState::Operational), &mut out);
        t.on_frame(40, 1.4, &tpdo(0x0627, -1234), &mut out); // operation enabled, remote, target reached
        t.on_frame(50, 1.5, &Emcy::new(emcy::codes::DC_LINK_OVER_VOLTAGE).encode(4), &mut out);
        t.on_frame(60, 1.6, &tpdo(0x0608, 0), &mut out); // fault
        t.on_frame(70, 1.7, &tpdo(0x0001, 0), &mut out); // no state of table 30
        let d = drive_samples(&out);
        assert_eq!(d.len(), 7, "{d:#?}");
        assert_eq!((d[0].nmt_state.as_deref(), d[0].state.as_deref(), d[0].statusword), (Some("boot_up"), None, None));
        assert_eq!((d[0].t_s, d[0].node_id, d[0].velocity_actual_rad_s, &d[0].last_emcy), (1.0, 4, None, &None));
        assert_eq!(d[1].nmt_state.as_deref(), Some("pre_operational"));
        assert_eq!(d[2].nmt_state.as_deref(), Some("operational"));
        assert_eq!((d[3].state.as_deref(), d[3].statusword), (Some("operation_enabled"), Some(0x0627)));
        assert_eq!(d[3].velocity_actual_rad_s, Some(-12.34));
        let emcy = d[4].last_emcy.clone().unwrap_or_else(|| panic!("{d:?}"));
        assert_eq!(
            (emcy.code, emcy.description.as_str(), emcy.error_register, emcy.t_s),
            (0x3210, "DC link over-voltage", 0x05, 1.5)
        );
        assert_eq!((d[5].state.as_deref(), d[5].last_emcy.as_ref().map(|e| e.code)), (Some("fault"), Some(0x3210)));
        assert_eq!((d[6].state.as_deref(), d[6].statusword), (None, Some(0x0001)));
        let v: serde_json::Value = serde_json::from_str(&Payload::Drive(d[0].clone()).to_text()).unwrap_or_default();
        assert_eq!(v["last_emcy"], serde_json::Value::Null);
        assert_eq!(v["statusword"], serde_json::Value::Null);
        // the frames were valid: 8 ok, none unknown
        let classes = classes_after(&mut t, 1_000_000);
        assert_eq!((classes.ok, classes.unknown_id), (8, 0), "{classes:?}");
    }

    /// TPDOs are decimated like the other fast keys, but a new statusword, a heartbeat's new
    /// state and an EMCY always go out.
    #[test]
    fn drive_changes_pass_the_decimation() {
        let mut t = Telemetry::new(TelemetryConfig { drive: Some(drive_config()), ..native(Some(50.0)) });
        let mut out = Vec::new();
        for k in 0..1000u64 {
            let sw = if (500..503).contains(&k) { 0x0608 } else { 0x0627 };
            t.on_frame(k * 1000, 0.0, &tpdo(sw, k as i32), &mut out);
            if k == 700 {
                t.on_frame(k * 1000 + 1, 0.0, &Emcy::new(emcy::codes::GENERIC).encode(4), &mut out);
            }
            if k == 701 {
                t.on_frame(k * 1000 + 1, 0.0, &nmt::encode_heartbeat(4, NmtState::Stopped), &mut out);
            }
        }
        let d = drive_samples(&out);
        let sw: Vec<u16> = d.iter().filter_map(|d| d.statusword).collect();
        // 50 a second, plus the change to fault at 500, back at 503, the EMCY and the heartbeat
        assert!((50..=54).contains(&d.len()), "{} samples", d.len());
        assert_eq!(sw.windows(2).filter(|w| w[0] != w[1]).count(), 2, "both changes published: {sw:?}");
        let fault = d.iter().find(|d| d.statusword == Some(0x0608)).unwrap_or_else(|| panic!("{sw:?}"));
        assert_eq!(fault.velocity_actual_rad_s, Some(5.0), "the TPDO of the change itself");
        assert!(d.iter().any(|d| d.last_emcy.as_ref().map(|e| e.code) == Some(0x1000) && d.nmt_state.is_none()));
        assert!(d.iter().any(|d| d.nmt_state.as_deref() == Some("stopped")));
    }

    /// Malformed drive frames are counted and not published; the rest of the CANopen traffic is
    /// valid, not unknown; the drive's frames without a drive configured stay unknown.
    #[test]
    fn drive_frames_are_classified() {
        let mut t = Telemetry::new(TelemetryConfig { drive: Some(drive_config()), ..native(None) });
        let mut out = Vec::new();
        let frames = [
            frame(0x184, &[0x27, 0x06, 0, 0]),                      // TPDO too short: wrong length
            frame(0x704, &[0x42]),                                  // heartbeat of no NMT state: out of range
            frame(0x704, &[0x05, 0x00]),                            // heartbeat too long: wrong length
            frame(0x084, &[0x10, 0x32, 0x05]),                      // EMCY too short: wrong length
            frame(0x080, &[]),                                      // SYNC
            frame(0x000, &[0x01, 0x04]),                            // NMT start node 4
            frame(0x204, &[0x0F, 0, 0, 0, 0, 0]),                   // RPDO1 of node 4
            frame(0x604, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0]),       // SDO request to node 4
            frame(0x584, &[0x4B, 0x41, 0x60, 0, 0x27, 0x06, 0, 0]), // its response
            nmt::encode_heartbeat(100, NmtState::Operational),      // the master's heartbeat
            frame(0x185, &[0; 6]),                                  // another node's TPDO: unknown
        ];
        for (i, f) in frames.iter().enumerate() {
            t.on_frame(i as u64, 0.0, f, &mut out);
        }
        assert!(drive_samples(&out).is_empty(), "{out:?}");
        let c = classes_after(&mut t, 1_000_000);
        assert_eq!((c.wrong_length, c.out_of_range, c.ok, c.unknown_id), (3, 1, 6, 1), "{c:?}");
        let mut plain = telemetry(None);
        for (i, f) in frames.iter().enumerate() {
            plain.on_frame(i as u64, 0.0, f, &mut out);
        }
        let c = classes_after(&mut plain, 1_000_000);
        assert_eq!(c.ok, 0, "without a drive, CANopen frames are not the protocol's: {c:?}");
    }

    #[test]
    fn the_drive_must_not_share_an_identifier() {
        let with = |drive: DriveConfig| TelemetryConfig { drive: Some(drive), ..native(None) }.validate();
        assert!(native(None).validate().is_ok());
        assert!(with(drive_config()).is_ok());
        // node 1's heartbeat is the plant's Status, node 2's the controller's
        let e = with(DriveConfig { node_id: 1, ..drive_config() }).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("heartbeat 0x701") && e.contains("Status_Plant"), "{e}");
        assert!(with(DriveConfig { node_id: 2, ..drive_config() }).is_err());
        // EMCY of node 0x70 is RigCommand's 0x0F0
        assert!(with(DriveConfig { node_id: 0x70, ..drive_config() }).is_err());
        // a map message on the TPDO
        let map = SensorMap::native_at(0x184).unwrap_or_else(|e| panic!("{e}"));
        let e = TelemetryConfig { sensor_map: map, drive: Some(drive_config()), ..native(None) }.validate();
        assert!(e.err().map(|e| e.to_string()).unwrap_or_default().contains("sensor map's message Sensors"));
        // and the drive configuration itself
        assert!(with(DriveConfig { velocity_units_per_rad_s: 0.0, ..drive_config() }).is_err());
        assert!(with(DriveConfig { tpdo: 5, ..drive_config() }).is_err());
    }
}
