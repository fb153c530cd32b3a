//! Bus frames to telemetry samples, sans IO: decode and check each frame, fill the typed payload
//! of its key ([`crate::schema`]), decimate per key, and keep the bus statistics published about
//! once a second.
//!
//! What it does not do: serialise or publish (the payloads stay typed until [`crate::gateway`]
//! puts them on the wire), read clocks (the caller passes both times) or send anything on the bus.
//! Gains frames update the gains that the next `controller` sample carries and are not published
//! on their own; `Sync` and `RigCommand` frames have no key of their own and are published only as
//! `raw` text.

use std::collections::BTreeMap;

use ehps_protocol::busload::worst_case_frame_bits;
use ehps_protocol::spec::{self, fault};
use ehps_protocol::{CanFrame, CanIds, E2eReceiver, FrameClass, GainPair, Message};

use crate::schema::{
    BusPayload, CommandPayload, ControllerPayload, FramesByClass, RawPayload, SensorsPayload, StatusPayload,
};
pub use crate::schema::{Key, Payload};

/// Status and statistics are never decimated: they are rare and each one matters.
fn decimated(key: Key) -> bool {
    !matches!(key, Key::StatusPlant | Key::StatusController | Key::Bus)
}

/// The counter of an E2E-protected frame (`Sensors`, `PumpCommand`), read with the protocol's
/// own `Counter` signal. Only for frames the receiver accepted.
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
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryConfig {
    /// CAN identifiers.
    pub ids: CanIds,
    /// Bitrate assumed for the bus load, bit/s.
    pub bitrate: f64,
    /// Most samples per second per decimated key (`None`: every frame).
    pub max_rate_hz: Option<f64>,
    /// Interface name, for the raw candump text.
    pub interface: String,
}

/// The gains last seen on the bus, for the next `controller` sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ActiveGains {
    /// From `OuterGains`.
    outer: Option<GainPair>,
    /// From `InnerGains`.
    inner: Option<GainPair>,
}

/// The translation state.
#[derive(Debug)]
pub struct Telemetry {
    config: TelemetryConfig,
    rx: E2eReceiver,
    next_allowed_us: [u64; Key::COUNT],
    gains: ActiveGains,
    window_start_us: Option<u64>,
    frames_per_id: BTreeMap<u16, u64>,
    bits: u64,
    classes: [u64; FrameClass::COUNT],
}

impl Telemetry {
    /// A fresh translator.
    pub fn new(config: TelemetryConfig) -> Self {
        Self {
            rx: E2eReceiver::new(config.ids.clone()),
            config,
            next_allowed_us: [0; Key::COUNT],
            gains: ActiveGains::default(),
            window_start_us: None,
            frames_per_id: BTreeMap::new(),
            bits: 0,
            classes: [0; FrameClass::COUNT],
        }
    }

    fn admit(&mut self, key: Key, now_us: u64) -> bool {
        let Some(rate) = self.config.max_rate_hz.filter(|_| decimated(key)) else { return true };
        let slot = &mut self.next_allowed_us[key.index()];
        if now_us < *slot {
            return false;
        }
        *slot = now_us + (1e6 / rate) as u64;
        true
    }

    /// Translates one frame seen at `now_us` (monotonic, for rates) with bus time `t_s` (Unix
    /// seconds). Invalid frames are counted for the statistics and published only as raw text.
    pub fn on_frame(&mut self, now_us: u64, t_s: f64, frame: &CanFrame, out: &mut Vec<Sample>) {
        self.window_start_us.get_or_insert(now_us);
        *self.frames_per_id.entry(frame.id()).or_insert(0) += 1;
        self.bits += u64::from(worst_case_frame_bits(frame.len()));
        if self.admit(Key::Raw, now_us) {
            let secs = t_s.floor();
            let micros = ((t_s - secs) * 1e6).round().min(999_999.0) as u32;
            let line = ehps_protocol::candump::format_line(secs as u64, micros, &self.config.interface, frame);
            out.push(Sample::new(Payload::Raw(RawPayload(line))));
        }
        let result = self.rx.check(frame);
        self.classes[FrameClass::of(&result).index()] += 1;
        let Ok(checked) = result else { return };
        let lost_frames = checked.lost_frames;
        let payload = match checked.message {
            Message::Sensors(s) => Payload::Sensors(SensorsPayload {
                t_s,
                counter: alive_counter(frame),
                x_m: s.x_m,
                p1_pa: s.p1_pa,
                p2_pa: s.p2_pa,
                lost_frames,
            }),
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
        if self.admit(sample.key, now_us) {
            out.push(sample);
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
        let frames_per_s =
            self.frames_per_id.iter().map(|(id, n)| (format!("0x{id:03X}"), *n as f64 / span_s)).collect();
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

    fn telemetry(max_rate_hz: Option<f64>) -> Telemetry {
        Telemetry::new(TelemetryConfig { ids: CanIds::default(), bitrate: 1e6, max_rate_hz, interface: "vcan0".into() })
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
        assert_eq!((s.x_m, s.p1_pa, s.counter), (0.25, 1e5, 0));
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
            t.on_frame(k, 0.0, &c, &mut out);
        }
        let counters: Vec<u8> = out
            .iter()
            .filter_map(|s| match &s.payload {
                Payload::Command(c) => Some(c.counter),
                _ => None,
            })
            .collect();
        let wire: Vec<u8> = (0..20u8).map(|k| k % (ehps_protocol::e2e::COUNTER_MAX + 1)).collect();
        assert_eq!(wire[15..], [15, 0, 1, 2, 3]);
        assert_eq!(counters, wire);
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
}
