//! The emulated drive frame by frame: boot-up, NMT, SDO, PDOs, heartbeats, faults.

use super::*;
use crate::nmt::{encode_heartbeat, encode_nmt};
use crate::sdo::{AbortCode, SdoClient, SdoOutcome};
use crate::sync::encode_sync;

const SCALE: f64 = 600.0 / std::f64::consts::TAU;

fn f(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).unwrap()
}

fn ids(frames: &[CanFrame]) -> Vec<u32> {
    frames.iter().map(cob::cob_id).collect()
}

fn started() -> (EmulatedDrive, Vec<CanFrame>) {
    let mut d = EmulatedDrive::new(4, SCALE).unwrap();
    let mut out = Vec::new();
    d.start(0, &mut out);
    (d, out)
}

/// Writes by SDO through a client, as a master does.
fn sdo_write(d: &mut EmulatedDrive, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
    let mut c = SdoClient::new(4, 1_000).unwrap();
    let mut req = Vec::new();
    c.download(index, sub, data.to_vec(), 0, &mut req).unwrap();
    for _ in 0..100 {
        let mut resp = Vec::new();
        for r in req.drain(..) {
            d.on_frame(0, &r, &mut resp);
        }
        for r in resp.iter().filter(|r| cob::cob_id(r) == 0x584) {
            match c.on_frame(r, 0, &mut req) {
                Some(Ok(_)) => return Ok(()),
                Some(Err(CanopenError::SdoAborted { code, .. })) => return Err(code),
                Some(Err(e)) => panic!("{e}"),
                None => {}
            }
        }
    }
    panic!("no SDO response");
}

fn sdo_read(d: &mut EmulatedDrive, index: u16, sub: u8) -> Vec<u8> {
    let mut c = SdoClient::new(4, 1_000).unwrap();
    let mut req = Vec::new();
    c.upload(index, sub, 0, &mut req).unwrap();
    for _ in 0..100 {
        let mut resp = Vec::new();
        for r in req.drain(..) {
            d.on_frame(0, &r, &mut resp);
        }
        for r in resp.iter().filter(|r| cob::cob_id(r) == 0x584) {
            if let Some(result) = c.on_frame(r, 0, &mut req) {
                let Ok(SdoOutcome::Uploaded { data, .. }) = result else { panic!("{result:?}") };
                return data;
            }
        }
    }
    panic!("no SDO response");
}

/// Remaps RPDO1 to controlword + target velocity with `tt` and makes the drive operational.
fn operational(tt: u8) -> EmulatedDrive {
    let (mut d, _) = started();
    for w in
        crate::pdo::remap_sequence(PdoKind::Rpdo(1), 4, &[crate::pdo::CONTROLWORD, crate::pdo::TARGET_VELOCITY], tt)
            .unwrap()
            .into_iter()
            .chain(
                crate::pdo::remap_sequence(
                    PdoKind::Tpdo(1),
                    4,
                    &[crate::pdo::STATUSWORD, crate::pdo::VELOCITY_ACTUAL],
                    1,
                )
                .unwrap(),
            )
    {
        sdo_write(&mut d, w.index, w.sub, &w.data).unwrap();
    }
    d.on_frame(0, &encode_nmt(NmtCommand::Start, 4), &mut Vec::new());
    d
}

fn rpdo(cw: u16, target: i32) -> CanFrame {
    let mut data = cw.to_le_bytes().to_vec();
    data.extend_from_slice(&target.to_le_bytes());
    f(0x204, &data)
}

#[test]
fn boots_with_a_boot_up_frame_and_ignores_the_bus_before() {
    let mut d = EmulatedDrive::new(4, SCALE).unwrap();
    let mut out = Vec::new();
    d.on_frame(0, &f(0x604, &[0x40, 0, 0x10, 0, 0, 0, 0, 0]), &mut out);
    d.poll(1_000_000, &mut out);
    assert!(out.is_empty(), "powered off");
    d.start(0, &mut out);
    assert_eq!(out, vec![f(0x704, &[0x00])]);
    assert_eq!(
        (d.nmt_state(), d.drive_state(), d.statusword()),
        (Some(NmtState::PreOperational), DriveState::SwitchOnDisabled, 0x0240)
    );
    out.clear();
    d.on_frame(0, &f(0x604, &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]), &mut out);
    assert_eq!(out, vec![f(0x584, &[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])]);
    assert_eq!(sdo_read(&mut d, 0x1008, 0), b"ehps emulated CiA 402 drive");
    assert!(EmulatedDrive::new(0, SCALE).is_err());
    assert!(EmulatedDrive::new(4, 0.0).is_err());
}

#[test]
fn nmt_gates_sdo_and_pdos_and_resets_send_boot_up() {
    let (mut d, _) = started();
    let mut out = Vec::new();
    d.on_frame(0, &rpdo(0x06, 0), &mut out);
    assert_eq!(d.drive_state(), DriveState::SwitchOnDisabled, "no PDOs in pre-operational");
    d.on_frame(0, &encode_nmt(NmtCommand::Start, 0), &mut out);
    assert_eq!(d.nmt_state(), Some(NmtState::Operational), "broadcast");
    d.on_frame(0, &f(0x204, &[0x06, 0x00]), &mut out);
    assert_eq!(d.drive_state(), DriveState::ReadyToSwitchOn, "default RPDO1 maps the controlword, event-driven");
    d.on_frame(0, &encode_nmt(NmtCommand::Stop, 5), &mut out);
    assert_eq!(d.nmt_state(), Some(NmtState::Operational), "another node's command");
    d.on_frame(0, &encode_nmt(NmtCommand::Stop, 4), &mut out);
    assert_eq!(d.nmt_state(), Some(NmtState::Stopped));
    out.clear();
    d.on_frame(0, &f(0x604, &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]), &mut out);
    assert!(out.is_empty(), "no SDO in stopped (CiA 301 table 46)");
    d.on_frame(0, &encode_nmt(NmtCommand::EnterPreOperational, 4), &mut out);
    assert_eq!(sdo_read(&mut d, 0x6041, 0), vec![0x21, 0x02]);
    sdo_write(&mut d, 0x1017, 0, &100u16.to_le_bytes()).unwrap();
    d.on_frame(0, &encode_nmt(NmtCommand::ResetCommunication, 4), &mut out);
    assert_eq!(out, vec![f(0x704, &[0])]);
    assert_eq!(d.od().get(0x1017, 0), 0, "communication reset");
    assert_eq!(d.drive_state(), DriveState::ReadyToSwitchOn, "the drive state survives a communication reset");
    out.clear();
    d.on_frame(0, &encode_nmt(NmtCommand::ResetNode, 4), &mut out);
    assert_eq!((ids(&out), d.drive_state()), (vec![0x704], DriveState::SwitchOnDisabled));
}

#[test]
fn heartbeats_follow_0x1017_and_carry_the_nmt_state() {
    let (mut d, _) = started();
    let mut out = Vec::new();
    d.poll(1_000_000, &mut out);
    assert!(out.is_empty(), "0x1017 = 0");
    let mut c = SdoClient::new(4, 1_000).unwrap();
    let mut req = Vec::new();
    c.download(0x1017, 0, 100u16.to_le_bytes().to_vec(), 1_000_000, &mut req).unwrap();
    d.on_frame(1_000_000, &req[0], &mut out);
    out.clear();
    for t in (1_000_000..=1_300_000).step_by(10_000) {
        d.poll(t, &mut out);
    }
    assert_eq!(out, vec![f(0x704, &[0x7F]); 3]);
    d.on_frame(1_300_000, &encode_nmt(NmtCommand::Start, 4), &mut out);
    out.clear();
    d.poll(1_400_000, &mut out);
    assert_eq!(out, vec![f(0x704, &[0x05]), f(0x184, &[0x40, 0x02])], "and TPDO1 (type 255) on entering operational");
}

#[test]
fn synchronous_rpdos_act_at_the_next_sync_and_tpdos_go_out_per_type() {
    let mut d = operational(1);
    let mut out = Vec::new();
    d.on_frame(0, &rpdo(0x06, 0), &mut out);
    assert_eq!(d.drive_state(), DriveState::SwitchOnDisabled, "type 1: waits for SYNC");
    d.on_frame(0, &encode_sync(None), &mut out);
    assert_eq!(d.drive_state(), DriveState::ReadyToSwitchOn);
    assert_eq!(out, vec![f(0x184, &[0x21, 0x02, 0, 0, 0, 0])], "TPDO1 type 1 after the SYNC");
    d.on_frame(0, &rpdo(0x07, 0), &mut out);
    d.on_frame(0, &rpdo(0x0F, 9549), &mut out);
    out.clear();
    d.on_frame(0, &encode_sync(None), &mut out);
    assert_eq!(d.drive_state(), DriveState::OperationEnabled, "the last RPDO before the SYNC counts: 3 + 4 at once");
    assert!((d.target_velocity_rad_s() - 100.0).abs() < 0.01);
    d.set_velocity_actual_rad_s(d.target_velocity_rad_s());
    out.clear();
    d.on_frame(0, &encode_sync(None), &mut out);
    assert_eq!(out, vec![f(0x184, &[0x37, 0x06, 0x4D, 0x25, 0, 0])], "operation enabled, target reached, 9549");
    // Type 2: every second SYNC.
    for w in [
        (0x1800u16, 1u8, 0xC000_0184u32.to_le_bytes().to_vec()),
        (0x1800, 2, vec![2]),
        (0x1800, 1, 0x4000_0184u32.to_le_bytes().to_vec()),
    ] {
        sdo_write(&mut d, w.0, w.1, &w.2).unwrap();
    }
    out.clear();
    for _ in 0..4 {
        d.on_frame(0, &encode_sync(None), &mut out);
    }
    assert_eq!(ids(&out), vec![0x184, 0x184]);
    // Halt (bit 8) stops the motion without leaving operation enabled.
    d.on_frame(0, &rpdo(0x010F, 9549), &mut out);
    d.on_frame(0, &encode_sync(None), &mut out);
    assert_eq!((d.drive_state(), d.target_velocity_rad_s()), (DriveState::OperationEnabled, 0.0));
}

#[test]
fn event_rpdos_act_at_once_and_event_tpdos_go_out_on_change() {
    let mut d = operational(255);
    sdo_write(&mut d, 0x1800, 1, &0xC000_0184u32.to_le_bytes()).unwrap();
    sdo_write(&mut d, 0x1800, 2, &[255]).unwrap();
    sdo_write(&mut d, 0x1800, 1, &0x4000_0184u32.to_le_bytes()).unwrap();
    let mut out = Vec::new();
    d.on_frame(0, &rpdo(0x06, 0), &mut out);
    assert_eq!(d.drive_state(), DriveState::ReadyToSwitchOn, "type 255: at reception");
    d.poll(1_000, &mut out);
    d.poll(2_000, &mut out);
    assert_eq!(out, vec![f(0x184, &[0x21, 0x02, 0, 0, 0, 0])], "once, on change");
    d.on_frame(0, &f(0x204, &[0x07]), &mut out);
    assert_eq!(out.last().map(cob::cob_id), Some(0x084), "short RPDO: EMCY");
    assert_eq!(Emcy::decode(out.last().unwrap()).unwrap().unwrap().1.error_code, codes::PDO_LENGTH);
    assert_eq!(d.drive_state(), DriveState::ReadyToSwitchOn, "not processed");
}

#[test]
fn lost_master_heartbeat_faults_the_drive_and_drops_it_to_pre_operational() {
    let mut d = operational(1);
    sdo_write(&mut d, 0x1016, 1, &((100u32 << 16) | 300).to_le_bytes()).unwrap();
    let mut out = Vec::new();
    for cw in [0x06, 0x07, 0x0F] {
        d.on_frame(0, &rpdo(cw, 0), &mut out);
        d.on_frame(0, &encode_sync(None), &mut out);
    }
    assert_eq!(d.drive_state(), DriveState::OperationEnabled);
    d.poll(10_000_000, &mut out);
    assert_eq!(d.drive_state(), DriveState::OperationEnabled, "not monitored before the first heartbeat");
    d.on_frame(10_000_000, &encode_heartbeat(100, NmtState::Operational), &mut out);
    out.clear();
    d.poll(10_299_999, &mut out);
    assert!(out.is_empty());
    d.poll(10_300_000, &mut out);
    assert_eq!(out, vec![f(0x084, &[0x30, 0x81, 0x11, 0, 0, 0, 0, 0])], "EMCY 0x8130 once");
    assert_eq!((d.drive_state(), d.error_code()), (DriveState::Fault, 0x8130), "standstill: the reaction completes");
    assert_eq!(d.nmt_state(), Some(NmtState::PreOperational), "0x1029:01 = 0");
    assert_eq!(d.od().get(0x1001, 0), 0x11);
    // Fault reset by SDO (edge of bit 7): EMCY 0x0000, error cleared.
    sdo_write(&mut d, 0x6040, 0, &[0x00, 0x00]).unwrap();
    out.clear();
    d.on_frame(0, &f(0x604, &[0x2B, 0x40, 0x60, 0x00, 0x80, 0x00, 0, 0]), &mut out);
    assert_eq!(ids(&out), vec![0x584, 0x084]);
    assert_eq!(out[1].data(), &[0, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!((d.drive_state(), d.error_code()), (DriveState::SwitchOnDisabled, 0));
}

#[test]
fn connection_loss_options_and_nmt_stop_while_enabled() {
    for (option, expected) in
        [(0i16, DriveState::OperationEnabled), (2, DriveState::SwitchOnDisabled), (3, DriveState::SwitchOnDisabled)]
    {
        let mut d = operational(255);
        sdo_write(&mut d, 0x6007, 0, &option.to_le_bytes()).unwrap();
        sdo_write(&mut d, 0x1016, 1, &((100u32 << 16) | 300).to_le_bytes()).unwrap();
        let mut out = Vec::new();
        d.on_frame(0, &rpdo(0x0F, 0), &mut out);
        d.on_frame(0, &rpdo(0x06, 0), &mut out);
        d.on_frame(0, &rpdo(0x0F, 0), &mut out);
        assert_eq!(d.drive_state(), DriveState::OperationEnabled);
        d.on_frame(0, &encode_heartbeat(100, NmtState::Operational), &mut out);
        out.clear();
        d.poll(300_000, &mut out);
        assert_eq!(ids(&out), vec![0x084], "option {option}: EMCY 0x8130 in any case");
        assert_eq!(d.drive_state(), expected, "option {option}");
    }
    let mut d = operational(255);
    let mut out = Vec::new();
    for cw in [0x06, 0x0F] {
        d.on_frame(0, &rpdo(cw, 0), &mut out);
    }
    d.on_frame(0, &encode_nmt(NmtCommand::Stop, 4), &mut out);
    assert_eq!((d.drive_state(), d.error_code()), (DriveState::FaultReactionActive, NMT_CONNECTION_LOST));
    d.set_velocity_actual_rad_s(50.0);
    d.poll(100_000, &mut out);
    assert_eq!(d.drive_state(), DriveState::FaultReactionActive, "still turning");
    d.poll(FAULT_REACTION_MAX_US, &mut out);
    assert_eq!(d.drive_state(), DriveState::Fault, "at the latest after 0.5 s");
}

#[test]
fn injected_faults_and_the_target_outside_operation_enabled() {
    let mut d = operational(255);
    let mut out = Vec::new();
    for cw in [0x06, 0x0F] {
        d.on_frame(0, &rpdo(cw, -9549), &mut out);
    }
    assert!((d.target_velocity_rad_s() + 100.0).abs() < 0.01);
    out.clear();
    d.inject_fault(codes::CONTINUOUS_OVER_CURRENT, 0, &mut out);
    assert_eq!(out, vec![f(0x084, &[0x10, 0x23, 0x03, 0, 0, 0, 0, 0])]);
    assert_eq!(d.target_velocity_rad_s(), 0.0);
    assert_eq!(decode_statusword_of(&d), DriveState::FaultReactionActive);
    d.poll(1, &mut out);
    assert_eq!((d.drive_state(), d.statusword() & statusword::FAULT), (DriveState::Fault, statusword::FAULT));
    assert!(d.is_sync(&encode_sync(None)) && d.is_sync(&encode_sync(Some(3))));
    assert!(!d.is_sync(&f(0x080, &[1, 2])) && !d.is_sync(&f(0x081, &[])));
}

fn decode_statusword_of(d: &EmulatedDrive) -> DriveState {
    crate::cia402::decode_statusword(d.statusword()).unwrap()
}

#[test]
fn a_drive_without_csv_refuses_mode_9() {
    let mut d = EmulatedDrive::new(4, SCALE).unwrap().with_supported_modes(0x4);
    d.start(0, &mut Vec::new());
    assert_eq!(sdo_read(&mut d, 0x6502, 0), vec![4, 0, 0, 0]);
    assert_eq!(sdo_write(&mut d, 0x6060, 0, &[9]), Err(AbortCode::VALUE_RANGE));
    assert_eq!(sdo_write(&mut d, 0x6060, 0, &[3]), Ok(()));
    assert_eq!(sdo_read(&mut d, 0x6061, 0), vec![3]);
    let mut out = Vec::new();
    d.power_cycle(0, &mut out);
    assert_eq!((ids(&out), d.od().get(0x6061, 0), d.od().get(0x6502, 0)), (vec![0x704], 0, 4));
}
