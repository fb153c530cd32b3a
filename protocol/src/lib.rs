//! The CAN wire protocol of ehps-hil, sans IO.
//!
//! What it does: defines every message the plant emulator, the controller and the gateway exchange
//! ([`spec`] holds each signal's layout, scale, unit and range once), encodes and decodes them as
//! pure functions between typed messages in SI units and [`CanFrame`]s, protects the
//! safety-relevant ones (`Sensors`, `PumpCommand`, `RigCommand`) with AUTOSAR E2E profile 2
//! (CRC-8H2F over the payload and a data ID chosen by the counter, [`e2e`]), checks the counter
//! sequence and classifies every received frame ([`E2eReceiver`], [`E2eConfig`], [`FrameClass`]),
//! generates `ehps.dbc` ([`dbc`]), computes worst-case bus load ([`busload`]) and reads and writes
//! candump logs ([`candump`]).
//!
//! What it does not do: open sockets, read clocks or spawn tasks. SocketCAN, the in-process bus
//! and timing live in the binaries.
//!
//! ```
//! use ehps_protocol::{CanIds, E2eReceiver, E2eSender, Message, Sensors};
//! let mut tx = E2eSender::new(CanIds::default());
//! let mut rx = E2eReceiver::new(CanIds::default());
//! let frame = tx.encode(&Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 }))?;
//! let checked = rx.check(&frame)?;
//! assert_eq!(checked.message, Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 }));
//! # Ok::<(), ehps_protocol::ProtocolError>(())
//! ```
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod busload;
pub mod candump;
pub mod dbc;
pub mod e2e;
mod error;
mod frame;
mod ids;
mod message;
pub mod node;
pub mod number;
mod receiver;
pub mod signal;
pub mod spec;

pub use error::ProtocolError;
pub use frame::{CanFrame, MAX_EXTENDED_ID, MAX_STANDARD_ID};
pub use ids::CanIds;
pub use message::{
    decode, encode, AlgorithmId, ControllerDiag, Decoded, GainPair, Message, NodeId, NodeState, PumpCommand,
    RigCommand, RigCommandKind, Sensors, Status, Sync, TripCause,
};
pub use node::{EventQueue, Node, NodeEvent, RigCommandReceiver, StatusReporter};
pub use receiver::{Checked, E2eConfig, E2eReceiver, E2eSender, FrameClass};
pub use spec::MessageKind;
