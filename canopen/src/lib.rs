//! CANopen (CiA 301) and the CiA 402 drive profile for ehps-hil, sans IO: a master for a
//! velocity drive ([`Cia402Master`]) and an emulated drive for the plant emulator
//! ([`EmulatedDrive`], described by `canopen/ehps-drive.eds`).
//!
//! What it does: COB-IDs of the predefined connection set ([`cob`]), NMT and heartbeat
//! ([`nmt`]), SDO client and server, expedited and segmented ([`sdo`]), EMCY ([`emcy`]), SYNC
//! ([`sync`]), PDO mapping and the remap sequence ([`pdo`]), the CiA 402 state machine from both
//! sides ([`cia402`]), the master's configuration ([`config`], `config/drive-cia402.toml`).
//!
//! What it does not do: open sockets, read clocks or spawn tasks. Time comes in as `now_us: u64`
//! microseconds from the caller's clock; frames go out through `&mut Vec<CanFrame>` and come in
//! through `on_frame`. Nothing here blocks or allocates per frame beyond small vectors. Not
//! implemented: SDO block transfer, LSS, node guarding, TIME, bit-granular PDO mapping, the
//! profile ramps inside the emulated drive.
//!
//! The master's start-up, one step at a time (each an NMT or SDO action with a timeout; a
//! failure is an error naming the step, the object and the abort code): NMT reset communication
//! and the boot-up wait (if `reset_communication_at_start`), read 0x1000 (low word 0x0192) and
//! 0x6502 (the mode's bit), write 0x1017, 0x1016:01, 0x6007, 0x6083, 0x6084, 0x605A and the
//! `sdo` list, remap the RPDO (0x6040 + 0x60FF; transmission type 1 for cyclic synchronous
//! velocity, 255 for profile velocity: CiA 301 applies a synchronous RPDO at the next SYNC) and
//! the TPDO (0x6041 + 0x606C, type 1: every SYNC), write 0x6060 and check 0x6061, write 0x60FF =
//! 0, NMT start; then shutdown → switch on → enable operation by RPDO, judged by the TPDO.
//!
//! ```
//! use ehps_canopen::{Cia402Master, DriveConfig, EmulatedDrive, MasterPhase};
//! let cfg = DriveConfig::default();
//! let mut master = Cia402Master::new(cfg.clone(), 1_000)?;
//! let mut drive = EmulatedDrive::new(cfg.node_id, cfg.velocity_units_per_rad_s)?;
//! let (mut to_drive, mut to_master) = (Vec::new(), Vec::new());
//! drive.start(0, &mut to_master);
//! master.enable(0, &mut to_drive)?;
//! for t in (0..100_000u64).step_by(1_000) {
//!     master.poll(t, &mut to_drive);
//!     if master.is_running() {
//!         master.set_target(10.0, &mut to_drive)?;
//!     }
//!     master.on_sync_due(t, &mut to_drive);
//!     drive.poll(t, &mut to_master);
//!     while !to_drive.is_empty() || !to_master.is_empty() {
//!         for f in std::mem::take(&mut to_drive) { drive.on_frame(t, &f, &mut to_master); }
//!         for f in std::mem::take(&mut to_master) { master.on_frame(t, &f, &mut to_drive); }
//!     }
//!     let v = drive.target_velocity_rad_s();
//!     drive.set_velocity_actual_rad_s(v); // an ideal pump
//! }
//! assert_eq!(master.phase(), MasterPhase::Running);
//! assert!((master.velocity_actual_rad_s() - 10.0).abs() < 0.01);
//! # Ok::<(), ehps_canopen::CanopenError>(())
//! ```
//!
//! # Why our own and not a crate
//!
//! Read in December 2026 against this design (sans IO, time passed in, CiA 402, SocketCAN 4
//! beside it, maintenance):
//!
//! - `zencan-client` 0.0.5 / `zencan-node` 0.0.4 (mcbridejc/zencan, MPL-2.0, "very alpha"): the
//!   client is async on tokio (its SDO client awaits an `AsyncCanReceiver`, timeouts by
//!   `tokio::time`) and pulls socketcan 3.5; the node is no_std with `process(now_us)`, but its
//!   object dictionary is generated at build time from a TOML device file, it has no heartbeat
//!   consumer (no 0x1016) and RPDOs on SYNC are a TODO. No CiA 402 in either.
//! - `oze-canopen` 0.2.0 (March 2025): a tokio + socketcan master and sniffer with an async,
//!   mutex-guarded SDO client per node and periodic NMT/SYNC tasks; no object dictionary, no
//!   server, no CiA 402; IO and timing are its own.
//! - `canopen-rs` 0.6.1 (August 2026): the one sans-IO stack — no_std core, SDO client/server
//!   codecs over `embedded-can` frames, heapless dictionary, EDS parsing in `canopen-host`
//!   (std, socketcan 3.3). Its core client takes no time, so timeouts and aborts stay ours; no
//!   heartbeat-consumer reaction, no CiA 402 ("device profiles not yet wired"), API churn
//!   promised before 1.0. Its EDS parser would bring socketcan 3 into a sans-IO crate.
//! - `canopen_rust` 0.1.3, `canopeners` (WIP), `canopen` 0.1.0 (socketcan 1.7), `canopen-tokio`:
//!   partial, tied to their IO, undocumented or unmaintained.
//!
//! None gives a CiA 402 master or drive; the pieces that fit (canopen-rs's SDO codec) are a few
//! hundred lines here, golden-tested, against the cost of an `embedded-can` adapter and a
//! pre-1.0 dependency. The cross-check is python-canopen 2.4.1 reading `ehps-drive.eds`.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod cia402;
pub mod cob;
pub mod config;
pub mod drive;
pub mod emcy;
mod error;
pub mod master;
pub mod nmt;
pub mod pdo;
pub mod sdo;
pub mod sync;

use ehps_protocol::CanFrame;

pub use cia402::{Cia402StateMachine, DriveState, OperationMode};
pub use config::{ConnectionLostAction, DriveConfig, ExtraSdo, NmtOnStop, StopAction};
pub use drive::EmulatedDrive;
pub use emcy::Emcy;
pub use error::{AbortedBy, CanopenError};
pub use master::{Cia402Master, MasterEvent, MasterPhase, TripCause};
pub use sdo::{AbortCode, SdoWrite};

/// A frame of the predefined connection set. Every caller passes a COB-ID computed from a `u8`
/// node-id (0x700 + 255 = 0x7FF at most) or a fixed one, and at most 8 bytes, so `CanFrame::new`
/// cannot refuse it.
pub(crate) fn frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).unwrap_or_else(|e| unreachable!("CANopen frame 0x{id:03X}: {e}"))
}
