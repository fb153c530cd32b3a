//! The CAN transport seam of ehps-hil and the loop that drives a node over it.
//!
//! What it does: one small [`Transport`] trait (send a frame, receive a frame) with two
//! implementations, [`SocketCan`] (any interface: `vcan0`, `can0`) and [`InProcessBus`] (one
//! process, hermetic tests, the demo); wrappers around any transport for seeded fault injection
//! ([`FaultInjector`]: drop, delay, duplicate, corrupt) and recording in candump's log format
//! ([`Recorder`]); and [`run_node`], which feeds a sans-IO [`ehps_protocol::Node`] with frames and
//! timer expiries on a monotonic clock, drains the events the node reports, recovers from bus
//! trouble with backoff, and measures the reaction time from a received frame to the frames it
//! caused being sent.
//!
//! What it does not do: decode frames or decide anything about them (that is the nodes' job, in
//! `ehps-plant-model` and `ehps-algorithms`, which know nothing of sockets), or parse command
//! lines and configuration files (`ehps-cli`).
#![cfg_attr(test, allow(clippy::unwrap_used))]

mod error;
mod fault;
mod hires;
mod inproc;
mod latency;
mod record;
mod runner;
mod socketcan_transport;

pub use error::BusError;
pub use fault::{FaultConfig, FaultCounts, FaultInjector, FaultSide};
pub use hires::HiResTimer;
pub use inproc::{InProcessBus, InProcessEndpoint};
pub use latency::LatencyHistogram;
pub use record::Recorder;
pub use runner::{run_node, run_pair, RunReport};
pub use socketcan_transport::SocketCan;

use ehps_protocol::CanFrame;

/// Sends and receives classic CAN frames.
///
/// `recv` must be cancel-safe: the runner races it against the node's timer and drops the losing
/// future, so a frame must never be half-taken.
#[allow(async_fn_in_trait)] // used with generics only, never as dyn
pub trait Transport {
    /// Sends one frame.
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
    /// Waits for the next frame from another node.
    async fn recv(&mut self) -> Result<CanFrame, BusError>;
    /// Tries to get working again after an error (reopen the socket, say). The default does
    /// nothing.
    async fn recover(&mut self) -> Result<(), BusError> {
        Ok(())
    }
    /// The interface name, as in candump logs.
    fn interface(&self) -> &str;
    /// Foreign traffic counted and dropped, and reopens, so far. The default: none.
    fn foreign(&self) -> ForeignCounts {
        ForeignCounts::default()
    }
}

/// What a transport counted as not this project's own traffic (remote and error frames are
/// dropped; extended frames are passed on, for a sensor map to use), and how often it reopened
/// its socket.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ForeignCounts {
    /// Extended-ID data frames received (J1939, vendor sensors); only those asked for
    /// ([`SocketCan::pass_extended`]) are passed on.
    pub extended: u64,
    /// Remote frames.
    pub remote: u64,
    /// Error frames (also reported as bus trouble).
    pub error_frames: u64,
    /// Times the socket was reopened after a failure.
    pub reopens: u64,
}

/// Either transport, so that binaries pick one at run time without boxing.
#[derive(Debug)]
pub enum AnyTransport {
    /// SocketCAN.
    SocketCan(SocketCan),
    /// In-process bus.
    InProcess(InProcessEndpoint),
}

impl Transport for AnyTransport {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        match self {
            AnyTransport::SocketCan(t) => t.send(frame).await,
            AnyTransport::InProcess(t) => t.send(frame).await,
        }
    }
    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        match self {
            AnyTransport::SocketCan(t) => t.recv().await,
            AnyTransport::InProcess(t) => t.recv().await,
        }
    }
    async fn recover(&mut self) -> Result<(), BusError> {
        match self {
            AnyTransport::SocketCan(t) => t.recover().await,
            AnyTransport::InProcess(t) => t.recover().await,
        }
    }
    fn interface(&self) -> &str {
        match self {
            AnyTransport::SocketCan(t) => t.interface(),
            AnyTransport::InProcess(t) => t.interface(),
        }
    }
    fn foreign(&self) -> ForeignCounts {
        match self {
            AnyTransport::SocketCan(t) => t.foreign(),
            AnyTransport::InProcess(t) => t.foreign(),
        }
    }
}

impl<T: Transport> Transport for &mut T {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        (**self).send(frame).await
    }
    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        (**self).recv().await
    }
    async fn recover(&mut self) -> Result<(), BusError> {
        (**self).recover().await
    }
    fn interface(&self) -> &str {
        (**self).interface()
    }
    fn foreign(&self) -> ForeignCounts {
        (**self).foreign()
    }
}
