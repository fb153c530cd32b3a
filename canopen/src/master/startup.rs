//! The start-up sequence as a list of steps, each one NMT or SDO action with its check.

use crate::cia402::{mode_name, OperationMode};
use crate::config::{ms, DriveConfig};
use crate::nmt::NmtCommand;
use crate::pdo::{self, remap_sequence, PdoKind};
use crate::sdo::SdoWrite;
use crate::CanopenError;

/// What an uploaded value must satisfy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Check {
    /// 0x1000: low word 0x0192.
    DeviceType,
    /// 0x6502: the mode's bit.
    SupportedModes(OperationMode),
    /// 0x6061: the mode written.
    ModeDisplay(OperationMode),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Action {
    Nmt(NmtCommand),
    WaitBootUp,
    Read {
        index: u16,
        sub: u8,
        check: Check,
    },
    Write(SdoWrite),
    /// Start watching the drive's heartbeat (0x1017 has just been written).
    ArmHeartbeat,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Step {
    pub name: String,
    pub action: Action,
}

fn write(what: &str, w: SdoWrite, shown: String) -> Step {
    Step { name: format!("write 0x{:04X}:{:02X} {what} = {shown}", w.index, w.sub), action: Action::Write(w) }
}

fn read(index: u16, sub: u8, what: &str, check: Check) -> Step {
    Step { name: format!("read 0x{index:04X}:{sub:02X} {what}"), action: Action::Read { index, sub, check } }
}

/// RPDO transmission type. CiA 301 §7.4.7.2: an RPDO of type 0..=240 takes effect at the next
/// SYNC, 254/255 at reception. Cyclic synchronous velocity wants the target applied on the SYNC
/// that also samples the TPDO (type 1); profile velocity is a set-point the drive ramps to,
/// applied as it arrives (type 255).
pub(crate) fn rpdo_transmission_type(mode: OperationMode) -> u8 {
    match mode {
        OperationMode::CyclicSyncVelocity => 1,
        OperationMode::ProfileVelocity => 255,
    }
}

/// TPDO transmission type 1: statusword and velocity actual value after every SYNC.
pub(crate) const TPDO_TRANSMISSION_TYPE: u8 = 1;

/// The steps, in order (the crate docs list them).
pub(crate) fn steps(cfg: &DriveConfig) -> Result<Vec<Step>, CanopenError> {
    let node = cfg.node_id;
    let mut s = Vec::new();
    if cfg.reset_communication_at_start {
        s.push(Step {
            name: format!("NMT reset communication of node {node}"),
            action: Action::Nmt(NmtCommand::ResetCommunication),
        });
        s.push(Step {
            name: format!("wait for the boot-up of node {node} (0x{:03X} = 00)", 0x700 + u32::from(node)),
            action: Action::WaitBootUp,
        });
    }
    s.push(read(0x1000, 0, "device type", Check::DeviceType));
    s.push(read(0x6502, 0, "supported drive modes", Check::SupportedModes(cfg.mode)));
    let producer_ms = ms(cfg.heartbeat_producer_s) as u16;
    s.push(write("producer heartbeat time", SdoWrite::u16(0x1017, 0, producer_ms), format!("{producer_ms} ms")));
    s.push(Step { name: format!("watch the heartbeat of node {node}"), action: Action::ArmHeartbeat });
    let timeout_ms = ms(cfg.heartbeat_timeout_s) as u32;
    let consumer = (u32::from(cfg.master_node_id) << 16) | timeout_ms;
    s.push(write(
        "consumer heartbeat time",
        SdoWrite::u32(0x1016, 1, consumer),
        format!("0x{consumer:08X} (node {}, {timeout_ms} ms)", cfg.master_node_id),
    ));
    let lost = cfg.on_connection_lost.code();
    s.push(write("abort connection option code", SdoWrite::i16(0x6007, 0, lost), format!("{lost}")));
    s.push(write("profile acceleration", SdoWrite::u32(0x6083, 0, cfg.acceleration), cfg.acceleration.to_string()));
    s.push(write("profile deceleration", SdoWrite::u32(0x6084, 0, cfg.deceleration), cfg.deceleration.to_string()));
    s.push(write(
        "quick stop option code",
        SdoWrite::i16(0x605A, 0, cfg.quick_stop_option),
        cfg.quick_stop_option.to_string(),
    ));
    for (i, extra) in cfg.sdo.iter().enumerate() {
        s.push(write(&format!("(sdo[{i}])"), extra.to_write()?, extra.value.to_string()));
    }
    for (kind, entries, tt) in [
        (PdoKind::Rpdo(cfg.rpdo), [pdo::CONTROLWORD, pdo::TARGET_VELOCITY], rpdo_transmission_type(cfg.mode)),
        (PdoKind::Tpdo(cfg.tpdo), [pdo::STATUSWORD, pdo::VELOCITY_ACTUAL], TPDO_TRANSMISSION_TYPE),
    ] {
        let label = match kind {
            PdoKind::Rpdo(n) => format!("RPDO{n} remap:"),
            PdoKind::Tpdo(n) => format!("TPDO{n} remap:"),
        };
        for w in remap_sequence(kind, node, &entries, tt)? {
            let name = format!(
                "{label} write 0x{:04X}:{:02X} = 0x{:0width$X}",
                w.index,
                w.sub,
                w.value(),
                width = w.data.len() * 2
            );
            s.push(Step { name, action: Action::Write(w) });
        }
    }
    let mode = cfg.mode.code();
    s.push(write("modes of operation", SdoWrite::i8(0x6060, 0, mode), format!("{mode} ({})", mode_name(mode))));
    s.push(read(0x6061, 0, "modes of operation display", Check::ModeDisplay(cfg.mode)));
    s.push(write("target velocity", SdoWrite::i32(0x60FF, 0, 0), "0".into()));
    s.push(Step { name: format!("NMT start node {node}"), action: Action::Nmt(NmtCommand::Start) });
    Ok(s)
}

fn exact<const N: usize>(index: u16, sub: u8, data: &[u8]) -> Result<[u8; N], CanopenError> {
    data.try_into().map_err(|_| CanopenError::UnexpectedSize { index, sub, expected: N, got: data.len() })
}

/// Checks an uploaded value.
pub(crate) fn check(check: Check, data: &[u8]) -> Result<(), CanopenError> {
    match check {
        Check::DeviceType => {
            let found = u32::from_le_bytes(exact(0x1000, 0, data)?);
            if found & 0xFFFF == 0x0192 {
                Ok(())
            } else {
                Err(CanopenError::NotADrive { found })
            }
        }
        Check::SupportedModes(mode) => {
            let supported = u32::from_le_bytes(exact(0x6502, 0, data)?);
            if supported & mode.supported_bit() != 0 {
                Ok(())
            } else {
                Err(CanopenError::ModeNotSupported { mode: mode.code(), supported })
            }
        }
        Check::ModeDisplay(mode) => {
            let displayed = i8::from_le_bytes(exact(0x6061, 0, data)?);
            if displayed == mode.code() {
                Ok(())
            } else {
                Err(CanopenError::ModeNotApplied { requested: mode.code(), displayed })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExtraSdo;

    #[test]
    fn the_default_sequence() {
        let names: Vec<String> = steps(&DriveConfig::default()).unwrap().into_iter().map(|s| s.name).collect();
        let expected = [
            "NMT reset communication of node 4",
            "wait for the boot-up of node 4 (0x704 = 00)",
            "read 0x1000:00 device type",
            "read 0x6502:00 supported drive modes",
            "write 0x1017:00 producer heartbeat time = 100 ms",
            "watch the heartbeat of node 4",
            "write 0x1016:01 consumer heartbeat time = 0x0064012C (node 100, 300 ms)",
            "write 0x6007:00 abort connection option code = 1",
            "write 0x6083:00 profile acceleration = 10000000",
            "write 0x6084:00 profile deceleration = 10000000",
            "write 0x605A:00 quick stop option code = 2",
            "RPDO1 remap: write 0x1400:01 = 0x80000204",
            "RPDO1 remap: write 0x1600:00 = 0x00",
            "RPDO1 remap: write 0x1600:01 = 0x60400010",
            "RPDO1 remap: write 0x1600:02 = 0x60FF0020",
            "RPDO1 remap: write 0x1600:00 = 0x02",
            "RPDO1 remap: write 0x1400:02 = 0xFF",
            "RPDO1 remap: write 0x1400:01 = 0x00000204",
            "TPDO1 remap: write 0x1800:01 = 0xC0000184",
            "TPDO1 remap: write 0x1A00:00 = 0x00",
            "TPDO1 remap: write 0x1A00:01 = 0x60410010",
            "TPDO1 remap: write 0x1A00:02 = 0x606C0020",
            "TPDO1 remap: write 0x1A00:00 = 0x02",
            "TPDO1 remap: write 0x1800:02 = 0x01",
            "TPDO1 remap: write 0x1800:01 = 0x40000184",
            "write 0x6060:00 modes of operation = 3 (profile velocity)",
            "read 0x6061:00 modes of operation display",
            "write 0x60FF:00 target velocity = 0",
            "NMT start node 4",
        ];
        assert_eq!(names, expected);
    }

    #[test]
    fn csv_uses_synchronous_rpdos_and_extra_sdos_go_before_the_remap() {
        let cfg = DriveConfig {
            mode: OperationMode::CyclicSyncVelocity,
            reset_communication_at_start: false,
            sdo: vec![ExtraSdo { index: 0x2010, sub: 2, value: -5, size: 2 }],
            ..DriveConfig::default()
        };
        let s = steps(&cfg).unwrap();
        assert_eq!(s[0].name, "read 0x1000:00 device type");
        let extra = s.iter().position(|s| s.name == "write 0x2010:02 (sdo[0]) = -5").unwrap();
        let remap = s.iter().position(|s| s.name.contains("RPDO1 remap")).unwrap();
        assert!(extra < remap);
        assert_eq!(s[extra].action, Action::Write(SdoWrite { index: 0x2010, sub: 2, data: vec![0xFB, 0xFF] }));
        assert!(s.iter().any(|s| s.name == "RPDO1 remap: write 0x1400:02 = 0x01"));
        assert!(s.iter().any(|s| s.name == "write 0x6060:00 modes of operation = 9 (cyclic synchronous velocity)"));
    }

    #[test]
    fn checks_name_the_object() {
        assert_eq!(check(Check::DeviceType, &[0x92, 0x01, 0x02, 0x00]), Ok(()));
        assert_eq!(
            check(Check::DeviceType, &[0x91, 0x01, 0x02, 0x00]),
            Err(CanopenError::NotADrive { found: 0x0002_0191 })
        );
        assert_eq!(
            check(Check::DeviceType, &[0x92, 0x01]).unwrap_err().to_string(),
            "0x1000:00 returned 2 bytes, expected 4"
        );
        let csv = OperationMode::CyclicSyncVelocity;
        assert_eq!(check(Check::SupportedModes(csv), &0x104u32.to_le_bytes()), Ok(()));
        assert_eq!(
            check(Check::SupportedModes(csv), &0x004u32.to_le_bytes()),
            Err(CanopenError::ModeNotSupported { mode: 9, supported: 4 })
        );
        assert_eq!(
            check(Check::ModeDisplay(csv), &[3]).unwrap_err().to_string(),
            "0x6061:00 modes of operation display shows 3 (profile velocity) after 0x6060:00 = 9 (cyclic synchronous velocity)"
        );
    }
}
