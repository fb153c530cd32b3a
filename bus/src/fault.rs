//! Seeded fault injection on the sending side of any transport: drop, delay, duplicate, corrupt.

use ehps_protocol::CanFrame;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::{BusError, Transport};

/// Probabilities (0..=1) of each fault per sent frame, and the seed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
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

/// Wraps a transport and injects faults into what it sends.
#[derive(Debug)]
pub struct FaultInjector<T> {
    inner: T,
    config: FaultConfig,
    rng: Pcg64,
    counts: FaultCounts,
}

impl<T: Transport> FaultInjector<T> {
    /// Wraps `inner`.
    pub fn new(inner: T, config: FaultConfig) -> Self {
        let rng = Pcg64::seed_from_u64(config.seed);
        Self { inner, config, rng, counts: FaultCounts::default() }
    }

    /// What was injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }
}

impl<T: Transport> Transport for FaultInjector<T> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let c = &self.config;
        if self.rng.gen_bool(c.drop) {
            self.counts.dropped += 1;
            return Ok(());
        }
        let mut frame = *frame;
        if self.rng.gen_bool(c.corrupt) && !frame.is_empty() {
            let bit = self.rng.gen_range(0..usize::from(frame.len()) * 8);
            let mut data = [0u8; 8];
            data[..frame.data().len()].copy_from_slice(frame.data());
            data[bit / 8] ^= 1 << (bit % 8);
            frame = CanFrame::new(u32::from(frame.id()), &data[..usize::from(frame.len())]).unwrap_or(frame);
            self.counts.corrupted += 1;
        }
        if self.rng.gen_bool(c.delay) {
            self.counts.delayed += 1;
            tokio::time::sleep(std::time::Duration::from_micros(c.delay_us)).await;
        }
        self.inner.send(&frame).await?;
        if self.rng.gen_bool(c.duplicate) {
            self.counts.duplicated += 1;
            self.inner.send(&frame).await?;
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        self.inner.recv().await
    }

    async fn recover(&mut self) -> Result<(), BusError> {
        self.inner.recover().await
    }

    fn interface(&self) -> &str {
        self.inner.interface()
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
}
