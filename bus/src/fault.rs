//! Seeded fault injection on either side of any transport: drop, delay, duplicate, corrupt. The
//! nodes inject into what they send (the default); a program that only listens, such as the
//! gateway, into what it receives (`side = "receive"`).

use ehps_protocol::CanFrame;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::{BusError, Transport};

/// Which frames the faults act on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultSide {
    /// What the wrapped transport sends.
    #[default]
    Send,
    /// What it receives.
    Receive,
}

/// Probabilities (0..=1) of each fault per frame, the side they act on, and the seed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Sent or received frames.
    pub side: FaultSide,
    /// The frame is not sent.
    pub drop: f64,
    /// The frame is sent twice.
    pub duplicate: f64,
    /// One random bit of the payload is flipped.
    pub corrupt: f64,
    /// The frame is held back by `delay_us` before it is sent.
    pub delay: f64,
    /// How long a delayed frame waits, µs.
    pub delay_us: u64,
    /// Seed of the draws.
    pub seed: u64,
}

impl FaultConfig {
    /// Whether any fault can happen.
    pub fn any(&self) -> bool {
        self.drop > 0.0 || self.duplicate > 0.0 || self.corrupt > 0.0 || self.delay > 0.0
    }

    /// Checks that every probability lies in [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in
            [("drop", self.drop), ("duplicate", self.duplicate), ("corrupt", self.corrupt), ("delay", self.delay)]
        {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("fault probability {name} = {p} must be in [0, 1]"));
            }
        }
        Ok(())
    }
}

/// What the injector did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Frames dropped.
    pub dropped: u64,
    /// Frames sent twice.
    pub duplicated: u64,
    /// Frames with a flipped bit.
    pub corrupted: u64,
    /// Frames held back.
    pub delayed: u64,
}

/// Wraps a transport and injects faults into what it sends or receives.
#[derive(Debug)]
pub struct FaultInjector<T> {
    inner: T,
    config: FaultConfig,
    rng: Pcg64,
    counts: FaultCounts,
    /// Received frames not yet handed out (a delayed one, a duplicate).
    pending: std::collections::VecDeque<CanFrame>,
}

/// What the draws decided for one frame.
struct Fate {
    frame: CanFrame,
    delay: bool,
    duplicate: bool,
}

impl<T: Transport> FaultInjector<T> {
    /// Wraps `inner`.
    pub fn new(inner: T, config: FaultConfig) -> Self {
        let rng = Pcg64::seed_from_u64(config.seed);
        Self {
            inner,
            config,
            rng,
            counts: FaultCounts::default(),
            pending: std::collections::VecDeque::with_capacity(2),
        }
    }

    /// Draws the faults of one frame; `None` drops it.
    fn fate(&mut self, frame: &CanFrame) -> Option<Fate> {
        let c = &self.config;
        if self.rng.gen_bool(c.drop) {
            self.counts.dropped += 1;
            return None;
        }
        let mut frame = *frame;
        if self.rng.gen_bool(c.corrupt) && !frame.is_empty() {
            let bit = self.rng.gen_range(0..usize::from(frame.len()) * 8);
            let mut data = [0u8; 8];
            data[..frame.data().len()].copy_from_slice(frame.data());
            data[bit / 8] ^= 1 << (bit % 8);
            frame = frame.with_data(&data[..usize::from(frame.len())]).unwrap_or(frame);
            self.counts.corrupted += 1;
        }
        let delay = self.rng.gen_bool(c.delay);
        self.counts.delayed += u64::from(delay);
        let duplicate = self.rng.gen_bool(c.duplicate);
        self.counts.duplicated += u64::from(duplicate);
        Some(Fate { frame, delay, duplicate })
    }

    fn delay(&self) -> std::time::Duration {
        std::time::Duration::from_micros(self.config.delay_us)
    }

    /// What was injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }
}

impl<T: Transport> Transport for FaultInjector<T> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if self.config.side != FaultSide::Send {
            return self.inner.send(frame).await;
        }
        let Some(fate) = self.fate(frame) else { return Ok(()) };
        if fate.delay {
            tokio::time::sleep(self.delay()).await;
        }
        self.inner.send(&fate.frame).await?;
        if fate.duplicate {
            self.inner.send(&fate.frame).await?;
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        if self.config.side != FaultSide::Receive {
            return self.inner.recv().await;
        }
        loop {
            if let Some(frame) = self.pending.pop_front() {
                return Ok(frame);
            }
            let frame = self.inner.recv().await?;
            let Some(fate) = self.fate(&frame) else { continue };
            // Queued before the delay, so that a caller that gives up waiting (the runner races
            // recv against its timer) loses no frame: it gets it, undelayed, on its next call.
            self.pending.push_back(fate.frame);
            if fate.duplicate {
                self.pending.push_back(fate.frame);
            }
            if fate.delay {
                tokio::time::sleep(self.delay()).await;
            }
        }
    }

    async fn recover(&mut self) -> Result<(), BusError> {
        self.inner.recover().await
    }

    fn interface(&self) -> &str {
        self.inner.interface()
    }

    fn foreign(&self) -> crate::ForeignCounts {
        self.inner.foreign()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::InProcessBus;

    #[tokio::test]
    async fn faults_happen_at_their_rates_reproducibly() {
        let run = |seed| async move {
            let bus = InProcessBus::new(100_000);
            let mut rx = bus.endpoint();
            let config = FaultConfig { drop: 0.1, duplicate: 0.1, corrupt: 0.1, seed, ..FaultConfig::default() };
            let mut tx = FaultInjector::new(bus.endpoint(), config);
            let f = CanFrame::new(0x101, &[0; 8]).unwrap_or_else(|e| panic!("{e}"));
            for _ in 0..10_000 {
                tx.send(&f).await.unwrap_or_else(|e| panic!("{e}"));
            }
            let mut received = 0;
            let mut changed = 0;
            while let Ok(Ok(g)) = tokio::time::timeout(std::time::Duration::from_millis(10), rx.recv()).await {
                received += 1;
                changed += usize::from(g != f);
            }
            (tx.counts(), received, changed)
        };
        let (counts, received, changed) = run(5).await;
        for n in [counts.dropped, counts.duplicated, counts.corrupted] {
            assert!((800..1200).contains(&n), "{counts:?}");
        }
        assert_eq!(received as u64, 10_000 - counts.dropped + counts.duplicated);
        assert!(changed as u64 >= counts.corrupted, "each corrupted frame differs (duplicates may repeat it)");
        assert_eq!(run(5).await.0, counts);
        assert!(FaultConfig { drop: 1.5, ..FaultConfig::default() }.validate().is_err());
    }

    #[tokio::test]
    async fn receive_side_faults_act_on_what_arrives_and_leave_sending_alone() {
        let bus = InProcessBus::new(100_000);
        let mut tx = bus.endpoint();
        let config =
            FaultConfig { side: FaultSide::Receive, drop: 0.1, duplicate: 0.1, seed: 2, ..FaultConfig::default() };
        let mut rx = FaultInjector::new(bus.endpoint(), config);
        let mut peer = bus.endpoint();
        let f = CanFrame::new(0x101, &[0; 8]).unwrap_or_else(|e| panic!("{e}"));
        for _ in 0..10_000 {
            tx.send(&f).await.unwrap_or_else(|e| panic!("{e}"));
        }
        let mut received = 0u64;
        while let Ok(Ok(_)) = tokio::time::timeout(std::time::Duration::from_millis(10), rx.recv()).await {
            received += 1;
        }
        let counts = rx.counts();
        assert!((800..1200).contains(&counts.dropped) && (800..1200).contains(&counts.duplicated), "{counts:?}");
        assert_eq!(received, 10_000 - counts.dropped + counts.duplicated);
        rx.send(&f).await.unwrap_or_else(|e| panic!("{e}"));
        let mut heard = 0;
        while let Ok(Ok(g)) = tokio::time::timeout(std::time::Duration::from_millis(10), peer.recv()).await {
            heard += usize::from(g == f);
        }
        assert_eq!(heard, 10_001, "the sender's frames and the receive-side injector's one, untouched");
    }
}
