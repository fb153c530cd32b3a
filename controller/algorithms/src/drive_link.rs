//! The pump driver behind the controller: this project's `PumpCommand`, or a CANopen CiA 402
//! drive with the controller as its master ([`ehps_canopen::master::Cia402Master`]).
//!
//! With a CiA 402 drive the controller is the SYNC producer at the control rate: after each SYNC
//! the sensor nodes (and the drive's TPDO) answer, the controller steps on the complete sample and
//! sends the RPDO (controlword and target velocity). The supervisor's state drives the drive: a
//! trip brings the target to zero and disables operation (or quick-stops, as configured); the
//! reset after it sends the fault-reset edge; the next arm request walks the state machine to
//! operation enabled again (reconfiguring a drive that rebooted). The drive's own trouble (its
//! heartbeat lost, an EMCY, a fault in its statusword, a boot-up mid-run) trips the supervisor,
//! latched, with its own cause.

use ehps_canopen::cob;
use ehps_canopen::master::MasterPhase;
use ehps_canopen::master::{Cia402Master, MasterEvent, TripCause as DriveTrip};
use ehps_protocol::{CanFrame, NodeState, TripCause};

use crate::safety::{Mode, Supervisor};

/// The pump driver.
#[derive(Debug)]
pub(crate) enum DriveLink {
    /// `PumpCommand`, sent by the node itself.
    Native,
    /// A CiA 402 drive.
    Cia402(Box<Cia402Link>),
}

/// The master and what the link remembers between calls.
#[derive(Debug)]
pub(crate) struct Cia402Link {
    master: Cia402Master,
    /// What the drive sends: EMCY, TPDO1..4, SDO response, heartbeat (standard identifiers).
    drive_ids: [u32; 7],
    period_us: u64,
    next_sync_us: Option<u64>,
    last_mode: Option<Mode>,
    /// The drive reached operation enabled at least once.
    ever_enabled: bool,
    /// Why the start-up failed: the run cannot go on (a configuration the drive refuses, a
    /// drive that never boots).
    failure: Option<String>,
    /// The last trip or failure of the drive in words (the EMCY code, the object and the SDO
    /// abort code), for the log: `Status` carries only the cause.
    last_trouble: Option<String>,
    /// Until when the runner waits, after the run, for the drive to leave operation.
    wind_down_until_us: u64,
}

impl Cia402Link {
    /// Out of operation: a running drive in stages (see [`Cia402Master::stop`]), any other all at
    /// once ([`Cia402Master::stop_now`]).
    fn leave_operation(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.master.is_running() {
            self.master.stop(now_us, out);
        } else {
            self.master.stop_now(now_us, out);
        }
    }
}

impl DriveLink {
    pub(crate) fn cia402(master: Cia402Master, period_us: u64) -> Self {
        let n = master.config().node_id;
        let tpdo = |k| cob::tpdo(k, n).unwrap_or(0);
        let drive_ids = [cob::emcy(n), tpdo(1), tpdo(2), tpdo(3), tpdo(4), cob::sdo_tx(n), cob::heartbeat(n)];
        DriveLink::Cia402(Box::new(Cia402Link {
            master,
            drive_ids,
            period_us,
            next_sync_us: None,
            last_mode: None,
            ever_enabled: false,
            failure: None,
            last_trouble: None,
            wind_down_until_us: 0,
        }))
    }

    pub(crate) fn is_canopen(&self) -> bool {
        matches!(self, DriveLink::Cia402(_))
    }

    /// A frame of the drive (SDO answers, TPDOs, heartbeat, EMCY, boot-up): taken, true.
    pub(crate) fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>) -> bool {
        match self {
            DriveLink::Native => false,
            DriveLink::Cia402(link) => {
                if frame.is_extended() || !link.drive_ids.contains(&frame.id()) {
                    return false;
                }
                link.master.on_frame(now_us, frame, out);
                true
            }
        }
    }

    /// The target the pump is to turn at (zero when not enabled): the RPDO.
    pub(crate) fn command(&mut self, speed_rad_s: f64, enable: bool, out: &mut Vec<CanFrame>) {
        if let DriveLink::Cia402(link) = self {
            // refused only when the drive is not running (or the speed is not finite, which
            // the supervisor never lets through): then nothing is to move
            if link.master.is_running() {
                let _ = link.master.set_target(if enable { speed_rad_s } else { 0.0 }, out);
            }
        }
    }

    /// SYNC when due, the master's timers (start-up steps, SDO timeouts, heartbeats).
    pub(crate) fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let DriveLink::Cia402(link) = self else { return };
        let next = match link.next_sync_us {
            Some(next) => next,
            None => {
                if let Err(e) = link.master.start(now_us, out) {
                    link.failure.get_or_insert(e.to_string());
                }
                now_us
            }
        };
        if now_us >= next {
            link.master.on_sync_due(now_us, out);
            // drift-free: the next SYNC a period after this one was due; a late timer skips
            // the SYNCs it missed rather than sending a burst
            let mut due = next + link.period_us;
            while due <= now_us {
                due += link.period_us;
            }
            link.next_sync_us = Some(due);
        }
        link.master.poll(now_us, out);
    }

    pub(crate) fn next_deadline_us(&self) -> Option<u64> {
        match self {
            DriveLink::Native => None,
            // the master's own timers (heartbeat, SDO and transition timeouts) are polled with
            // each SYNC, every period
            DriveLink::Cia402(link) => Some(link.next_sync_us.unwrap_or(0)),
        }
    }

    /// The master's events into the supervisor, and the supervisor's state into the drive.
    pub(crate) fn follow(&mut self, supervisor: &mut Supervisor, now_us: u64, out: &mut Vec<CanFrame>) {
        let DriveLink::Cia402(link) = self else { return };
        while let Some(event) = link.master.poll_event() {
            match event {
                MasterEvent::Enabled => {
                    link.ever_enabled = true;
                    supervisor.on_plant_state(NodeState::Running);
                }
                MasterEvent::Tripped(cause) => {
                    link.last_trouble = Some(cause.to_string());
                    supervisor.trip(trip_cause(cause));
                }
                MasterEvent::Failed(error) => {
                    link.last_trouble = Some(error.to_string());
                    supervisor.trip(TripCause::DriveFault);
                    if !link.ever_enabled {
                        // the start-up itself failed: nothing this run can do about it
                        link.failure.get_or_insert(error.to_string());
                    }
                }
                _ => {}
            }
        }
        let mode = supervisor.mode();
        let last = link.last_mode.replace(mode);
        match (last, mode) {
            (Some(Mode::Tripped(_)), Mode::Tripped(_)) => {}
            // a trip of any cause: target zero and out of operation, as at the end of a run; a
            // running drive is taken out in stages (target 0, disable operation or quick stop
            // with the next SYNC, the NMT command once its statusword confirms: an NMT change
            // while still in operation enabled is, to a CiA 402 drive, a lost connection), one
            // that tripped the master gets it all at once
            (_, Mode::Tripped(_)) => {
                supervisor.on_plant_state(NodeState::SafeStop);
                link.leave_operation(now_us, out);
            }
            // the reset after a trip: the fault-reset edge (a rebooted drive is reconfigured
            // by the next enable instead)
            (Some(Mode::Tripped(_)), Mode::Disabled) => {
                let _ = link.master.fault_reset(now_us, out);
            }
            _ => {}
        }
        let idle = matches!(link.master.phase(), MasterPhase::Idle | MasterPhase::Stopped | MasterPhase::Failed);
        // (not before the first start: that start is under way, or failed for good)
        let started = link.next_sync_us.is_some() && link.failure.is_none();
        if mode == Mode::Disabled && supervisor.arm_requested() && idle && started {
            // an arm request after a reset: the state machine walked again (the start-up
            // again for a drive that rebooted); nothing moves before it reports enabled
            supervisor.on_plant_state(NodeState::Init);
            // refused only in a phase other than those checked above, so it cannot be here
            let _ = link.master.enable(now_us, out);
        }
    }

    /// The end of a run: target zero, disable or quick stop, then NMT stop or pre-operational
    /// once the drive confirms, the runner winding down meanwhile (see
    /// [`DriveLink::winding_down`]); a drive not running gets it all at once.
    pub(crate) fn stop(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if let DriveLink::Cia402(link) = self {
            link.leave_operation(now_us, out);
            let transition_us = (link.master.config().transition_timeout_s * 1e6).round() as u64;
            // the master's own deadline, and two periods for its last SYNC and command
            link.wind_down_until_us = now_us + transition_us + 2 * link.period_us;
        }
    }

    /// While the drive is being taken out of operation after the run: until when to wait.
    pub(crate) fn winding_down(&self) -> Option<u64> {
        match self {
            DriveLink::Cia402(link) if link.master.phase() == MasterPhase::Stopping => Some(link.wind_down_until_us),
            _ => None,
        }
    }

    /// After the run (or a trip): SYNC and the master's timers only.
    pub(crate) fn on_timer_after_run(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.winding_down().is_some() {
            self.on_timer(now_us, out);
        }
    }

    /// The drive's last trip or failure in words (EMCY code, object and abort code), if any.
    pub(crate) fn last_trouble(&self) -> Option<&str> {
        match self {
            DriveLink::Native => None,
            DriveLink::Cia402(link) => link.last_trouble.as_deref(),
        }
    }

    /// Why the drive's start-up failed, if it did.
    pub(crate) fn failure(&self) -> Option<&str> {
        match self {
            DriveLink::Native => None,
            DriveLink::Cia402(link) => link.failure.as_deref(),
        }
    }

    /// The master, for telemetry and tests.
    pub(crate) fn master(&self) -> Option<&Cia402Master> {
        match self {
            DriveLink::Native => None,
            DriveLink::Cia402(link) => Some(&link.master),
        }
    }
}

fn trip_cause(cause: DriveTrip) -> TripCause {
    match cause {
        DriveTrip::HeartbeatLost { .. } | DriveTrip::NmtState { .. } => TripCause::DriveHeartbeatLost,
        DriveTrip::Emcy { .. } => TripCause::DriveEmergency,
        DriveTrip::Fault { .. } | DriveTrip::LeftOperationEnabled { .. } => TripCause::DriveFault,
        DriveTrip::BootUp => TripCause::DriveRebooted,
    }
}
