//! Drives a sans-IO node over a transport on the monotonic clock: frames in, timer expiries,
//! frames out, bus trouble recovered with backoff, and the reaction time of every frame that made
//! the node send something. The clock is tokio's (the monotonic clock, or a paused virtual one
//! in tests).

use std::future::Future;
use std::time::Duration;

use tokio::time::Instant;

use ehps_protocol::{CanFrame, Node, NodeEvent};

use crate::{BusError, LatencyHistogram, Transport};

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    /// Frames received.
    pub received: u64,
    /// Frames sent.
    pub sent: u64,
    /// Send or receive errors (each recovered from, or the last one ended the run).
    pub bus_errors: u64,
    /// From a frame's arrival (when `recv` returned) to the last frame it caused being sent.
    pub reaction: LatencyHistogram,
    /// Foreign traffic the transport counted and dropped, and its reopens.
    pub foreign: crate::ForeignCounts,
}

const BACKOFF_MIN: Duration = Duration::from_micros(100);
const BACKOFF_MAX: Duration = Duration::from_secs(1);
const SEND_TRIES: u32 = 5;
/// Frames handled after a stop, at most (what was already queued).
const DRAIN_LIMIT: usize = 4096;

async fn flush<T: Transport>(
    transport: &mut T,
    out: &mut Vec<CanFrame>,
    report: &mut RunReport,
) -> Result<(), BusError> {
    for frame in out.iter() {
        let mut wait = BACKOFF_MIN;
        let mut tries = 0;
        loop {
            match transport.send(frame).await {
                Ok(()) => {
                    report.sent += 1;
                    break;
                }
                Err(e) if e.is_transient() && tries + 1 < SEND_TRIES => {
                    report.bus_errors += 1;
                    tries += 1;
                    tracing::warn!("send on {}: {e}; retrying in {wait:?}", transport.interface());
                    tokio::time::sleep(wait).await;
                    wait = (wait * 2).min(BACKOFF_MAX);
                }
                Err(e) => {
                    report.bus_errors += 1;
                    out.clear();
                    return Err(e);
                }
            }
        }
    }
    out.clear();
    Ok(())
}

/// Whether tokio's clock is paused (tests with `start_paused`): then the runner sleeps on tokio's
/// timer, which the test advances.
fn tokio_clock_paused() -> bool {
    let std_before = std::time::Instant::now();
    let tokio_before = Instant::now();
    // a paused clock does not move by itself
    std::thread::sleep(Duration::from_micros(200));
    let moved = Instant::now() - tokio_before;
    let real = std_before.elapsed();
    moved < real / 2
}

/// Tells the node once that the bus is in trouble.
fn enter_trouble<N: Node>(in_trouble: &mut bool, node: &mut N) {
    if !*in_trouble {
        *in_trouble = true;
        node.on_bus_trouble(false);
    }
}

/// The node's timer at `now_us`, and what it sent; transient trouble is reported and recovered
/// from, and only a lasting error is returned.
async fn fire_timer<N: Node, T: Transport>(
    node: &mut N,
    transport: &mut T,
    out: &mut Vec<CanFrame>,
    report: &mut RunReport,
    in_trouble: &mut bool,
    now_us: u64,
) -> Result<(), BusError> {
    node.on_timer(now_us, out);
    match flush(transport, out, report).await {
        Ok(()) => Ok(()),
        Err(e) if e.is_transient() => {
            enter_trouble(in_trouble, node);
            tracing::warn!("{}: {e}", transport.interface());
            if e.needs_reopen() {
                if let Err(e) = transport.recover().await {
                    tracing::warn!("{}: {e}", transport.interface());
                }
            }
            Ok(())
        }
        Err(e) => Err(e),
    }
}

/// Hands every event the node has queued to `on_event`.
fn drain<N: Node>(node: &mut N, on_event: &mut impl FnMut(NodeEvent<N::Step>)) {
    while let Some(event) = node.poll_event() {
        on_event(event);
    }
}

/// Runs `node` over `transport` until the node is finished, `stop` completes, or the bus closes.
/// On the way out the node's last frames (a zero command, say) are sent. Every event the node
/// queues is handed to `on_event` after the call that queued it (pass `|_| {}` to ignore them).
///
/// Transient trouble (error frames, buffer full, a lagging receiver, a socket error) is logged,
/// reported to the node (`Status` shows it) and, but for error frames, retried with exponential
/// backoff from 100 µs to 1 s; only a failing socket is reopened. It never ends the run by itself.
pub async fn run_node<N: Node, T: Transport>(
    node: &mut N,
    transport: &mut T,
    stop: impl Future<Output = ()>,
    mut on_event: impl FnMut(NodeEvent<N::Step>),
) -> Result<RunReport, BusError> {
    let start = Instant::now();
    let now_us = || start.elapsed().as_micros() as u64;
    let mut out: Vec<CanFrame> = Vec::with_capacity(32);
    let mut report = RunReport::default();
    let mut backoff = BACKOFF_MIN;
    let mut in_trouble = false;
    // Real time (tokio's clock not paused): the OS-resolution timer; tests on a paused clock keep
    // tokio's, which they can advance.
    let hires = (!tokio_clock_paused()).then(crate::HiResTimer::new);
    tokio::pin!(stop);
    let mut timer_went_first = false;
    let result = loop {
        drain(node, &mut on_event);
        if node.finished() {
            break Ok(());
        }
        let deadline_us = node.next_deadline_us();
        // A deadline that has passed goes before the next frame: with frames always waiting (a
        // busy bus, or a slow machine where handling one takes as long as the next takes to come)
        // the select below takes the frame first every time, and a node's periodic work (its
        // period, a heartbeat) starved. Seen in the test VM: a CiA 402 drive that answered every
        // SDO and SYNC but sent no heartbeat for a second, and was declared lost.
        // Served here once, then the select has its turn (frames, the stop), so a node whose
        // deadline stays in the past cannot shut the bus out either.
        if !timer_went_first && deadline_us.is_some_and(|d| now_us() >= d) {
            timer_went_first = true;
            if let Err(e) = fire_timer(node, transport, &mut out, &mut report, &mut in_trouble, now_us()).await {
                break Err(e);
            }
            continue;
        }
        timer_went_first = false;
        let deadline = deadline_us.map(|us| start + Duration::from_micros(us));
        if let Some(h) = &hires {
            h.set(deadline.map(|d| d.into_std()));
        }
        let timer = async {
            match (deadline, &hires) {
                (Some(_), Some(h)) => h.fired().await,
                (Some(d), None) => tokio::time::sleep_until(d).await,
                (None, _) => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            () = &mut stop => {
                // Nothing lost: frames already on the bus when the stop came are still handled.
                for _ in 0..DRAIN_LIMIT {
                    match tokio::time::timeout(Duration::ZERO, transport.recv()).await {
                        Ok(Ok(frame)) => {
                            report.received += 1;
                            node.on_frame(now_us(), &frame, &mut out);
                            if let Err(e) = flush(transport, &mut out, &mut report).await {
                                tracing::warn!("{}: {e}", transport.interface());
                            }
                            drain(node, &mut on_event);
                        }
                        _ => break,
                    }
                }
                break Ok(());
            }
            received = transport.recv() => match received {
                Ok(frame) => {
                    let arrived = Instant::now();
                    report.received += 1;
                    if in_trouble {
                        in_trouble = false;
                        backoff = BACKOFF_MIN;
                        node.on_bus_trouble(true);
                        tracing::info!("{}: frames flow again", transport.interface());
                    }
                    node.on_frame(now_us(), &frame, &mut out);
                    let reacted = !out.is_empty();
                    match flush(transport, &mut out, &mut report).await {
                        Ok(()) if reacted => report.reaction.record(arrived.elapsed().as_nanos() as u64),
                        Ok(()) => {}
                        Err(e) if e.is_transient() => {
                            // the frames of this period are lost; the loop goes on
                            enter_trouble(&mut in_trouble, node);
                            tracing::warn!("{}: {e}", transport.interface());
                        }
                        Err(e) => break Err(e),
                    }
                }
                Err(e) if e.is_transient() => {
                    report.bus_errors += 1;
                    let first = !in_trouble;
                    enter_trouble(&mut in_trouble, node);
                    if matches!(e, BusError::ErrorFrame { .. }) {
                        // the bus's state, reported; the socket is fine and its queue is kept
                        if first {
                            tracing::warn!("{}: {e}", transport.interface());
                        }
                        continue;
                    }
                    tracing::warn!("{}: {e}; retrying in {backoff:?}", transport.interface());
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(BACKOFF_MAX);
                    if e.needs_reopen() {
                        if let Err(e) = transport.recover().await {
                            tracing::warn!("{}: {e}", transport.interface());
                        }
                    }
                }
                Err(e) => break Err(e),
            },
            () = timer => {
                if let Err(e) = fire_timer(node, transport, &mut out, &mut report, &mut in_trouble, now_us()).await {
                    break Err(e);
                }
            }
        }
    };
    node.on_shutdown(now_us(), &mut out);
    let mut last = flush(transport, &mut out, &mut report).await;
    drain(node, &mut on_event);
    // a node that still has an exchange to finish (a drive leaving operation) gets frames and
    // timers until it is done or its limit passes
    while let (Some(limit_us), Ok(())) = (node.winding_down(), &last) {
        let now = now_us();
        if now >= limit_us {
            break;
        }
        let wake = node.next_deadline_us().map_or(limit_us, |d| d.min(limit_us));
        tokio::select! {
            biased;
            received = transport.recv() => {
                if let Ok(frame) = received {
                    report.received += 1;
                    node.on_frame(now_us(), &frame, &mut out);
                }
            }
            () = tokio::time::sleep_until(start + Duration::from_micros(wake)) => node.on_timer(now_us(), &mut out),
        }
        last = flush(transport, &mut out, &mut report).await;
        drain(node, &mut on_event);
    }
    report.foreign = transport.foreign();
    result?;
    last?;
    Ok(report)
}

/// Runs two nodes side by side until `leader` (the controller, say) is finished or `stop`
/// completes; `follower` (the plant) stops then too, after handling what is already on the bus.
/// Each node's events go to its own sink. Returns (leader's report, follower's report).
pub async fn run_pair<L: Node, TL: Transport, F: Node, TF: Transport>(
    (leader, leader_bus, on_leader_event): (&mut L, &mut TL, impl FnMut(NodeEvent<L::Step>)),
    (follower, follower_bus, on_follower_event): (&mut F, &mut TF, impl FnMut(NodeEvent<F::Step>)),
    stop: impl Future<Output = ()>,
) -> (Result<RunReport, BusError>, Result<RunReport, BusError>) {
    let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
    let lead = async {
        let r = run_node(leader, leader_bus, stop, on_leader_event).await;
        let _ = done_tx.send(());
        r
    };
    let follow = run_node(
        follower,
        follower_bus,
        async {
            let _ = done_rx.await;
        },
        on_follower_event,
    );
    tokio::join!(lead, follow)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ehps_protocol::NodeEvent;

    /// Hands out scripted receive results, then waits forever; counts reopens.
    struct Scripted {
        script: std::collections::VecDeque<Result<CanFrame, BusError>>,
        reopens: u32,
    }

    impl Transport for Scripted {
        async fn send(&mut self, _frame: &CanFrame) -> Result<(), BusError> {
            Ok(())
        }
        async fn recv(&mut self) -> Result<CanFrame, BusError> {
            match self.script.pop_front() {
                Some(r) => r,
                None => std::future::pending().await,
            }
        }
        async fn recover(&mut self) -> Result<(), BusError> {
            self.reopens += 1;
            Ok(())
        }
        fn interface(&self) -> &str {
            "scripted"
        }
    }

    /// Counts frames and trouble reports.
    #[derive(Default)]
    struct Counting {
        frames: u32,
        trouble: Vec<bool>,
    }

    impl Node for Counting {
        type Step = ();
        fn on_frame(&mut self, _: u64, _: &CanFrame, _: &mut Vec<CanFrame>) {
            self.frames += 1;
        }
        fn on_timer(&mut self, _: u64, _: &mut Vec<CanFrame>) {}
        fn next_deadline_us(&self) -> Option<u64> {
            None
        }
        fn on_shutdown(&mut self, _: u64, _: &mut Vec<CanFrame>) {}
        fn on_bus_trouble(&mut self, recovered: bool) {
            self.trouble.push(recovered);
        }
        fn poll_event(&mut self) -> Option<NodeEvent<()>> {
            None
        }
    }

    #[tokio::test(start_paused = true)]
    async fn only_a_failing_socket_is_reopened() {
        let frame = CanFrame::new(0x101, &[0; 8]).unwrap_or_else(|e| panic!("{e}"));
        let error_frame = || BusError::ErrorFrame { interface: "s".into(), description: "bus-off".into() };
        let io = BusError::Io { interface: "s".into(), source: std::io::Error::other("gone") };
        let script = [Err(error_frame()), Err(error_frame()), Ok(frame), Err(io), Ok(frame)];
        let mut transport = Scripted { script: script.into_iter().collect(), reopens: 0 };
        let mut node = Counting::default();
        let report = run_node(&mut node, &mut transport, tokio::time::sleep(Duration::from_secs(5)), |_| {})
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(node.frames, 2, "no frame lost to the trouble");
        assert_eq!(transport.reopens, 1, "error frames left the socket alone; the I/O error reopened it");
        assert_eq!(node.trouble, [false, true, false, true], "each spell of trouble reported once, then its end");
        assert_eq!(report.bus_errors, 3);
    }

    /// A frame always waiting: each one takes 100 µs of (virtual) time to come.
    struct Flood;

    impl Transport for Flood {
        async fn send(&mut self, _frame: &CanFrame) -> Result<(), BusError> {
            Ok(())
        }
        async fn recv(&mut self) -> Result<CanFrame, BusError> {
            tokio::time::advance(Duration::from_micros(100)).await;
            CanFrame::new(0x101, &[0; 8])
                .map_err(|e| BusError::Io { interface: "f".into(), source: std::io::Error::other(e) })
        }
        fn interface(&self) -> &str {
            "flood"
        }
    }

    /// A node with a period of 1 ms that counts its periods and the frames it sees.
    #[derive(Default)]
    struct Periodic {
        next_us: u64,
        periods: u32,
        frames: u32,
    }

    impl Node for Periodic {
        type Step = ();
        fn on_frame(&mut self, _: u64, _: &CanFrame, _: &mut Vec<CanFrame>) {
            self.frames += 1;
        }
        fn on_timer(&mut self, now_us: u64, _: &mut Vec<CanFrame>) {
            if now_us >= self.next_us {
                self.periods += 1;
                self.next_us = now_us + 1000;
            }
        }
        fn next_deadline_us(&self) -> Option<u64> {
            Some(self.next_us)
        }
        fn on_shutdown(&mut self, _: u64, _: &mut Vec<CanFrame>) {}
        fn on_bus_trouble(&mut self, _: bool) {}
        fn poll_event(&mut self) -> Option<NodeEvent<()>> {
            None
        }
    }

    #[tokio::test(start_paused = true)]
    async fn a_node_keeps_its_period_while_frames_never_stop_coming() {
        // before: the select took the waiting frame first whenever one was there, and this node
        // got 50 of its 100 periods (in the VM, a drive's heartbeat not once in a second)
        let mut node = Periodic::default();
        run_node(&mut node, &mut Flood, tokio::time::sleep(Duration::from_millis(100)), |_| {})
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(node.frames >= 900, "the frames were handled too: {}", node.frames);
        assert!((95..=101).contains(&node.periods), "{} periods in 100 ms of 1 ms", node.periods);
    }
}
