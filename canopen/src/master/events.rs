//! What the master reports: its phase, its events, the causes of a trip.

use std::fmt;

use crate::cia402::DriveState;
use crate::nmt::NmtState;
use crate::CanopenError;

/// Why the master tripped. A trip is latched until [`super::Cia402Master::fault_reset`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TripCause {
    /// No heartbeat from the drive within `drive_heartbeat_timeout_s`.
    HeartbeatLost {
        /// The consumer timeout, µs.
        timeout_us: u64,
    },
    /// The drive sent an emergency.
    Emcy {
        /// Its error code.
        code: u16,
    },
    /// The statusword shows the fault bit (bit 3).
    Fault {
        /// The statusword.
        statusword: u16,
    },
    /// The drive left operation enabled by itself.
    LeftOperationEnabled {
        /// The state it shows (`None`: a statusword CiA 402 does not define).
        state: Option<DriveState>,
    },
    /// The drive sent a boot-up frame: it reset and lost its configuration.
    BootUp,
    /// The drive's heartbeat reports a state other than operational.
    NmtState {
        /// The state reported.
        state: NmtState,
    },
}

impl fmt::Display for TripCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::HeartbeatLost { timeout_us } => {
                write!(f, "drive heartbeat lost (none within {} s)", *timeout_us as f64 / 1e6)
            }
            Self::Emcy { code } => write!(f, "EMCY 0x{code:04X} {}", crate::emcy::describe(*code)),
            Self::Fault { statusword } => write!(f, "statusword 0x{statusword:04X} shows a fault"),
            Self::LeftOperationEnabled { state: Some(s) } => write!(f, "the drive left operation enabled for {s}"),
            Self::LeftOperationEnabled { state: None } => write!(f, "the drive left operation enabled"),
            Self::BootUp => write!(f, "the drive sent a boot-up frame (it reset and lost its configuration)"),
            Self::NmtState { state } => write!(f, "the drive's heartbeat reports NMT {state:?}, not operational"),
        }
    }
}

/// The master's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MasterPhase {
    /// Nothing started yet, or waiting for `enable` after a fault reset.
    Idle,
    /// Running the start-up steps (NMT, SDO).
    Configuring,
    /// Walking the CiA 402 state machine toward operation enabled.
    Enabling,
    /// Operation enabled: targets go out.
    Running,
    /// Taking the drive out of operation.
    Stopping,
    /// Stopped by `stop`.
    Stopped,
    /// Latched on a trip.
    Tripped,
    /// A start-up step or transition failed.
    Failed,
}

impl MasterPhase {
    /// Lower-case name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Configuring => "configuring",
            Self::Enabling => "enabling",
            Self::Running => "running",
            Self::Stopping => "stopping",
            Self::Stopped => "stopped",
            Self::Tripped => "tripped",
            Self::Failed => "failed",
        }
    }
}

/// What happened, in order ([`super::Cia402Master::poll_event`]).
#[derive(Debug, Clone, PartialEq)]
pub enum MasterEvent {
    /// A start-up step began (its name names the object, or the NMT command).
    StartupStep {
        /// The step.
        name: String,
    },
    /// The start-up or the enabling failed; the master is [`MasterPhase::Failed`].
    Failed(CanopenError),
    /// A CiA 402 transition timed out and is being tried again.
    TransitionRetry {
        /// The state it waits in.
        state: Option<DriveState>,
        /// The controlword sent again.
        controlword: u16,
        /// Which retry, from 1.
        attempt: u32,
    },
    /// Operation enabled: targets are accepted.
    Enabled,
    /// The statusword (from the TPDO) shows another state.
    StateChanged {
        /// The statusword.
        statusword: u16,
        /// Its state.
        state: Option<DriveState>,
    },
    /// The drive's heartbeat reports another NMT state.
    DriveNmtState {
        /// The state.
        state: NmtState,
    },
    /// The drive sent a boot-up frame.
    BootUp,
    /// The drive sent an emergency.
    Emcy {
        /// Error code (0x0000: error reset).
        code: u16,
        /// Error register.
        register: u8,
        /// Manufacturer-specific bytes.
        vendor: [u8; 5],
    },
    /// Latched trip.
    Tripped(TripCause),
    /// The fault-reset edge went out (`fault_reset`).
    FaultResetSent,
    /// `stop` completed: `clean` when the drive left operation enabled before the NMT command.
    Stopped {
        /// Whether the drive confirmed the stop.
        clean: bool,
    },
}
