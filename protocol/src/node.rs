//! The seam between a bus node's logic and its IO: a sans-IO state machine that is handed frames
//! and timer expiries with the time, and answers with frames to send. The runner that owns the
//! socket and the clock lives in `ehps-bus`; tests drive nodes with a virtual clock instead.

use crate::CanFrame;

/// A bus node's logic (plant emulator, controller), free of sockets and clocks.
pub trait Node {
    /// A frame arrived at `now_us` (µs on the runner's monotonic clock). Frames to send go into
    /// `out`, which the runner empties after each call (it is reused, so the loop does not allocate).
    fn on_frame(&mut self, now_us: u64, frame: &CanFrame, out: &mut Vec<CanFrame>);
    /// The deadline returned by [`Node::next_deadline_us`] has passed.
    fn on_timer(&mut self, now_us: u64, out: &mut Vec<CanFrame>);
    /// When the node next wants [`Node::on_timer`], if ever.
    fn next_deadline_us(&self) -> Option<u64>;
    /// The node has done its job (the controller's `--duration`, say); the runner stops.
    fn finished(&self) -> bool {
        false
    }
    /// The run is ending (signal, duration, error): the last frames to send, such as a zero
    /// command.
    fn on_shutdown(&mut self, now_us: u64, out: &mut Vec<CanFrame>);
    /// The transport reported trouble (interface down, buffer full, bus-off): the node reflects it
    /// in its `Status`. `recovered` is true once frames flow again.
    fn on_bus_trouble(&mut self, _recovered: bool) {}
}
