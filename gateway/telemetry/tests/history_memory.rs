//! The history's memory per rig at the default depth (10 s) on the native 1 kHz rig's bus, frame
//! for frame as the controller and plant send it (Sensors and PumpCommand every period, the three
//! diagnostic frames at 50 Hz, both Status frames at 10 Hz), on a virtual clock: the figure the
//! README states, and a bound on it.
//!
//!     cargo test --release -p ehps-telemetry --test history_memory -- --nocapture
#![allow(clippy::unwrap_used)]

use ehps_protocol::*;
use ehps_telemetry::history::{History, HistoryConfig};
use ehps_telemetry::schema::Key;
use ehps_telemetry::telemetry::{Telemetry, TelemetryConfig};

#[test]
fn ten_seconds_of_a_1_khz_rig_fit_in_a_few_megabytes() {
    let mut telemetry = Telemetry::new(TelemetryConfig::native(CanIds::default(), "can0").unwrap());
    // as the gateway keeps them: the published bytes behind an `Arc`
    let mut history = History::<std::sync::Arc<[u8]>>::new(HistoryConfig::default());
    let mut tx = E2eSender::new(CanIds::default());
    let mut samples = Vec::new();
    let (t0, periods) = (1.8e9, 15_000u64); // 15 s: the ring is full and forgetting
    for k in 0..periods {
        let t_s = t0 + k as f64 * 1e-3;
        let x = 0.25 + 0.05 * (k as f64 * 1e-3).sin();
        let mut frames = vec![
            Message::Sensors(Sensors { x_m: x, p1_pa: 31.5e5, p2_pa: 47.25e5 }),
            Message::PumpCommand(PumpCommand { speed_rad_s: -12.345, enable: true }),
        ];
        if k % 20 == 0 {
            frames.push(Message::OuterGains(GainPair { k: 50.0, eta: 0.05 }));
            frames.push(Message::InnerGains(GainPair { k: 75.0, eta: 0.001 }));
            frames.push(Message::ControllerDiag(ControllerDiag {
                algorithm: AlgorithmId::Proposed,
                x_ref_m: x,
                error_m: 1.2e-5,
                sliding_surface_m_s: 1e-3,
            }));
        }
        if k % 100 == 0 {
            for node in [NodeId::Plant, NodeId::Controller] {
                frames.push(Message::Status(Status {
                    node,
                    state: NodeState::Running,
                    fault_code: 0,
                    trip_cause: TripCause::None,
                }));
            }
        }
        for m in &frames {
            telemetry.on_frame(k * 1000, t_s, &tx.encode(m).unwrap(), &mut samples);
        }
        if k % 1000 == 999 {
            telemetry.statistics(k * 1000, t_s, 0, &mut samples);
        }
        for (seq, s) in samples.drain(..).enumerate() {
            history.push(s.key, t_s, seq as u64, std::sync::Arc::from(s.payload.to_text().as_bytes()));
        }
    }
    let end = t0 + (periods - 1) as f64 * 1e-3;
    let per_key: Vec<(Key, usize)> =
        Key::ALL.into_iter().map(|k| (k, history.range(k, f64::NEG_INFINITY, f64::INFINITY).len())).collect();
    // and the `Arc`'s two counts per sample, which `bytes` does not see
    let mib = (history.bytes() + 16 * history.len()) as f64 / (1024.0 * 1024.0);
    println!(
        "history at the default depth (10 s), native 1 kHz rig: {} samples, {mib:.2} MiB; per key {per_key:?}",
        history.len()
    );
    // 10 s of each periodic key, to the period (the first sample kept is within the depth)
    let count = |k: Key| per_key.iter().find(|(key, _)| *key == k).map(|(_, n)| *n).unwrap();
    assert!((10_000..=10_001).contains(&count(Key::Sensors)), "{per_key:?}");
    assert_eq!(count(Key::StatusPlant), 1, "the latest only");
    assert!(history.range(Key::Sensors, end - 10.0, end).len() >= 10_000);
    assert!(mib < 16.0, "{mib} MiB");
}
