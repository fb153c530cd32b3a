//! Bus frames to telemetry samples, sans IO: decode, JSON with units in the field names, per-key
//! decimation, and the bus statistics published about once a second.

use std::collections::BTreeMap;

use ehps_protocol::busload::worst_case_frame_bits;
use ehps_protocol::spec::fault;
use ehps_protocol::{CanFrame, CanIds, E2eReceiver, FrameClass, GainPair, Message, NodeId};
use serde_json::json;

/// The keys under `ehps/<rig>/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Key {
    /// `sensors`.
    Sensors,
    /// `command`.
    Command,
    /// `controller` (diagnostics).
    Controller,
    /// `status/plant`.
    StatusPlant,
    /// `status/controller`.
    StatusController,
    /// `bus` (statistics).
    Bus,
    /// `raw` (each frame as candump text).
    Raw,
}

impl Key {
    /// Every key.
    pub const ALL: [Key; 7] =
        [Key::Sensors, Key::Command, Key::Controller, Key::StatusPlant, Key::StatusController, Key::Bus, Key::Raw];

    /// The key's suffix after `ehps/<rig>/`.
    pub fn suffix(self) -> &'static str {
        match self {
            Key::Sensors => "sensors",
            Key::Command => "command",
            Key::Controller => "controller",
            Key::StatusPlant => "status/plant",
            Key::StatusController => "status/controller",
            Key::Bus => "bus",
            Key::Raw => "raw",
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    /// Status and statistics are never decimated: they are rare and each one matters.
    fn decimated(self) -> bool {
        !matches!(self, Key::StatusPlant | Key::StatusController | Key::Bus)
    }
}

/// One sample to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Where.
    pub key: Key,
    /// JSON text (candump text for [`Key::Raw`]).
    pub payload: String,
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

/// The translation state.
#[derive(Debug)]
pub struct Telemetry {
    config: TelemetryConfig,
    rx: E2eReceiver,
    next_allowed_us: [u64; 7],
    gains: (Option<GainPair>, Option<GainPair>),
    window_start_us: Option<u64>,
    frames_per_id: BTreeMap<u16, u64>,
    bits: u64,
    classes: [u64; FrameClass::COUNT],
}

fn fault_names(code: u16) -> Vec<&'static str> {
    [
        (fault::SENSORS_TIMEOUT, "sensors_timeout"),
        (fault::COMMAND_TIMEOUT, "command_timeout"),
        (fault::BUS_ERROR, "bus_error"),
        (fault::OVERRUN, "overrun"),
        (fault::INVALID_FRAMES, "invalid_frames"),
    ]
    .into_iter()
    .filter(|(bit, _)| code & bit != 0)
    .map(|(_, name)| name)
    .collect()
}

impl Telemetry {
    /// A fresh translator.
    pub fn new(config: TelemetryConfig) -> Self {
        Self {
            rx: E2eReceiver::new(config.ids.clone()),
            config,
            next_allowed_us: [0; 7],
            gains: (None, None),
            window_start_us: None,
            frames_per_id: BTreeMap::new(),
            bits: 0,
            classes: [0; FrameClass::COUNT],
        }
    }

    fn admit(&mut self, key: Key, now_us: u64) -> bool {
        let Some(rate) = self.config.max_rate_hz.filter(|_| key.decimated()) else { return true };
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
            out.push(Sample { key: Key::Raw, payload: line });
        }
        let result = self.rx.check(frame);
        self.classes[FrameClass::of(&result).index()] += 1;
        let Ok(checked) = result else { return };
        let counter = (frame.len() >= 2
            && self.config.ids.kind_of(frame.id()).is_some_and(|k| k.spec().e2e_data_id.is_some()))
        .then(|| frame.data()[1] & 0x0F);
        let (key, payload) = match checked.message {
            Message::Sensors(s) => (
                Key::Sensors,
                json!({ "t_s": t_s, "counter": counter, "x_m": s.x_m, "p1_pa": s.p1_pa, "p2_pa": s.p2_pa, "lost_frames": checked.lost_frames }),
            ),
            Message::PumpCommand(c) => (
                Key::Command,
                json!({ "t_s": t_s, "counter": counter, "speed_rad_s": c.speed_rad_s, "enable": c.enable, "lost_frames": checked.lost_frames }),
            ),
            Message::OuterGains(g) => {
                self.gains.0 = Some(g);
                return;
            }
            Message::InnerGains(g) => {
                self.gains.1 = Some(g);
                return;
            }
            Message::ControllerDiag(d) => {
                let gain = |g: Option<GainPair>| g.map(|g| json!({ "k": g.k, "eta": g.eta }));
                (
                    Key::Controller,
                    json!({
                        "t_s": t_s,
                        "algorithm": d.algorithm.name(),
                        "x_ref_m": d.x_ref_m,
                        "error_m": d.error_m,
                        "sliding_surface_m_s": d.sliding_surface_m_s,
                        "outer_gains": gain(self.gains.0),
                        "inner_gains": gain(self.gains.1),
                    }),
                )
            }
            Message::Status(s) => (
                if s.node == NodeId::Plant { Key::StatusPlant } else { Key::StatusController },
                json!({ "t_s": t_s, "node": s.node.name(), "state": s.state.name(), "fault_code": s.fault_code, "faults": fault_names(s.fault_code) }),
            ),
            Message::Sync(s) => (Key::Raw, json!({ "step": s.step })),
        };
        if key != Key::Raw && self.admit(key, now_us) {
            out.push(Sample { key, payload: payload.to_string() });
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
        let per_id: serde_json::Map<String, serde_json::Value> =
            self.frames_per_id.iter().map(|(id, n)| (format!("0x{id:03X}"), json!(*n as f64 / span_s))).collect();
        let classes: serde_json::Map<String, serde_json::Value> =
            FrameClass::ALL.iter().map(|c| (c.name().to_string(), json!(self.classes[c.index()]))).collect();
        let payload = json!({
            "t_s": t_s,
            "window_s": span_s,
            "frames_per_s": per_id,
            "bus_load": self.bits as f64 / span_s / self.config.bitrate,
            "bitrate_bit_s": self.config.bitrate,
            "frames_by_class": classes,
            "queue_drops": queue_drops,
        });
        out.push(Sample { key: Key::Bus, payload: payload.to_string() });
        self.window_start_us = Some(now_us);
        self.frames_per_id.clear();
        self.bits = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_protocol::{E2eSender, NodeState, PumpCommand, Sensors, Status};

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
        assert!(out[0].payload.starts_with("(1700000000.500000) vcan0 101#"), "{}", out[0].payload);
        let v: serde_json::Value = serde_json::from_str(&out[1].payload).unwrap_or_default();
        assert_eq!((v["x_m"].as_f64(), v["p1_pa"].as_f64(), v["counter"].as_u64()), (Some(0.25), Some(1e5), Some(0)));
        out.clear();
        let s = tx
            .encode(&Message::Status(Status { node: NodeId::Controller, state: NodeState::Fault, fault_code: 0x11 }))
            .unwrap_or_else(|e| panic!("{e}"));
        t.on_frame(10, 1.0, &s, &mut out);
        let v: serde_json::Value = serde_json::from_str(&out[1].payload).unwrap_or_default();
        assert_eq!(out[1].key, Key::StatusController);
        assert_eq!(v["faults"], json!(["sensors_timeout", "invalid_frames"]));
        assert_eq!(v["state"], "fault");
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
                .encode(&Message::Status(Status { node: NodeId::Plant, state: NodeState::Running, fault_code: 0 }))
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
        let v: serde_json::Value = serde_json::from_str(&out[0].payload).unwrap_or_default();
        assert!((v["frames_per_s"]["0x101"].as_f64().unwrap_or(0.0) - 1001.0).abs() < 1.0, "{v}");
        // 1001 frames of 135 worst-case bits in 1 s at 1 Mbit/s
        assert!((v["bus_load"].as_f64().unwrap_or(0.0) - 0.135).abs() < 0.001, "{v}");
        assert_eq!(v["frames_by_class"]["bad_crc"], 1);
        assert_eq!(v["queue_drops"], 7);
    }
}
