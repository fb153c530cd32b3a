//! The wire shape of every key, pinned: scripted sequences of frames go through the translator
//! (sans IO, fixed clocks) and each sample's payload must equal `tests/golden/samples.json`: first
//! the native rig's (the native sensor map, no drive), then a CANopen rig's (a CiA 402 drive and
//! a user's sensor map, `tests/data/mapped-sensors.toml`).
//! Payloads are compared as parsed JSON: field names, nesting, nulls and number types
//! (`1.0` is not `1`) count, the order of fields within an object does not.
//!
//! The golden file was first written by the translator that assembled payloads with
//! `serde_json::json!`, before the typed schema; it changes only on purpose. Regenerate with
//! `UPDATE_GOLDEN=1 cargo test -p ehps-telemetry --test samples`.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use ehps_canopen::config::DriveConfig;
use ehps_canopen::emcy::{codes, Emcy};
use ehps_canopen::nmt::{encode_boot_up, encode_heartbeat, NmtState};
use ehps_protocol::*;
use ehps_sensor_map::SensorMap;
use ehps_telemetry::telemetry::{Key, Sample, Telemetry, TelemetryConfig};

fn payload_text(sample: &Sample) -> String {
    sample.payload.to_text()
}

/// Every kind of sample: each message, a frame lost before one (the counter jumps), a repeated
/// counter, a stale frame (wrong sequence), a bad CRC, an unknown identifier, a `Sync` and a
/// `RigCommand` (raw only), gains before and after the diagnostics, both status nodes with and
/// without faults and trip causes, the new states, and one bus statistics window.
fn scripted_native() -> Vec<Sample> {
    let ids = CanIds::default();
    let mut t = Telemetry::new(TelemetryConfig {
        bitrate: 500_000.0,
        ..TelemetryConfig::native(ids.clone(), "vcan0").unwrap()
    });
    let mut tx = E2eSender::new(ids.clone());
    let mut frames = Vec::new();
    let sensors = Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.5e5 });
    frames.push(tx.encode(&sensors).unwrap());
    frames.push(tx.encode(&Message::PumpCommand(PumpCommand { speed_rad_s: -12.5, enable: true })).unwrap());
    let diag = Message::ControllerDiag(ControllerDiag {
        algorithm: AlgorithmId::Bsmc,
        x_ref_m: 0.3,
        error_m: -0.0012,
        sliding_surface_m_s: 0.01,
    });
    frames.push(tx.encode(&diag).unwrap()); // no gains seen yet: both null
    frames.push(tx.encode(&Message::OuterGains(GainPair { k: 50.0, eta: 0.05 })).unwrap());
    frames.push(tx.encode(&diag).unwrap()); // outer only
    frames.push(tx.encode(&Message::InnerGains(GainPair { k: 75.0, eta: 0.001 })).unwrap());
    frames.push(tx.encode(&diag).unwrap()); // both
    let _lost = tx.encode(&sensors).unwrap();
    let after_loss = tx.encode(&Message::Sensors(Sensors { x_m: 0.5, p1_pa: 0.0, p2_pa: 399.99e5 })).unwrap();
    frames.push(after_loss); // lost_frames 1
    frames.push(after_loss); // repeated counter: raw only
    frames.push(tx.encode(&Message::PumpCommand(PumpCommand { speed_rad_s: 0.0, enable: false })).unwrap());
    frames.push(tx.encode(&Message::Sync(Sync { step: 123_456 })).unwrap()); // raw only
    let status = |node, state, fault_code, trip_cause| Message::Status(Status { node, state, fault_code, trip_cause });
    frames.push(tx.encode(&status(NodeId::Plant, NodeState::SafeStop, 2, TripCause::CommandTimeout)).unwrap());
    frames.push(tx.encode(&status(NodeId::Controller, NodeState::Fault, 0x1D, TripCause::OverPressureP1)).unwrap());
    frames.push(tx.encode(&status(NodeId::Controller, NodeState::Running, 0, TripCause::None)).unwrap());
    frames.push(tx.encode(&status(NodeId::Controller, NodeState::Disabled, 0, TripCause::None)).unwrap());
    frames.push(tx.encode(&status(NodeId::Plant, NodeState::Holding, 0, TripCause::None)).unwrap());
    frames.push(tx.encode(&Message::RigCommand(RigCommand { command: RigCommandKind::Arm })).unwrap()); // raw only
                                                                                                        // a stale Sensors frame: counter 0 after 2, a jump of 14, wrong sequence (raw only)
    frames.push(frames[0]);
    frames.push(CanFrame::new(0x101, &[0xFF; 8]).unwrap()); // bad CRC
    frames.push(CanFrame::new(0x7FF, &[1, 2, 3]).unwrap()); // unknown identifier
    let mut out = Vec::new();
    t.statistics(0, 1_700_000_000.0, 0, &mut out); // opens the window
    for (i, f) in frames.iter().enumerate() {
        let i = i as u64;
        t.on_frame(1_000 * i, 1_700_000_000.0 + 0.001_25 * i as f64, f, &mut out);
    }
    t.statistics(500_000, 1_700_000_000.5, 3, &mut out); // under a second: nothing
    t.statistics(1_250_000, 1_700_000_001.25, 3, &mut out);
    out
}

/// The TPDO the master maps: statusword, then velocity actual value (drive units), little-endian.
fn tpdo(node_id: u8, statusword: u16, velocity: i32) -> CanFrame {
    let mut data = statusword.to_le_bytes().to_vec();
    data.extend_from_slice(&velocity.to_le_bytes());
    CanFrame::new(0x180 + u32::from(node_id), &data).unwrap()
}

/// A CANopen rig: the drive (node 4, TPDO1, 100 units per rad/s) boots, goes operational and
/// enabled, reports an over-voltage and faults; the user's map (no E2E: `counter` null) gives
/// the sensors in two messages, one 11-bit and one 29-bit, with an out-of-range position frame
/// between; a native `Sensors` frame (raw only with a user's map), a CANopen SYNC, a repeated
/// heartbeat (no sample) and a short TPDO (wrong length); one bus statistics window.
fn scripted_canopen() -> Vec<Sample> {
    let ids = CanIds::default();
    let map = SensorMap::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mapped-sensors.toml")).unwrap();
    let drive = DriveConfig { node_id: 4, tpdo: 1, velocity_units_per_rad_s: 100.0, ..DriveConfig::default() };
    let config = TelemetryConfig {
        sensor_map: map.clone(),
        drive: Some(drive),
        ..TelemetryConfig::native(ids.clone(), "can0").unwrap()
    };
    config.validate().unwrap();
    let mut t = Telemetry::new(config);
    let mut encoder = map.encoder();
    let mut frames = vec![encode_boot_up(4), encode_heartbeat(4, NmtState::PreOperational)];
    frames.push(encode_heartbeat(4, NmtState::PreOperational)); // no change: no sample
    frames.push(CanFrame::new(0x080, &[]).unwrap()); // SYNC
    frames.push(tpdo(4, 0x0250, 0)); // switch on disabled
    frames.push(encode_heartbeat(4, NmtState::Operational));
    frames.push(tpdo(4, 0x0637, -1571)); // operation enabled, -15.71 rad/s
    let mut sensors = Vec::new();
    encoder.encode(&Sensors { x_m: 0.125, p1_pa: 40.0e5, p2_pa: 12.5e5 }, &mut sensors).unwrap();
    frames.extend(sensors.iter().copied()); // position, pressures: one sample
                                            // out of range (2 m): not used, the set stays incomplete
    frames.push(sensors[0].with_data(&2_000_000i32.to_le_bytes()).unwrap());
    sensors.clear();
    encoder.encode(&Sensors { x_m: 0.126, p1_pa: 40.5e5, p2_pa: 12.0e5 }, &mut sensors).unwrap();
    frames.push(sensors[1]); // pressures first, then the position completes the set
    frames.push(sensors[0]);
    frames.push(E2eSender::new(ids).encode(&Message::Sensors(Sensors { x_m: 0.3, p1_pa: 1e5, p2_pa: 1e5 })).unwrap());
    frames.push(Emcy::new(codes::DC_LINK_OVER_VOLTAGE).encode(4));
    frames.push(tpdo(4, 0x0618, 0)); // fault
    frames.push(CanFrame::new(0x184, &[0x18, 0x06]).unwrap()); // a TPDO too short
    let mut out = Vec::new();
    t.statistics(0, 1_700_000_100.0, 0, &mut out);
    for (i, f) in frames.iter().enumerate() {
        let i = i as u64;
        t.on_frame(1_000 * i, 1_700_000_100.0 + 0.001_25 * i as f64, f, &mut out);
    }
    t.statistics(1_000_000, 1_700_000_101.0, 0, &mut out);
    out
}

fn scripted() -> Vec<Sample> {
    let mut samples = scripted_native();
    samples.extend(scripted_canopen());
    samples
}

fn generated() -> serde_json::Value {
    let rows: Vec<serde_json::Value> = scripted()
        .iter()
        .map(|s| {
            let text = payload_text(s);
            let payload = if s.key == Key::Raw {
                serde_json::Value::String(text)
            } else {
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{:?}: {e}: {text}", s.key))
            };
            serde_json::json!({ "key": s.key.suffix(), "payload": payload })
        })
        .collect();
    serde_json::Value::Array(rows)
}

#[test]
fn every_key_keeps_its_wire_shape() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/samples.json");
    let generated = generated();
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&generated).unwrap() + "\n").unwrap();
        return;
    }
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap_or_default()).unwrap_or_default();
    // compared as the file holds them: written, then read back by the same parser as the file.
    // serde_json's `float_roundtrip` (on whenever a crate of the build asks for it) reads
    // "4000025.000000001" as a different double than its default reader does; through text,
    // both sides meet the same reader
    let generated: serde_json::Value =
        serde_json::from_str(&serde_json::to_string_pretty(&generated).unwrap()).unwrap();
    let (want, got) = (on_disk.as_array().cloned().unwrap_or_default(), generated.as_array().cloned().unwrap());
    for (i, (w, g)) in want.iter().zip(&got).enumerate() {
        assert_eq!(g, w, "sample {i} differs from {}", path.display());
    }
    assert_eq!(
        got.len(),
        want.len(),
        "{} has {} samples, the translator made {}; if that is on purpose, run \
         UPDATE_GOLDEN=1 cargo test -p ehps-telemetry --test samples",
        path.display(),
        want.len(),
        got.len()
    );
}

/// Every key appears in the script, so the golden file pins all of them.
#[test]
fn the_script_covers_every_key() {
    let samples = scripted();
    for key in Key::ALL {
        assert!(samples.iter().any(|s| s.key == key), "{key:?} missing from the script");
    }
}
