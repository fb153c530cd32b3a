//! The master's own frames, byte for byte, with an emulated drive answering.

use super::*;
use crate::EmulatedDrive;

fn bytes(frames: &[CanFrame]) -> Vec<(u32, Vec<u8>)> {
    frames.iter().map(|f| (cob::cob_id(f), f.data().to_vec())).collect()
}

/// Delivers `out` to the drive and its answers back until quiet; returns what the master sent
/// (including `out`).
fn settle(m: &mut Cia402Master, d: &mut EmulatedDrive, now: u64, out: Vec<CanFrame>) -> Vec<CanFrame> {
    let (mut to_drive, mut sent) = (out, Vec::new());
    while !to_drive.is_empty() {
        let mut to_master = Vec::new();
        for f in std::mem::take(&mut to_drive) {
            d.on_frame(now, &f, &mut to_master);
            sent.push(f);
        }
        for f in to_master {
            m.on_frame(now, &f, &mut to_drive);
        }
    }
    sent
}

fn cycle(m: &mut Cia402Master, d: &mut EmulatedDrive, now: u64) -> Vec<CanFrame> {
    let mut out = Vec::new();
    m.poll(now, &mut out);
    m.on_sync_due(now, &mut out);
    let mut from_drive = Vec::new();
    d.poll(now, &mut from_drive);
    for f in from_drive {
        m.on_frame(now, &f, &mut out);
    }
    settle(m, d, now, out)
}

fn running(cfg: DriveConfig) -> (Cia402Master, EmulatedDrive, u64) {
    let mut m = Cia402Master::new(cfg.clone(), 1_000).unwrap();
    let mut d = EmulatedDrive::new(cfg.node_id, cfg.velocity_units_per_rad_s).unwrap();
    d.start(0, &mut Vec::new());
    let mut out = Vec::new();
    m.enable(0, &mut out).unwrap();
    assert_eq!(bytes(&out), vec![(0x000, vec![0x82, 0x04])], "NMT reset communication of node 4");
    let sent = settle(&mut m, &mut d, 0, out);
    assert_eq!(bytes(&sent[1..2]), vec![(0x604, vec![0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])], "read 0x1000");
    assert_eq!(bytes(&sent[sent.len() - 1..]), vec![(0x000, vec![0x01, 0x04])], "NMT start last");
    let mut now = 1_000;
    while !m.is_running() {
        cycle(&mut m, &mut d, now);
        now += 1_000;
        assert!(now < 100_000);
    }
    (m, d, now)
}

#[test]
fn golden_rpdo_sync_and_heartbeat_frames() {
    let (mut m, _drive, now) = running(DriveConfig::default());
    let mut out = Vec::new();
    m.set_target(100.0, &mut out).unwrap();
    assert_eq!(bytes(&out), vec![(0x204, vec![0x0F, 0x00, 0x4D, 0x25, 0x00, 0x00])], "9549 = 100 rad/s in 0.1 rpm");
    m.on_sync_due(now, &mut out);
    assert_eq!(bytes(&out[1..]), vec![(0x080, vec![])], "no second RPDO in the period");
    out.clear();
    m.on_sync_due(now + 1_000, &mut out);
    assert_eq!(bytes(&out), vec![(0x204, vec![0x0F, 0x00, 0x4D, 0x25, 0x00, 0x00]), (0x080, vec![])], "cyclic refresh");
    out.clear();
    m.set_target(-1.0, &mut out).unwrap();
    assert_eq!(out[0].data(), &[0x0F, 0x00, 0xA1, 0xFF, 0xFF, 0xFF], "−95.49 rounds to −95");
    out.clear();
    m.poll(100_000, &mut out);
    assert_eq!(bytes(&out), vec![(0x764, vec![0x05])], "the master's heartbeat");
    assert!(m.set_target(f64::NAN, &mut out).is_err());
}

#[test]
fn golden_stop_sequence() {
    let (mut m, mut d, now) = running(DriveConfig::default());
    let mut out = Vec::new();
    m.stop(now, &mut out);
    assert_eq!(bytes(&out), vec![(0x204, vec![0x0F, 0x00, 0, 0, 0, 0])], "target 0, still enabled");
    let sent = cycle(&mut m, &mut d, now + 1_000);
    assert_eq!(bytes(&sent), vec![(0x080, vec![]), (0x204, vec![0x07, 0x00, 0, 0, 0, 0])], "then disable operation");
    let sent = cycle(&mut m, &mut d, now + 2_000);
    assert_eq!(bytes(&sent), vec![(0x080, vec![]), (0x000, vec![0x02, 0x04])], "confirmed by the TPDO: NMT stop");
    assert_eq!(m.phase(), MasterPhase::Stopped);
    assert_eq!(d.drive_state(), DriveState::SwitchedOn);
}

#[test]
fn golden_fault_reset_edge() {
    let (mut m, mut d, now) = running(DriveConfig::default());
    let mut out = Vec::new();
    d.inject_fault(0x5000, now, &mut out);
    for f in &out {
        m.on_frame(now, f, &mut Vec::new());
    }
    assert_eq!(m.trip(), Some(TripCause::Emcy { code: 0x5000 }));
    m.fault_reset(now, &mut Vec::new()).unwrap();
    let mut m2 = m.clone();
    let sent = cycle(&mut m, &mut d, now + 1_000);
    assert_eq!(bytes(&sent), vec![(0x080, vec![])], "0x0000 went out with fault_reset; this SYNC applies it");
    let sent = cycle(&mut m, &mut d, now + 2_000);
    assert_eq!(bytes(&sent), vec![(0x204, vec![0x80, 0x00, 0, 0, 0, 0]), (0x080, vec![])], "the rising edge");
    assert_eq!(d.drive_state(), DriveState::SwitchOnDisabled);
    let mut out = Vec::new();
    m2.phase = Phase::Tripped(TripCause::BootUp);
    m2.fault_reset(now, &mut out).unwrap();
    assert_eq!(
        bytes(&out),
        vec![(0x000, vec![0x01, 0x04]), (0x204, vec![0x00, 0x00, 0, 0, 0, 0])],
        "no operational heartbeat seen yet: NMT start first, then bit 7 low"
    );
    assert_eq!(m.enable(now, &mut Vec::new()).map(|_| m.phase()), Ok(MasterPhase::Enabling));
    assert!(matches!(
        m.enable(now, &mut Vec::new()),
        Err(CanopenError::WrongPhase { action: "enable", phase: "enabling" })
    ));
}

#[test]
fn the_transition_timeout_must_span_three_control_periods() {
    let e = Cia402Master::new(DriveConfig::default(), 200_000).unwrap_err();
    assert_eq!(
        e.to_string(),
        "drive configuration: transition_timeout_s = 0.5 is shorter than 3 control periods of 200000 µs (RPDO, SYNC, TPDO)"
    );
    assert!(Cia402Master::new(DriveConfig::default(), 0).is_err());
    assert!(Cia402Master::new(DriveConfig { node_id: 0, ..DriveConfig::default() }, 1_000).is_err());
}

/// The TPDO a drive sends after a SYNC: statusword and velocity actual (0x184 for node 4).
fn tpdo(statusword: u16, velocity: i32) -> CanFrame {
    let mut data = statusword.to_le_bytes().to_vec();
    data.extend_from_slice(&velocity.to_le_bytes());
    CanFrame::new(0x184, &data).unwrap_or_else(|e| panic!("{e}"))
}

fn trips(m: &mut Cia402Master) -> Vec<TripCause> {
    std::iter::from_fn(|| m.poll_event())
        .filter_map(|e| match e {
            MasterEvent::Tripped(cause) => Some(cause),
            _ => None,
        })
        .collect()
}

#[test]
fn a_statusword_fault_or_leaving_operation_trips_without_an_emcy() {
    // a drive that faults, or drops out of operation enabled, but whose EMCY is lost or never
    // sent: the statusword in its TPDO alone must trip the master (issue 10's "statusword fault")
    let (mut m, _drive, now) = running(DriveConfig::default());
    while m.poll_event().is_some() {}
    m.on_frame(now, &tpdo(0x0637, 0), &mut Vec::new());
    assert_eq!(trips(&mut m), vec![], "operation enabled is no trip");
    m.on_frame(now + 1_000, &tpdo(0x0638, 0), &mut Vec::new());
    assert_eq!(trips(&mut m), vec![TripCause::Fault { statusword: 0x0638 }]);

    let (mut m, _drive, now) = running(DriveConfig::default());
    while m.poll_event().is_some() {}
    // switched on (0x0233): the drive left operation enabled by itself
    m.on_frame(now, &tpdo(0x0233, 0), &mut Vec::new());
    let t = trips(&mut m);
    assert!(matches!(t.as_slice(), [TripCause::LeftOperationEnabled { .. }]), "{t:?}");
}
