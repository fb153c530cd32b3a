//! Control algorithms of ehps-hil and the offline closed-loop study, sans IO.
//!
//! What it does: the paper's four controllers as plain structs whose `step(input, dt)` returns the
//! command with the algorithm's internals ([`pid`], [`acpid`], [`backstepping`] for the adaptive
//! BSMC and the proposed BSM-RBF), their building blocks ([`acnn`] eqs. 32–36, [`levant`]
//! eq. 16, [`rbf`] eqs. 13–15 and 26–27, [`observer`] with its [`noise_schedule`], and [`shaper`], the
//! mechanics' disturbance observer and the reference shaper the paper does not have), one enum to run any of them ([`algorithms`]), and the
//! closed loop against the plant model on a virtual clock ([`study`], [`scenario`]), and the
//! controller's bus node, a state machine handed frames and times ([`node`]).
//!
//! What it does not do: read clocks, files or sockets, or draw. The sample time is passed in; the
//! `controller` program (`ehps-control`) does the IO (CSV, figures, metrics, the CAN bus). This
//! crate compiles no IO crate (`tests/tests/dependencies.rs`).
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod acnn;
pub mod acpid;
pub mod algorithms;
pub mod backstepping;
mod drive_link;
mod error;
pub mod levant;
pub mod node;
pub mod noise_schedule;
pub mod observer;
pub mod pid;
pub mod rbf;
pub mod safety;
pub mod sample_period;
pub mod scenario;
pub mod shaper;
pub mod study;
pub mod sweep;
mod types;

pub use algorithms::{AnyController, AnyOutput, ControllerConfig, ProposedConfig};
pub use error::ControlError;
pub use types::{ControlInput, Internals, Reference};
