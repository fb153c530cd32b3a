//! Encode/decode against golden bytes, round trips, range limits and every frame class.
#![allow(clippy::unwrap_used)]

use ehps_protocol::*;

fn hex(frame: &CanFrame) -> String {
    frame.data().iter().map(|b| format!("{b:02X}")).collect()
}

fn ids() -> CanIds {
    CanIds::default()
}

#[test]
fn golden_bytes() {
    let sensors = Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 });
    let f = encode(&sensors, 3, &ids()).unwrap();
    assert_eq!(f.id(), 0x101);
    // CRC 0x1A; byte 1 = counter 3 + low nibble of x = 250000 µm = 0x3D090 (bits 12..31);
    // P1 = 100 (0.01 bar) = 0x0064; P2 = 204 = 0x00CC, little-endian
    assert_eq!(hex(&f), "1A03093D6400CC00");
    let cmd = Message::PumpCommand(PumpCommand { speed_rad_s: -123.456, enable: true });
    let f = encode(&cmd, 14, &ids()).unwrap();
    assert_eq!(f.id(), 0x100);
    // CRC 0x59; counter 14 and enable in byte 1 (0x1E); speed -123456 = 0xFE1DC0 (24-bit two's complement)
    assert_eq!(hex(&f), "591EC01DFE");
    let f = encode(&cmd, 15, &ids()).unwrap();
    assert_eq!(hex(&f), "161FC01DFE", "counter 15 is a counter like any other");
    let rig = Message::RigCommand(RigCommand { command: RigCommandKind::Reset });
    let f = encode(&rig, 9, &ids()).unwrap();
    // CRC 0xA1; counter 9; Command 3 in byte 2
    assert_eq!((f.id(), hex(&f)), (0x0F0, "A10903".to_string()));
    let status = Message::Status(Status {
        node: NodeId::Controller,
        state: NodeState::SafeStop,
        fault_code: 0x0011,
        trip_cause: TripCause::None,
    });
    let f = encode(&status, 0, &ids()).unwrap();
    assert_eq!((f.id(), hex(&f)), (0x702, "02021100".to_string()));
    let tripped = Message::Status(Status {
        node: NodeId::Controller,
        state: NodeState::Fault,
        fault_code: 0x0001,
        trip_cause: TripCause::SpeedLimit,
    });
    // State 3 in bits 8..11, TripCause 11 in bits 12..15: byte 1 = 0xB3
    assert_eq!(hex(&encode(&tripped, 0, &ids()).unwrap()), "02B30100");
    let f = encode(&Message::Sync(Sync { step: 0x0102_0304 }), 0, &ids()).unwrap();
    assert_eq!((f.id(), hex(&f)), (0x080, "04030201".to_string()));
    let gains = Message::OuterGains(GainPair { k: 50.0, eta: 0.05 });
    let f = encode(&gains, 0, &ids()).unwrap();
    assert_eq!((f.id(), hex(&f)), (0x201, "00004842CDCC4C3D".to_string()));
}

#[test]
fn crc_in_golden_bytes_is_the_profile_2_crc() {
    let f = encode(&Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 }), 3, &ids()).unwrap();
    // bytes 1..8, then DataIDList[3] of Sensors
    let mut bytes = f.data()[1..].to_vec();
    bytes.push(spec::SENSORS_DATA_IDS[3]);
    assert_eq!(f.data()[0], e2e::crc8_h2f(&bytes));
    assert!(e2e::p02_check(&spec::SENSORS_DATA_IDS, f.data()));
    // under another message's list (same counter) the CRC fails
    assert!(!e2e::p02_check(&spec::PUMP_COMMAND_DATA_IDS, f.data()));
}

fn all_messages() -> Vec<Message> {
    vec![
        Message::Sync(Sync { step: 42 }),
        Message::PumpCommand(PumpCommand { speed_rad_s: 314.159, enable: true }),
        Message::PumpCommand(PumpCommand { speed_rad_s: -500.0, enable: false }),
        Message::Sensors(Sensors { x_m: 0.0, p1_pa: 0.0, p2_pa: 400.0e5 }),
        Message::Sensors(Sensors { x_m: 0.5, p1_pa: 101.0e5, p2_pa: 1.0e5 }),
        Message::ControllerDiag(ControllerDiag {
            algorithm: AlgorithmId::Proposed,
            x_ref_m: 0.4,
            error_m: -0.001234,
            sliding_surface_m_s: 0.05,
        }),
        Message::OuterGains(GainPair { k: 50.0, eta: 0.05 }),
        Message::InnerGains(GainPair { k: 50.0, eta: 0.001 }),
        Message::Status(Status {
            node: NodeId::Plant,
            state: NodeState::Running,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Fault,
            fault_code: 0xFFFF,
            trip_cause: TripCause::WrongSequence,
        }),
        Message::Status(Status {
            node: NodeId::Controller,
            state: NodeState::Disabled,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
        Message::Status(Status {
            node: NodeId::Plant,
            state: NodeState::Holding,
            fault_code: 2,
            trip_cause: TripCause::SpeedLimit,
        }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Arm }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Disarm }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Reset }),
    ]
}

fn close(a: &Message, b: &Message) -> bool {
    let tol = |x: f64, y: f64, res: f64| (x - y).abs() <= res * 0.5 + 1e-12;
    match (a, b) {
        (Message::Sensors(a), Message::Sensors(b)) => {
            tol(a.x_m, b.x_m, 1e-6) && tol(a.p1_pa, b.p1_pa, 1e3) && tol(a.p2_pa, b.p2_pa, 1e3)
        }
        (Message::PumpCommand(a), Message::PumpCommand(b)) => {
            a.enable == b.enable && tol(a.speed_rad_s, b.speed_rad_s, 1e-3)
        }
        (Message::ControllerDiag(a), Message::ControllerDiag(b)) => {
            a.algorithm == b.algorithm
                && tol(a.x_ref_m, b.x_ref_m, 1e-5)
                && tol(a.error_m, b.error_m, 1e-6)
                && tol(a.sliding_surface_m_s, b.sliding_surface_m_s, 1e-5)
        }
        (Message::OuterGains(a), Message::OuterGains(b)) | (Message::InnerGains(a), Message::InnerGains(b)) => {
            (a.k - b.k).abs() <= a.k.abs() * 1e-7 && (a.eta - b.eta).abs() <= a.eta.abs() * 1e-7
        }
        _ => a == b,
    }
}

#[test]
fn round_trip_every_message_including_range_limits() {
    let mut tx = E2eSender::new(ids());
    let mut rx = E2eReceiver::new(ids());
    for m in all_messages() {
        let f = tx.encode(&m).unwrap();
        let back = rx.check(&f).unwrap();
        assert!(close(&m, &back.message), "{m:?} came back as {:?}", back.message);
        assert_eq!(back.lost_frames, 0);
    }
}

#[test]
fn values_beyond_the_range_do_not_encode() {
    for m in [
        Message::Sensors(Sensors { x_m: -0.001, p1_pa: 1e5, p2_pa: 1e5 }),
        Message::Sensors(Sensors { x_m: 0.2, p1_pa: 401.0e5, p2_pa: 1e5 }),
        Message::Sensors(Sensors { x_m: f64::NAN, p1_pa: 1e5, p2_pa: 1e5 }),
        Message::PumpCommand(PumpCommand { speed_rad_s: 500.01, enable: true }),
        Message::PumpCommand(PumpCommand { speed_rad_s: f64::INFINITY, enable: true }),
    ] {
        assert!(matches!(encode(&m, 0, &ids()), Err(ProtocolError::OutOfRange { .. })), "{m:?}");
    }
    assert!(encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 }), 15, &ids()).is_ok());
    assert!(encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 1e5, p2_pa: 1e5 }), 16, &ids()).is_err());
}

#[test]
fn every_state_trip_cause_and_command_round_trips_and_values_beyond_their_tables_are_refused() {
    for state in NodeState::ALL {
        for trip_cause in TripCause::ALL {
            let m = Message::Status(Status { node: NodeId::Plant, state, fault_code: 0x0102, trip_cause });
            assert_eq!(decode(&encode(&m, 0, &ids()).unwrap(), &ids()).unwrap().message, m);
        }
    }
    for command in RigCommandKind::ALL {
        for counter in 0..16 {
            let m = Message::RigCommand(RigCommand { command });
            let d = decode(&encode(&m, counter, &ids()).unwrap(), &ids()).unwrap();
            assert_eq!((d.message, d.counter), (m, Some(counter)));
        }
    }
    // State 6..15 are out of range; TripCause uses all of its 4 bits (0..=15, the last four the
    // CiA 402 drive's causes)
    let status = encode(
        &Message::Status(Status {
            node: NodeId::Plant,
            state: NodeState::Init,
            fault_code: 0,
            trip_cause: TripCause::None,
        }),
        0,
        &ids(),
    )
    .unwrap();
    for raw in 0..16u8 {
        let mut data = status.data().to_vec();
        data[1] = raw; // State
        let r = decode(&CanFrame::new(0x701, &data).unwrap(), &ids());
        assert_eq!(r.is_ok(), raw <= 5, "State {raw}");
        data[1] = raw << 4; // TripCause
        let r = decode(&CanFrame::new(0x701, &data).unwrap(), &ids());
        assert!(r.is_ok(), "TripCause {raw}");
    }
    // Command 0 and 4..15 are out of range (a valid CRC over them)
    for raw in 0..16u8 {
        let mut data = [0u8, 0x02, raw];
        data[0] = e2e::p02_crc(&spec::RIG_COMMAND_DATA_IDS, &data);
        let r = decode(&CanFrame::new(0x0F0, &data).unwrap(), &ids());
        match raw {
            1..=3 => assert!(r.is_ok(), "Command {raw}"),
            _ => assert!(matches!(r, Err(ProtocolError::OutOfRange { signal: "Command", .. })), "Command {raw}: {r:?}"),
        }
    }
}

#[test]
fn diag_saturation_keeps_a_diverging_run_reportable() {
    let d = ControllerDiag { algorithm: AlgorithmId::Pid, x_ref_m: 2.0, error_m: -3.0, sliding_surface_m_s: f64::NAN };
    assert!(encode(&Message::ControllerDiag(d), 0, &ids()).is_err());
    let f = encode(&Message::ControllerDiag(d.saturated()), 0, &ids()).unwrap();
    assert!(decode(&f, &ids()).is_ok());
}

#[test]
fn every_frame_class_is_reported() {
    let mut tx = E2eSender::new(ids());
    let mut rx = E2eReceiver::new(ids());
    let sensors = Message::Sensors(Sensors { x_m: 0.1, p1_pa: 2e5, p2_pa: 3e5 });
    let first = tx.encode(&sensors).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&first)), FrameClass::Ok);
    // the same frame again: repeated counter
    assert_eq!(FrameClass::of(&rx.check(&first)), FrameClass::RepeatedCounter);
    // skip two frames: lost frames, message still delivered
    tx.encode(&sensors).unwrap();
    tx.encode(&sensors).unwrap();
    let fourth = tx.encode(&sensors).unwrap();
    let r = rx.check(&fourth);
    assert_eq!(FrameClass::of(&r), FrameClass::LostFrames);
    assert_eq!(r.unwrap().lost_frames, 2);
    // a jump of 4 (three lost, more than the default max_delta_counter): wrong sequence, not used
    let far = encode(&sensors, 3 + 4, &ids()).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&far)), FrameClass::WrongSequence);
    // ... and the stale first frame again: its counter 0 is 13 behind, a wrong sequence too
    assert!(matches!(rx.check(&first), Err(ProtocolError::WrongSequence { previous: 3, counter: 0, .. })));
    // neither moved the history: the frame after the fourth is fine
    let fifth = tx.encode(&sensors).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&fifth)), FrameClass::Ok);
    // a flipped payload bit: bad CRC
    let mut bytes = tx.encode(&sensors).unwrap().data().to_vec();
    bytes[5] ^= 0x01;
    let corrupt = CanFrame::new(0x101, &bytes).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&corrupt)), FrameClass::BadCrc);
    // a short frame
    let short = CanFrame::new(0x101, &bytes[..7]).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&short)), FrameClass::WrongLength);
    // unknown identifier
    let unknown = CanFrame::new(0x555, &[1, 2]).unwrap();
    assert_eq!(rx.check(&unknown), Err(ProtocolError::UnknownId { id: 0x555 }));
    // a valid CRC over an out-of-range position (0.6 m is fine, 1.04 m is beyond the range)
    let mut data = [0u8; 8];
    spec::POSITION.write_raw(&mut data, 1_040_000);
    data[1] |= 0x06; // counter 6
    data[0] = e2e::p02_crc(&spec::SENSORS_DATA_IDS, &data);
    let out = CanFrame::new(0x101, &data).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&out)), FrameClass::OutOfRange);
    // a frame sent under another message's ID fails its CRC (the data ID differs)
    let cmd = encode(&Message::PumpCommand(PumpCommand { speed_rad_s: 1.0, enable: true }), 0, &ids()).unwrap();
    let moved = CanFrame::new(0x101, &[cmd.data(), &[0, 0, 0]].concat()).unwrap();
    assert_eq!(FrameClass::of(&rx.check(&moved)), FrameClass::BadCrc);
}

#[test]
fn configured_ids_move_messages() {
    let custom = CanIds { sensors: 0x321, ..CanIds::default() };
    let f = encode(&Message::Sensors(Sensors { x_m: 0.1, p1_pa: 2e5, p2_pa: 3e5 }), 0, &custom).unwrap();
    assert_eq!(f.id(), 0x321);
    assert!(decode(&f, &custom).is_ok());
    assert_eq!(decode(&f, &CanIds::default()), Err(ProtocolError::UnknownId { id: 0x321 }));
}

#[test]
fn status_on_the_wrong_node_id_is_rejected() {
    let plant = Status { node: NodeId::Plant, state: NodeState::Init, fault_code: 0, trip_cause: TripCause::None };
    let f = encode(&Message::Status(plant), 0, &ids()).unwrap();
    let moved = CanFrame::new(0x702, f.data()).unwrap();
    assert!(matches!(decode(&moved, &ids()), Err(ProtocolError::OutOfRange { signal: "Node", .. })));
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 20_000, ..ProptestConfig::default() })]

        /// Arbitrary identifiers, lengths and bytes never panic the decoder or the checker.
        #[test]
        fn arbitrary_frames_never_panic(id in 0u32..0x800, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let frame = CanFrame::new(id, &data).unwrap();
            let mut rx = E2eReceiver::new(CanIds::default());
            let r = rx.check(&frame);
            let _ = FrameClass::of(&r);
            let _ = rx.check(&frame);
        }

        /// The protocol's own IDs with arbitrary payloads: decoded values, when accepted, are in range.
        #[test]
        fn accepted_values_are_in_range(pick in 0usize..MessageKind::COUNT, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let kind = MessageKind::ALL[pick];
            let frame = CanFrame::new(u32::from(kind.spec().default_id), &data).unwrap();
            if let Ok(d) = decode(&frame, &CanIds::default()) {
                if let Message::Sensors(s) = d.message {
                    prop_assert!((0.0..=1.0).contains(&s.x_m) && s.p1_pa <= 400.0e5 && s.p2_pa <= 400.0e5);
                }
                if let Message::PumpCommand(c) = d.message {
                    prop_assert!(c.speed_rad_s.abs() <= 500.0);
                }
                if d.message.kind().spec().e2e_data_id_list.is_some() {
                    prop_assert_eq!(d.counter, Some(data[1] & 0x0F));
                }
            }
        }

        /// Round trip of arbitrary in-range sensor values within half a resolution step.
        #[test]
        fn sensors_round_trip(x in 0.0f64..=1.0, p1 in 0.0f64..=400.0e5, p2 in 0.0f64..=400.0e5, c in 0u8..=15) {
            let m = Message::Sensors(Sensors { x_m: x, p1_pa: p1, p2_pa: p2 });
            let d = decode(&encode(&m, c, &CanIds::default()).unwrap(), &CanIds::default()).unwrap();
            prop_assert!(close(&m, &d.message));
            prop_assert_eq!(d.counter, Some(c));
        }
    }
}
