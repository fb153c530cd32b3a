//! A CAN bus inside one process: every endpoint sees every frame sent by the others, in order,
//! like a real bus (and like SocketCAN, a sender does not receive its own frames).

use ehps_protocol::CanFrame;
use tokio::sync::broadcast;

use crate::{BusError, Transport};

/// The bus; hand out endpoints with [`InProcessBus::endpoint`].
#[derive(Debug, Clone)]
pub struct InProcessBus {
    tx: broadcast::Sender<(u32, CanFrame)>,
    next_id: std::sync::Arc<std::sync::atomic::AtomicU32>,
}

impl InProcessBus {
    /// A bus whose receivers may fall `capacity` frames behind before they lose frames.
    pub fn new(capacity: usize) -> Self {
        let (tx, _) = broadcast::channel(capacity.max(1));
        Self { tx, next_id: std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0)) }
    }

    /// A new node on the bus.
    pub fn endpoint(&self) -> InProcessEndpoint {
        let id = self.next_id.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        InProcessEndpoint { id, tx: self.tx.clone(), rx: self.tx.subscribe() }
    }
}

/// One node's connection to an [`InProcessBus`].
#[derive(Debug)]
pub struct InProcessEndpoint {
    id: u32,
    tx: broadcast::Sender<(u32, CanFrame)>,
    rx: broadcast::Receiver<(u32, CanFrame)>,
}

impl Transport for InProcessEndpoint {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        // No receiver is not an error: a real bus does not care who listens.
        let _ = self.tx.send((self.id, *frame));
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            match self.rx.recv().await {
                Ok((from, frame)) if from != self.id => return Ok(frame),
                Ok(_) => continue,
                Err(broadcast::error::RecvError::Lagged(lost)) => return Err(BusError::Lagged { lost }),
                Err(broadcast::error::RecvError::Closed) => return Err(BusError::Closed),
            }
        }
    }

    fn interface(&self) -> &str {
        "inproc"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn every_other_endpoint_sees_a_frame_the_sender_does_not() {
        let bus = InProcessBus::new(16);
        let (mut a, mut b, mut c) = (bus.endpoint(), bus.endpoint(), bus.endpoint());
        let f = CanFrame::new(0x101, &[1, 2, 3]).unwrap_or_else(|e| panic!("{e}"));
        a.send(&f).await.unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(b.recv().await.ok(), Some(f));
        assert_eq!(c.recv().await.ok(), Some(f));
        let g = CanFrame::new(0x100, &[9]).unwrap_or_else(|e| panic!("{e}"));
        b.send(&g).await.unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a.recv().await.ok(), Some(g), "a skips its own frame and gets b's");
    }

    #[tokio::test]
    async fn a_slow_receiver_is_told_how_many_frames_it_lost() {
        let bus = InProcessBus::new(4);
        let (mut a, mut b) = (bus.endpoint(), bus.endpoint());
        let f = CanFrame::new(0x101, &[]).unwrap_or_else(|e| panic!("{e}"));
        for _ in 0..10 {
            a.send(&f).await.unwrap_or_else(|e| panic!("{e}"));
        }
        assert!(matches!(b.recv().await, Err(BusError::Lagged { lost: 6 })));
        assert!(b.recv().await.is_ok());
    }
}
