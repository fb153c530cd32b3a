//! `SensorMap::native()` is the native protocol: it decodes every frame `ehps_protocol::E2eSender`
//! produces, clean or corrupted, exactly as `ehps_protocol::E2eReceiver` does (the same
//! `FrameClass`, the same lost frames, values to the bit), and its encoder produces the sender's
//! frames.
#![allow(clippy::unwrap_used)]

use ehps_protocol::e2e::p02_crc;
use ehps_protocol::spec::SENSORS_DATA_IDS;
use ehps_protocol::{CanFrame, CanIds, E2eReceiver, E2eSender, FrameClass, Message, Sensors};
use ehps_sensor_map::{SensorDecoder, SensorMap};
use proptest::prelude::*;

/// What happens to a freshly sent frame on its way.
#[derive(Debug, Clone)]
enum Fate {
    /// Arrives as sent.
    Deliver,
    /// Arrives twice.
    Duplicate,
    /// Lost.
    Drop,
    /// One bit flipped (0..64: data bit; the CRC may or may not catch it, mostly it does).
    FlipBit(u8),
    /// Cut to a shorter length.
    Truncate(u8),
    /// Arrives together with a replay of the frame sent `n` frames earlier.
    Replay(u8),
    /// Replaced by arbitrary payload bytes under a valid CRC (out-of-range values, any counter).
    Forge([u8; 8]),
}

fn fate() -> impl Strategy<Value = Fate> {
    prop_oneof![
        6 => Just(Fate::Deliver),
        1 => Just(Fate::Duplicate),
        2 => Just(Fate::Drop),
        2 => (0u8..64).prop_map(Fate::FlipBit),
        1 => (0u8..8).prop_map(Fate::Truncate),
        1 => (1u8..20).prop_map(Fate::Replay),
        1 => any::<[u8; 8]>().prop_map(Fate::Forge),
    ]
}

fn sensors() -> impl Strategy<Value = Sensors> {
    // the protocol's ranges: position 0..=1 m, pressures 0..=400 bar
    (0.0..=1.0f64, 0.0..=400.0e5f64, 0.0..=400.0e5f64).prop_map(|(x_m, p1_pa, p2_pa)| Sensors { x_m, p1_pa, p2_pa })
}

/// Checks one frame with both, compares, and returns the class.
fn compare(rx: &mut E2eReceiver, decoder: &mut SensorDecoder, t: u64, frame: &CanFrame) -> FrameClass {
    let expected = rx.check(frame);
    let got = decoder.on_frame(t, frame).expect("a Sensors frame is the native map's");
    match (&expected, &got) {
        (Ok(checked), Ok(update)) => {
            assert_eq!(FrameClass::of(&expected), update.class(), "{frame:02X?}");
            assert_eq!(checked.lost_frames, update.lost_frames);
            let Message::Sensors(want) = checked.message else { panic!("not Sensors: {checked:?}") };
            let sample = decoder.take_sample().expect("one frame completes the native sample");
            assert_eq!(sample.t_us, t);
            assert_eq!(sample.lost_frames, checked.lost_frames);
            let got = sample.sensors;
            assert_eq!(
                (want.x_m.to_bits(), want.p1_pa.to_bits(), want.p2_pa.to_bits()),
                (got.x_m.to_bits(), got.p1_pa.to_bits(), got.p2_pa.to_bits()),
                "{want:?} vs {got:?}"
            );
        }
        (Err(_), Err(rejected)) => {
            assert_eq!(FrameClass::of(&expected), rejected.class, "{expected:?} vs {rejected}");
            assert!(decoder.take_sample().is_none());
        }
        _ => panic!("receiver {expected:?}, map {got:?}, frame {frame:02X?}"),
    }
    let kind = ehps_protocol::MessageKind::Sensors;
    assert_eq!(rx.last_counter(kind), decoder.last_counter("Sensors"), "counter history");
    FrameClass::of(&expected)
}

/// Sends one frame per step through its fate to a receiver and the native map; returns the
/// classes seen.
fn run(steps: Vec<(Sensors, Fate)>) -> Vec<FrameClass> {
    let mut tx = E2eSender::new(CanIds::default());
    let mut rx = E2eReceiver::new(CanIds::default());
    let mut decoder = SensorMap::native().decoder();
    let mut sent: Vec<CanFrame> = Vec::new();
    let mut classes = Vec::new();
    let mut t = 0u64;
    for (s, fate) in steps {
        let frame = tx.encode(&Message::Sensors(s)).unwrap();
        sent.push(frame);
        let arriving: Vec<CanFrame> = match fate {
            Fate::Deliver => vec![frame],
            Fate::Duplicate => vec![frame, frame],
            Fate::Drop => vec![],
            Fate::FlipBit(bit) => {
                let mut data = *frame.padded();
                data[usize::from(bit / 8)] ^= 1 << (bit % 8);
                vec![frame.with_data(&data).unwrap()]
            }
            Fate::Truncate(len) => vec![frame.with_data(&frame.data()[..usize::from(len)]).unwrap()],
            Fate::Replay(n) => {
                let old = sent.len().saturating_sub(1 + usize::from(n));
                vec![frame, sent[old]]
            }
            Fate::Forge(mut data) => {
                data[0] = p02_crc(&SENSORS_DATA_IDS, &data);
                vec![frame.with_data(&data).unwrap()]
            }
        };
        for f in arriving {
            t += 1_000;
            classes.push(compare(&mut rx, &mut decoder, t, &f));
        }
    }
    classes
}

fn steps() -> impl Strategy<Value = Vec<(Sensors, Fate)>> {
    proptest::collection::vec((sensors(), fate()), 1..80)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn decodes_every_sender_frame_like_the_receiver(steps in steps()) {
        run(steps);
    }

    #[test]
    fn encodes_like_the_sender(values in proptest::collection::vec(sensors(), 1..40)) {
        let mut tx = E2eSender::new(CanIds::default());
        let mut encoder = SensorMap::native().encoder();
        for s in values {
            let mut frames = Vec::new();
            encoder.encode(&s, &mut frames).unwrap();
            prop_assert_eq!(frames, vec![tx.encode(&Message::Sensors(s)).unwrap()]);
        }
    }

    #[test]
    fn a_moved_sensors_id_decodes_like_the_receiver_under_it(id in 0u16..=0x7FF, s in sensors()) {
        prop_assume!(id != 0x101);
        let ids = CanIds { sensors: id, ..CanIds::default() };
        // a valid configuration: no other message under that identifier
        prop_assume!(ids.validate().is_ok());
        let map = SensorMap::native_at(id).unwrap();
        let frame = E2eSender::new(ids.clone()).encode(&Message::Sensors(s)).unwrap();
        let mut decoder = map.decoder();
        compare(&mut E2eReceiver::new(ids), &mut decoder, 1, &frame);
        // the default identifier is no longer the map's
        let default = E2eSender::new(CanIds::default()).encode(&Message::Sensors(s)).unwrap();
        prop_assert!(decoder.on_frame(2, &default).is_none());
        prop_assert_eq!(map.messages().next().unwrap().id, u32::from(id));
    }
}

#[test]
fn the_native_map_file_loads_from_disk_like_the_compiled_in_one() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sensor-map-native.toml");
    let loaded = SensorMap::load(&path).unwrap();
    let native = SensorMap::native();
    assert_eq!(loaded.messages().collect::<Vec<_>>(), native.messages().collect::<Vec<_>>());
    for role in ehps_sensor_map::Role::ALL {
        assert_eq!(loaded.binding(role), native.binding(role));
    }
}

#[test]
fn the_native_map_ignores_other_frames() {
    let mut decoder = SensorMap::native().decoder();
    let mut tx = E2eSender::new(CanIds::default());
    let pump = tx.encode(&Message::PumpCommand(ehps_protocol::PumpCommand { speed_rad_s: 1.0, enable: true })).unwrap();
    assert!(decoder.on_frame(0, &pump).is_none());
    let sensors = tx.encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 })).unwrap();
    let extended = CanFrame::new_extended(sensors.id(), sensors.data()).unwrap();
    assert!(decoder.on_frame(0, &extended).is_none(), "an extended 0x101 is another message");
    assert!(decoder.on_frame(0, &sensors).unwrap().is_ok());
    assert!(SensorMap::native_at(0x800).is_err());
}

/// The exhaustive counter table of the protocol's receiver test, through the map.
#[test]
fn every_counter_jump_is_classified_like_the_receiver() {
    let s = Message::Sensors(Sensors { x_m: 0.1, p1_pa: 2e5, p2_pa: 3e5 });
    let frames: Vec<CanFrame> = (0..16u8).map(|c| ehps_protocol::encode(&s, c, &CanIds::default()).unwrap()).collect();
    for start in 0..16usize {
        for delta in 0..16usize {
            let mut rx = E2eReceiver::new(CanIds::default());
            let mut decoder = SensorMap::native().decoder();
            compare(&mut rx, &mut decoder, 1, &frames[start]);
            compare(&mut rx, &mut decoder, 2, &frames[(start + delta) % 16]);
            compare(&mut rx, &mut decoder, 3, &frames[(start + delta + 1) % 16]);
        }
    }
}

/// The corruptions above reach every class the receiver has for a `Sensors` frame.
#[test]
fn the_corruptions_reach_every_frame_class() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..200 {
        seen.extend(run(steps().new_tree(&mut runner).unwrap().current()));
    }
    let want: std::collections::BTreeSet<FrameClass> =
        FrameClass::ALL.into_iter().filter(|c| *c != FrameClass::UnknownId).collect();
    assert_eq!(seen, want);
}
