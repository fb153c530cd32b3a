//! `protocol/ehps.dbc` and `tests/golden/vectors.json` are generated; these tests fail when the
//! checked-in files differ from what the code generates. Regenerate with
//! `UPDATE_GOLDEN=1 cargo test -p ehps-protocol --test dbc`.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use ehps_protocol::*;

fn check_or_update(path: &Path, generated: &str) {
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(path, generated).unwrap();
        return;
    }
    let on_disk = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        on_disk == generated,
        "{} differs from what the code generates; run UPDATE_GOLDEN=1 cargo test -p ehps-protocol --test dbc",
        path.display()
    );
}

#[test]
fn checked_in_dbc_matches_the_definitions() {
    check_or_update(&Path::new(env!("CARGO_MANIFEST_DIR")).join("ehps.dbc"), &dbc::generate());
}

/// Frames with their signal values as the Rust decoder sees them: cantools must decode the
/// same frames with `ehps.dbc` to the same values (tests/python/test_dbc.py), and PyPI's
/// autosar-e2e must accept every protected one (tests/python/test_e2e.py).
fn vectors() -> String {
    let ids = CanIds::default();
    let messages = [
        Message::Sync(Sync { step: 123_456 }),
        Message::PumpCommand(PumpCommand { speed_rad_s: 314.159, enable: true }),
        Message::PumpCommand(PumpCommand { speed_rad_s: -271.828, enable: false }),
        Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.0408e5 }),
        Message::Sensors(Sensors { x_m: 0.499_999, p1_pa: 101.37e5, p2_pa: 399.99e5 }),
        Message::Sensors(Sensors { x_m: 0.0, p1_pa: 0.0, p2_pa: 0.0 }),
        Message::ControllerDiag(ControllerDiag {
            algorithm: AlgorithmId::Bsmc,
            x_ref_m: 0.3999,
            error_m: -0.012345,
            sliding_surface_m_s: -1.5,
        }),
        Message::OuterGains(GainPair { k: 512.5, eta: 0.05 }),
        Message::InnerGains(GainPair { k: 50.0, eta: 0.001 }),
        Message::Status(Status {
            node: NodeId::Plant,
            state: NodeState::SafeStop,
            fault_code: 2,
            trip_cause: TripCause::CommandTimeout,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Running,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Fault,
            fault_code: 0x11,
            trip_cause: TripCause::SpeedLimit,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Disabled,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Holding,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Arm }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Disarm }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Reset }),
        Message::Sensors(Sensors { x_m: 0.123_456, p1_pa: 12.34e5, p2_pa: 56.78e5 }),
        Message::PumpCommand(PumpCommand { speed_rad_s: 0.001, enable: true }),
    ];
    let mut rows = Vec::new();
    for (i, m) in messages.iter().enumerate() {
        let frame = encode(m, (i % 16) as u8, &ids).unwrap();
        let decoded = decode(&frame, &ids).unwrap();
        assert_eq!(decoded.message.kind(), m.kind());
        let spec = m.kind().spec();
        let signals: serde_json::Map<String, serde_json::Value> = spec
            .signals
            .iter()
            .map(|s| (s.name.to_string(), serde_json::json!(s.decode(spec.name, frame.padded()).unwrap())))
            .collect();
        rows.push(serde_json::json!({
            "message": spec.name,
            "id": frame.id(),
            "data": frame.data().iter().map(|b| format!("{b:02X}")).collect::<String>(),
            "signals": signals,
        }));
    }
    serde_json::to_string_pretty(&rows).unwrap() + "\n"
}

#[test]
fn checked_in_vectors_match_the_decoder() {
    check_or_update(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/vectors.json"), &vectors());
}
