//! The recent past of each telemetry key, for subscribers that join in the middle of a run: a
//! bounded ring per key (the last [`HistoryConfig::depth_s`] seconds, at most
//! [`HistoryConfig::max_samples_per_key`] samples), and only the latest sample of the status and
//! statistics keys (`status/*`, `bus`, `drive`), which describe *now*.
//!
//! The gateway answers a plain Zenoh `get` from it, with Zenoh's standard time selector:
//! `ehps/<rig>/history/sensors/**?_time=[now(-5s)..]` returns every sample of the last 5 s, each
//! on its own key `ehps/<rig>/history/sensors/<seq>` (distinct keys, so that Zenoh's default
//! `Latest` consolidation keeps them all; sort by `<seq>`, or ask with consolidation `None` to
//! get them oldest first), with its sequence number as attachment too, as live samples carry it.
//! `ehps/<rig>/history/**` asks for every key; `ehps/<rig>/history/sensors` (no `/**`) for the
//! latest sample only.
//!
//! What it does not do: persist anything, or read a clock (the caller passes the time in: the
//! gateway's unix seconds when it published the sample, within the queue's delay of the `t_s`
//! the payload carries).

use std::collections::VecDeque;

use crate::schema::Key;

/// How much history the gateway keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryConfig {
    /// Seconds of each key kept (default 10 s).
    pub depth_s: f64,
    /// Most samples kept per key, whatever the rate (default 40 000: 10 s of `raw` at 4000
    /// frames/s, about four frames per 1 kHz control period).
    pub max_samples_per_key: usize,
}

impl Default for HistoryConfig {
    fn default() -> Self {
        Self { depth_s: 10.0, max_samples_per_key: 40_000 }
    }
}

/// Whether a key keeps only its latest sample.
pub fn latest_only(key: Key) -> bool {
    matches!(key, Key::StatusPlant | Key::StatusController | Key::Bus | Key::Drive)
}

/// One kept sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Kept<T> {
    /// When it was published, unix s.
    pub t_s: f64,
    /// Its per-key sequence number.
    pub seq: u64,
    /// The payload as published.
    pub payload: T,
}

/// The rings, one per key; `T` is the payload as published (its length is what the memory bound
/// counts).
#[derive(Debug, Clone)]
pub struct History<T> {
    config: HistoryConfig,
    rings: Vec<VecDeque<Kept<T>>>,
    payload_bytes: usize,
}

impl<T: AsRef<[u8]> + Clone> History<T> {
    /// Empty history.
    pub fn new(config: HistoryConfig) -> Self {
        Self { config, rings: (0..Key::COUNT).map(|_| VecDeque::new()).collect(), payload_bytes: 0 }
    }

    /// Keeps a sample published at `t_s`, and forgets what fell out of the depth.
    pub fn push(&mut self, key: Key, t_s: f64, seq: u64, payload: T) {
        let cap = if latest_only(key) { 1 } else { self.config.max_samples_per_key.max(1) };
        let ring = &mut self.rings[key.index()];
        self.payload_bytes += payload.as_ref().len();
        ring.push_back(Kept { t_s, seq, payload });
        while ring.len() > cap || (ring.len() > 1 && ring.front().is_some_and(|k| k.t_s < t_s - self.config.depth_s)) {
            if let Some(old) = ring.pop_front() {
                self.payload_bytes -= old.payload.as_ref().len();
            }
        }
    }

    /// The samples of `key` published in `[from_s, to_s]` (unix s), oldest first.
    pub fn range(&self, key: Key, from_s: f64, to_s: f64) -> Vec<Kept<T>> {
        self.select(key, |t_s| t_s >= from_s && t_s <= to_s)
    }

    /// The samples of `key` whose publication time passes `keep`, oldest first (only those are
    /// cloned).
    pub fn select(&self, key: Key, keep: impl Fn(f64) -> bool) -> Vec<Kept<T>> {
        self.rings[key.index()].iter().filter(|k| keep(k.t_s)).cloned().collect()
    }

    /// The latest sample of `key` whose publication time passes `keep`.
    pub fn latest(&self, key: Key, keep: impl Fn(f64) -> bool) -> Option<Kept<T>> {
        self.rings[key.index()].iter().rev().find(|k| keep(k.t_s)).cloned()
    }

    /// Samples kept, all keys.
    pub fn len(&self) -> usize {
        self.rings.iter().map(VecDeque::len).sum()
    }

    /// Nothing kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Memory held: the payloads' bytes plus each kept entry's own size (the rings' spare
    /// capacity not counted; `VecDeque` at most doubles it).
    pub fn bytes(&self) -> usize {
        self.payload_bytes + self.len() * std::mem::size_of::<Kept<T>>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_depth_and_the_cap() {
        let mut h = History::new(HistoryConfig { depth_s: 1.0, max_samples_per_key: 5 });
        for i in 0..20 {
            h.push(Key::Sensors, 100.0 + i as f64 * 0.1, i, vec![0u8; 10]);
        }
        let kept = h.range(Key::Sensors, 0.0, f64::INFINITY);
        assert_eq!(kept.iter().map(|k| k.seq).collect::<Vec<_>>(), [15, 16, 17, 18, 19], "the cap");
        let mut h = History::new(HistoryConfig { depth_s: 1.0, max_samples_per_key: 1000 });
        for i in 0..20 {
            h.push(Key::Sensors, 100.0 + i as f64 * 0.1, i, vec![0u8; 10]);
        }
        let kept = h.range(Key::Sensors, 0.0, f64::INFINITY);
        assert_eq!(kept.first().map(|k| k.seq), Some(9), "1 s back from 101.9 is 100.9");
        assert_eq!(h.bytes(), kept.len() * (10 + std::mem::size_of::<Kept<Vec<u8>>>()));
        assert_eq!(h.range(Key::Sensors, 101.45, 101.75).len(), 3);
    }

    #[test]
    fn status_and_statistics_keep_their_latest() {
        let mut h = History::new(HistoryConfig::default());
        for i in 0..3 {
            h.push(Key::Bus, i as f64, i, b"x".to_vec());
            h.push(Key::StatusPlant, i as f64, i, b"x".to_vec());
        }
        assert_eq!(h.range(Key::Bus, 0.0, 10.0).iter().map(|k| k.seq).collect::<Vec<_>>(), [2]);
        assert_eq!(h.range(Key::StatusPlant, 0.0, 10.0).len(), 1);
        assert_eq!(h.len(), 2);
    }
}
