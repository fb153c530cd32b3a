//! CiA 402 (IEC 61800-7-201) drive profile: the power drive system state machine (§6.3), its
//! statusword and controlword, modes of operation, and the drive-side state machine.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Controlword commands (CiA 402 table 34: bits 7, 3, 2, 1, 0).
pub mod controlword {
    /// Shutdown: transitions 2, 6, 8 → ready to switch on.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on: transition 3 → switched on.
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation: transitions 4, 16 → operation enabled (from ready to switch on: 3 + 4).
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage: transitions 7, 9, 10, 12 → switch on disabled.
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop: transitions 7, 10, 11.
    pub const QUICK_STOP: u16 = 0x0002;
    /// Disable operation: transition 5 → switched on.
    pub const DISABLE_OPERATION: u16 = 0x0007;
    /// Fault reset: transition 15 on the rising edge of this bit.
    pub const FAULT_RESET: u16 = 0x0080;
    /// Halt (bit 8): stop the motion, stay in operation enabled.
    pub const HALT: u16 = 0x0100;
}

/// Statusword bits (CiA 402 table 30).
pub mod statusword {
    /// Ready to switch on.
    pub const READY_TO_SWITCH_ON: u16 = 0x0001;
    /// Switched on.
    pub const SWITCHED_ON: u16 = 0x0002;
    /// Operation enabled.
    pub const OPERATION_ENABLED: u16 = 0x0004;
    /// Fault.
    pub const FAULT: u16 = 0x0008;
    /// Voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 0x0010;
    /// Quick stop (low active: 0 while a quick stop is active).
    pub const QUICK_STOP: u16 = 0x0020;
    /// Switch on disabled.
    pub const SWITCH_ON_DISABLED: u16 = 0x0040;
    /// Warning.
    pub const WARNING: u16 = 0x0080;
    /// Remote: the controlword is processed.
    pub const REMOTE: u16 = 0x0200;
    /// Target reached.
    pub const TARGET_REACHED: u16 = 0x0400;
}

/// The states of the power drive system (CiA 402 figure 16).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DriveState {
    /// Initialising, brake applied, no power.
    NotReadyToSwitchOn,
    /// Initialised; high voltage may be applied.
    SwitchOnDisabled,
    /// Ready for switch on.
    ReadyToSwitchOn,
    /// Power amplifier ready, drive function disabled.
    SwitchedOn,
    /// Drive function enabled: the motor follows the target.
    OperationEnabled,
    /// Quick stop function being (or having been) executed.
    QuickStopActive,
    /// A fault occurred; the fault reaction is running.
    FaultReactionActive,
    /// Fault: drive function disabled until a fault reset.
    Fault,
}

impl fmt::Display for DriveState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::NotReadyToSwitchOn => "not ready to switch on",
            Self::SwitchOnDisabled => "switch on disabled",
            Self::ReadyToSwitchOn => "ready to switch on",
            Self::SwitchedOn => "switched on",
            Self::OperationEnabled => "operation enabled",
            Self::QuickStopActive => "quick stop active",
            Self::FaultReactionActive => "fault reaction active",
            Self::Fault => "fault",
        })
    }
}

/// The state a statusword shows (CiA 402 table 30: mask 0x4F for the states without the quick
/// stop bit, 0x6F for the others); `None` for a combination the table does not define.
pub fn decode_statusword(sw: u16) -> Option<DriveState> {
    Some(match (sw & 0x4F, sw & 0x6F) {
        (0x00, _) => DriveState::NotReadyToSwitchOn,
        (0x40, _) => DriveState::SwitchOnDisabled,
        (_, 0x21) => DriveState::ReadyToSwitchOn,
        (_, 0x23) => DriveState::SwitchedOn,
        (_, 0x27) => DriveState::OperationEnabled,
        (_, 0x07) => DriveState::QuickStopActive,
        (0x0F, _) => DriveState::FaultReactionActive,
        (0x08, _) => DriveState::Fault,
        _ => return None,
    })
}

/// The controlword that moves a drive one transition toward operation enabled, `None` where the
/// drive moves by itself (not ready to switch on, fault reaction active) or is there. A quick
/// stop active drive is taken back through switch on disabled (transition 12), which every quick
/// stop option code allows; a faulted one needs the rising edge of bit 7, which the caller makes
/// by sending a controlword without bit 7 first.
pub fn next_toward_enabled(state: DriveState) -> Option<u16> {
    match state {
        DriveState::SwitchOnDisabled => Some(controlword::SHUTDOWN),
        DriveState::ReadyToSwitchOn => Some(controlword::SWITCH_ON),
        DriveState::SwitchedOn => Some(controlword::ENABLE_OPERATION),
        DriveState::QuickStopActive => Some(controlword::DISABLE_VOLTAGE),
        DriveState::Fault => Some(controlword::FAULT_RESET),
        DriveState::NotReadyToSwitchOn | DriveState::FaultReactionActive | DriveState::OperationEnabled => None,
    }
}

/// Modes of operation (0x6060) this crate drives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperationMode {
    /// Profile velocity (3): the drive ramps to 0x60FF with 0x6083/0x6084.
    #[default]
    ProfileVelocity,
    /// Cyclic synchronous velocity (9): the master sends 0x60FF every SYNC.
    CyclicSyncVelocity,
}

impl OperationMode {
    /// The 0x6060 value.
    pub fn code(self) -> i8 {
        match self {
            Self::ProfileVelocity => 3,
            Self::CyclicSyncVelocity => 9,
        }
    }

    /// This mode's bit in 0x6502 supported drive modes.
    pub fn supported_bit(self) -> u32 {
        supported_drive_modes_bit(self.code()).unwrap_or(0)
    }
}

/// The 0x6502 bit of a standard mode 1..=10 (CiA 402 §6.2.6: bit mode − 1).
pub fn supported_drive_modes_bit(mode: i8) -> Option<u32> {
    (1..=10).contains(&mode).then(|| 1u32 << (mode - 1))
}

/// The CiA 402 name of a 0x6060/0x6061 value.
pub fn mode_name(mode: i8) -> &'static str {
    match mode {
        0 => "no mode",
        1 => "profile position",
        2 => "velocity",
        3 => "profile velocity",
        4 => "profile torque",
        6 => "homing",
        7 => "interpolated position",
        8 => "cyclic synchronous position",
        9 => "cyclic synchronous velocity",
        10 => "cyclic synchronous torque",
        i8::MIN..=-1 => "manufacturer-specific",
        _ => "reserved",
    }
}

/// The drive side of CiA 402 figure 16: controlwords in, transitions 0–16 out, the statusword.
#[derive(Debug, Clone)]
pub struct Cia402StateMachine {
    state: DriveState,
    last_controlword: u16,
}

impl Default for Cia402StateMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl Cia402StateMachine {
    /// A drive just powered: not ready to switch on (transition 0).
    pub fn new() -> Self {
        Self { state: DriveState::NotReadyToSwitchOn, last_controlword: 0 }
    }

    /// The state.
    pub fn state(&self) -> DriveState {
        self.state
    }

    /// Self-test and initialisation done: transition 1 to switch on disabled.
    pub fn initialise(&mut self) -> Option<u8> {
        (self.state == DriveState::NotReadyToSwitchOn).then(|| {
            self.state = DriveState::SwitchOnDisabled;
            1
        })
    }

    /// Applies a controlword; returns the transition taken (a number of figure 16), if any.
    /// Bit 7 acts on its rising edge and only in fault (transition 15); outside fault the other
    /// bits are read as if it were clear.
    pub fn apply_controlword(&mut self, cw: u16) -> Option<u8> {
        let rising = cw & controlword::FAULT_RESET != 0 && self.last_controlword & controlword::FAULT_RESET == 0;
        self.last_controlword = cw;
        use DriveState::*;
        let (next, transition) = match self.state {
            Fault if rising => (SwitchOnDisabled, 15),
            Fault | FaultReactionActive | NotReadyToSwitchOn => return None,
            _ => {
                let disable_voltage = cw & 0x02 == 0;
                let quick_stop = cw & 0x06 == 0x02;
                let shutdown = cw & 0x07 == 0x06;
                let switch_on = cw & 0x0F == 0x07;
                let enable = cw & 0x0F == 0x0F;
                match self.state {
                    SwitchOnDisabled if shutdown => (ReadyToSwitchOn, 2),
                    ReadyToSwitchOn if switch_on => (SwitchedOn, 3),
                    // "Switch on + enable operation" from ready to switch on: 3 and 4 in one.
                    ReadyToSwitchOn if enable => (OperationEnabled, 4),
                    ReadyToSwitchOn if disable_voltage || quick_stop => (SwitchOnDisabled, 7),
                    SwitchedOn if enable => (OperationEnabled, 4),
                    SwitchedOn if shutdown => (ReadyToSwitchOn, 6),
                    SwitchedOn if disable_voltage || quick_stop => (SwitchOnDisabled, 10),
                    OperationEnabled if switch_on => (SwitchedOn, 5),
                    OperationEnabled if shutdown => (ReadyToSwitchOn, 8),
                    OperationEnabled if disable_voltage => (SwitchOnDisabled, 9),
                    OperationEnabled if quick_stop => (QuickStopActive, 11),
                    QuickStopActive if disable_voltage => (SwitchOnDisabled, 12),
                    QuickStopActive if enable => (OperationEnabled, 16),
                    _ => return None,
                }
            }
        };
        self.state = next;
        Some(transition)
    }

    /// A fault occurred: transition 13 to fault reaction active (from any state but the fault
    /// states themselves).
    pub fn fault(&mut self) -> Option<u8> {
        if matches!(self.state, DriveState::Fault | DriveState::FaultReactionActive) {
            return None;
        }
        self.state = DriveState::FaultReactionActive;
        Some(13)
    }

    /// The motion has stopped: the fault reaction completes (transition 14), and a quick stop
    /// completes to switch on disabled (transition 12) for quick stop option codes 0..=4; for
    /// 5..=8 the drive stays in quick stop active (CiA 402 §6.3.5, 0x605A).
    pub fn motion_stopped(&mut self, quick_stop_option: i16) -> Option<u8> {
        match self.state {
            DriveState::FaultReactionActive => {
                self.state = DriveState::Fault;
                Some(14)
            }
            DriveState::QuickStopActive if (0..=4).contains(&quick_stop_option) => {
                self.state = DriveState::SwitchOnDisabled;
                Some(12)
            }
            _ => None,
        }
    }

    /// Whether the drive function is enabled (the motor follows 0x60FF, or ramps down).
    pub fn is_enabled(&self) -> bool {
        matches!(self.state, DriveState::OperationEnabled)
    }

    /// The statusword of the state (CiA 402 table 30) with remote (bit 9) set; the caller adds
    /// target reached and the mode-specific bits.
    pub fn statusword(&self) -> u16 {
        use statusword::*;
        let bits = match self.state {
            DriveState::NotReadyToSwitchOn => 0,
            DriveState::SwitchOnDisabled => SWITCH_ON_DISABLED,
            DriveState::ReadyToSwitchOn => QUICK_STOP | READY_TO_SWITCH_ON,
            DriveState::SwitchedOn => QUICK_STOP | VOLTAGE_ENABLED | SWITCHED_ON | READY_TO_SWITCH_ON,
            DriveState::OperationEnabled => {
                QUICK_STOP | VOLTAGE_ENABLED | OPERATION_ENABLED | SWITCHED_ON | READY_TO_SWITCH_ON
            }
            DriveState::QuickStopActive => VOLTAGE_ENABLED | OPERATION_ENABLED | SWITCHED_ON | READY_TO_SWITCH_ON,
            DriveState::FaultReactionActive => {
                VOLTAGE_ENABLED | FAULT | OPERATION_ENABLED | SWITCHED_ON | READY_TO_SWITCH_ON
            }
            DriveState::Fault => FAULT,
        };
        bits | REMOTE
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use DriveState::*;

    const ALL: [DriveState; 8] = [
        NotReadyToSwitchOn,
        SwitchOnDisabled,
        ReadyToSwitchOn,
        SwitchedOn,
        OperationEnabled,
        QuickStopActive,
        FaultReactionActive,
        Fault,
    ];

    fn at(state: DriveState) -> Cia402StateMachine {
        Cia402StateMachine { state, last_controlword: 0 }
    }

    #[test]
    fn statuswords_of_the_field_notes_decode() {
        assert_eq!(decode_statusword(0x0021), Some(ReadyToSwitchOn));
        assert_eq!(decode_statusword(0x0023), Some(SwitchedOn));
        assert_eq!(decode_statusword(0x0027), Some(OperationEnabled));
        assert_eq!(decode_statusword(0x0008), Some(Fault));
        assert_eq!(decode_statusword(0x0040), Some(SwitchOnDisabled));
        assert_eq!(decode_statusword(0x0637), Some(OperationEnabled), "voltage, remote, target reached");
        assert_eq!(decode_statusword(0x0007), Some(QuickStopActive));
        assert_eq!(decode_statusword(0x001F), Some(FaultReactionActive));
        assert_eq!(decode_statusword(0x0288), Some(Fault), "warning and remote ignored");
        assert_eq!(decode_statusword(0x0000), Some(NotReadyToSwitchOn));
        assert_eq!(decode_statusword(0x0001), None);
        for s in ALL {
            assert_eq!(decode_statusword(at(s).statusword()), Some(s), "{s}");
        }
    }

    #[test]
    fn the_enable_sequence_is_shutdown_switch_on_enable() {
        let mut sm = Cia402StateMachine::new();
        assert_eq!(sm.apply_controlword(controlword::SHUTDOWN), None, "not initialised");
        assert_eq!(sm.initialise(), Some(1));
        let mut transitions = Vec::new();
        while let Some(cw) = next_toward_enabled(sm.state()) {
            transitions.push(sm.apply_controlword(cw).unwrap());
        }
        assert_eq!(transitions, vec![2, 3, 4]);
        assert_eq!(sm.state(), OperationEnabled);
        assert_eq!(sm.statusword(), 0x0237);
        assert_eq!(next_toward_enabled(OperationEnabled), None);
        assert_eq!(next_toward_enabled(FaultReactionActive), None);
    }

    #[test]
    fn every_transition_of_figure_16() {
        let cases: [(DriveState, u16, DriveState, u8); 17] = [
            (SwitchOnDisabled, 0x06, ReadyToSwitchOn, 2),
            (ReadyToSwitchOn, 0x07, SwitchedOn, 3),
            (ReadyToSwitchOn, 0x0F, OperationEnabled, 4),
            (SwitchedOn, 0x0F, OperationEnabled, 4),
            (OperationEnabled, 0x07, SwitchedOn, 5),
            (SwitchedOn, 0x06, ReadyToSwitchOn, 6),
            (ReadyToSwitchOn, 0x00, SwitchOnDisabled, 7),
            (ReadyToSwitchOn, 0x02, SwitchOnDisabled, 7),
            (OperationEnabled, 0x06, ReadyToSwitchOn, 8),
            (OperationEnabled, 0x0D, SwitchOnDisabled, 9),
            (SwitchedOn, 0x00, SwitchOnDisabled, 10),
            (SwitchedOn, 0x0B, SwitchOnDisabled, 10),
            (OperationEnabled, 0x02, QuickStopActive, 11),
            (QuickStopActive, 0x00, SwitchOnDisabled, 12),
            (QuickStopActive, 0x0F, OperationEnabled, 16),
            (Fault, 0x80, SwitchOnDisabled, 15),
            (Fault, 0x86, SwitchOnDisabled, 15),
        ];
        for (from, cw, to, t) in cases {
            let mut sm = at(from);
            assert_eq!(sm.apply_controlword(cw), Some(t), "{from} + 0x{cw:04X}");
            assert_eq!(sm.state(), to, "{from} + 0x{cw:04X}");
        }
        for s in ALL {
            let mut sm = at(s);
            let expected = (!matches!(s, Fault | FaultReactionActive)).then_some(13);
            assert_eq!(sm.fault(), expected, "{s}");
            assert_eq!(sm.motion_stopped(2), (s != Fault).then_some(14), "{s}");
            assert_eq!(sm.state(), Fault);
        }
        let mut qs = at(QuickStopActive);
        assert_eq!(qs.motion_stopped(6), None, "option 6 stays in quick stop active");
        assert_eq!(qs.motion_stopped(2), Some(12));
        assert_eq!(qs.state(), SwitchOnDisabled);
    }

    #[test]
    fn fault_reset_needs_a_rising_edge_of_bit_7() {
        let mut sm = at(Fault);
        sm.last_controlword = 0x80;
        assert_eq!(sm.apply_controlword(0x80), None, "held high: no edge");
        assert_eq!(sm.apply_controlword(0x00), None);
        assert_eq!(sm.apply_controlword(0x80), Some(15));
        let mut on = at(SwitchOnDisabled);
        assert_eq!(on.apply_controlword(0x86), Some(2), "outside fault bit 7 is ignored");
        assert_eq!(at(Fault).apply_controlword(0x0F), None, "fault ignores other commands");
        assert_eq!(at(NotReadyToSwitchOn).apply_controlword(0x06), None);
        assert_eq!(at(SwitchedOn).apply_controlword(0x07), None, "no transition: same command");
    }

    #[test]
    fn modes_and_their_0x6502_bits() {
        assert_eq!(OperationMode::ProfileVelocity.code(), 3);
        assert_eq!(OperationMode::CyclicSyncVelocity.code(), 9);
        assert_eq!(OperationMode::ProfileVelocity.supported_bit(), 0x004);
        assert_eq!(OperationMode::CyclicSyncVelocity.supported_bit(), 0x100);
        assert_eq!(
            OperationMode::ProfileVelocity.supported_bit() | OperationMode::CyclicSyncVelocity.supported_bit(),
            0x104
        );
        assert_eq!(supported_drive_modes_bit(0), None);
        assert_eq!(supported_drive_modes_bit(11), None);
        assert_eq!(mode_name(9), "cyclic synchronous velocity");
        assert_eq!(mode_name(-1), "manufacturer-specific");
    }
}
