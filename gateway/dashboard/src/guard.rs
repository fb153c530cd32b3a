//! Bounds on the dashboard's HTTP connections: how many are open at once, how many of them may be
//! event streams, and how long one may go without the server writing to it.
//!
//! Why: the page is served to anyone who reaches the port, and axum's `serve` has neither bound.
//! A probe held 1000 connections that sent a request head slowly (390 KiB each, never finished)
//! and took the dashboard to 424 MB; each held its buffer for as long as the client liked. With
//! at most [`ConnectionLimits::max_connections`] accepted at once (the rest wait in the kernel's
//! backlog, costing the process nothing) and each closed once the server has written nothing to
//! it for [`ConnectionLimits::write_idle_timeout`], the memory is bounded (hyper buffers at most
//! about 400 KiB of a request head) and a slot held by a client that sends nothing useful frees
//! itself. An event stream is written to (its keep-alive comment at least), so one that nobody
//! reads holds its slot until its socket's buffers fill, which can take hours without telemetry:
//! at most [`ConnectionLimits::max_event_streams`] are served at once, so that such streams
//! cannot take the slots of the page's own short requests (a stream beyond is answered 503).
//!
//! The idle rule is on the server's writes because they tell a live connection from a stuck one
//! in every case the dashboard has: a request is answered at once; an event stream writes at
//! least its keep-alive comment every 5 s; a half-sent request head gets no answer; an event
//! stream nobody reads stops taking writes once the socket's buffer is full. A browser's idle
//! keep-alive connection is closed too, which it expects (it opens another).
//!
//! What it does not do: authenticate, limit request rates or bound the memory of one answered
//! connection (a page that reads slowly is the event channel's business: it skips to the newest).

use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio::time::{Instant, Sleep};

/// The bounds (see the module's documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// Connections accepted at once (1 to [`Semaphore::MAX_PERMITS`]); further clients wait to
    /// be accepted until one closes.
    pub max_connections: usize,
    /// Event streams (`/events`) served at once, 1 to `max_connections`; one more is answered
    /// 503 (the page retries).
    pub max_event_streams: usize,
    /// A connection to which the server has written nothing for this long is closed (30 ms to a
    /// day).
    pub write_idle_timeout: Duration,
}

impl Default for ConnectionLimits {
    /// 64 connections, 56 of them event streams (a lab's screens, each page one stream and a few
    /// short requests); 30 s, six times the event stream's keep-alive interval.
    fn default() -> Self {
        Self { max_connections: 64, max_event_streams: 56, write_idle_timeout: Duration::from_secs(30) }
    }
}

impl ConnectionLimits {
    /// Within the documented ranges: a count of 0 would serve nothing, one above the semaphore's
    /// maximum panics, a zero timeout would close every connection at once (and make the
    /// keep-alive interval zero), and one of years overflows the clock.
    pub fn clamped(self) -> Self {
        let max_connections = self.max_connections.clamp(1, Semaphore::MAX_PERMITS);
        Self {
            max_connections,
            max_event_streams: self.max_event_streams.clamp(1, max_connections),
            write_idle_timeout: self
                .write_idle_timeout
                .clamp(Duration::from_millis(30), Duration::from_secs(24 * 3600)),
        }
    }
}

/// A TCP listener that accepts within [`ConnectionLimits`].
#[derive(Debug)]
pub(crate) struct GuardedListener {
    inner: TcpListener,
    permits: Arc<Semaphore>,
    idle: Duration,
}

impl GuardedListener {
    /// `limits` within their ranges (the dashboard keeps them clamped: [`ConnectionLimits::clamped`]).
    pub(crate) fn new(inner: TcpListener, limits: ConnectionLimits) -> Self {
        Self { inner, permits: Arc::new(Semaphore::new(limits.max_connections)), idle: limits.write_idle_timeout }
    }
}

impl axum::serve::Listener for GuardedListener {
    type Io = GuardedStream;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (GuardedStream, SocketAddr) {
        if self.permits.available_permits() == 0 {
            tracing::debug!("dashboard: every connection slot taken; the next client waits");
        }
        let permit = self.permits.clone().acquire_owned().await.expect("the listener never closes its semaphore");
        // axum's own accept: it retries, and backs off on errors such as too many open files
        let (stream, addr) = axum::serve::Listener::accept(&mut self.inner).await;
        (GuardedStream::new(stream, permit, self.idle), addr)
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.inner.local_addr()
    }
}

/// An accepted connection: its slot, given back when it drops, and its write deadline.
#[derive(Debug)]
pub(crate) struct GuardedStream {
    inner: TcpStream,
    _slot: OwnedSemaphorePermit,
    idle: Duration,
    deadline: Pin<Box<Sleep>>,
}

impl GuardedStream {
    fn new(inner: TcpStream, slot: OwnedSemaphorePermit, idle: Duration) -> Self {
        Self { inner, _slot: slot, idle, deadline: Box::pin(tokio::time::sleep(idle)) }
    }

    /// An error once the deadline has passed; otherwise registers the task to be woken at it, so
    /// that a connection on which nothing happens is still closed.
    fn check_deadline(&mut self, cx: &mut Context<'_>) -> io::Result<()> {
        match self.deadline.as_mut().poll(cx) {
            Poll::Ready(()) => Err(io::Error::new(
                io::ErrorKind::TimedOut,
                format!("nothing written to the connection for {:?}", self.idle),
            )),
            Poll::Pending => Ok(()),
        }
    }

    /// A write's result, passed on; the deadline moves on if it wrote anything.
    fn after_write(&mut self, result: Poll<io::Result<usize>>) -> Poll<io::Result<usize>> {
        if let Poll::Ready(Ok(n)) = result {
            if n > 0 {
                let idle = self.idle;
                self.deadline.as_mut().reset(Instant::now() + idle);
            }
        }
        result
    }
}

impl AsyncRead for GuardedStream {
    fn poll_read(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        // checked before the read: a client that drips its request head byte by byte is
        // always readable and would never reach a check after it
        this.check_deadline(cx)?;
        Pin::new(&mut this.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for GuardedStream {
    fn poll_write(self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        this.check_deadline(cx)?;
        let result = Pin::new(&mut this.inner).poll_write(cx, buf);
        this.after_write(result)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        this.check_deadline(cx)?;
        let result = Pin::new(&mut this.inner).poll_write_vectored(cx, bufs);
        this.after_write(result)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each bound is taken into its range: a count of 0, a count the semaphore cannot hold, a
    /// zero timeout and one that overflows the clock.
    #[test]
    fn limits_are_clamped_into_their_ranges() {
        let clamped = |max_connections, max_event_streams, write_idle_timeout| {
            ConnectionLimits { max_connections, max_event_streams, write_idle_timeout }.clamped()
        };
        let low = clamped(0, 0, Duration::ZERO);
        assert_eq!(
            (low.max_connections, low.max_event_streams, low.write_idle_timeout),
            (1, 1, Duration::from_millis(30))
        );
        let high = clamped(usize::MAX, usize::MAX, Duration::MAX);
        assert_eq!(high.max_connections, Semaphore::MAX_PERMITS);
        assert_eq!(
            (high.max_event_streams, high.write_idle_timeout),
            (Semaphore::MAX_PERMITS, Duration::from_secs(86_400))
        );
        assert_eq!(clamped(8, 56, Duration::from_secs(30)).max_event_streams, 8, "no more streams than connections");
        assert_eq!(ConnectionLimits::default().clamped(), ConnectionLimits::default());
    }
}
