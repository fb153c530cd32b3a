//! The interval a real-time `Sensors` frame covers, from the sender's period as measured over
//! many frames and the frames its counter says were lost, not from the gap since the last frame.
//!
//! Why not the gap itself: the sender samples on its own clock, and the bus, the socket and the
//! scheduler add jitter to when each sample arrives, not to when it was taken. A frame 0.5 ms
//! late followed by one on time reads as intervals of 1.5 ms and 0.5 ms although both samples
//! were 1 ms apart. Fed to the algorithms, that doubles and halves Levant's difference quotients,
//! the disturbance observer's prediction and the integrators for one step each: on the host's
//! in-process bus with the other core busy, the proposed controller's command kicked at every such
//! pair and chamber 1 fell from 0.6 MPa to 0 in 5 ms (the demo's telemetry, 16 kicks in 4 s).
//!
//! What it keeps of "measured" (the safety issue's defect 6): a driver at another rate than the
//! configured one is found from its first gap on, and lost frames count through the E2E counter.
//! The estimate is the mean of the middle half of the last 64 gaps (each divided by one plus the
//! frames lost, and clamped to ¼–4× the configured period), not the mean of all: a sender that
//! skips a period now and then (the plant emulator, under load, skips the periods it was late
//! for without integrating them, so its own time stands still) sends a gap of two periods that is
//! still one period of its time, and a mean of all would take every such gap for a slower sender.
//! What it does not do: see a sender that stops sampling without losing a counter value for more
//! than a quarter of the window, or a period beyond the clamp.

/// How many gaps the estimate is taken over.
const WINDOW: usize = 64;
/// Each gap is clamped to this factor of the configured period, either way.
const CLAMP: f64 = 4.0;

/// The estimate of the sender's sampling period.
#[derive(Debug, Clone)]
pub struct SamplePeriod {
    configured_us: f64,
    estimate_us: f64,
    gaps: [f64; WINDOW],
    seen: usize,
}

impl SamplePeriod {
    /// Starts at the configured period.
    pub fn new(configured_us: u64) -> Self {
        let configured_us = configured_us as f64;
        Self { configured_us, estimate_us: configured_us, gaps: [0.0; WINDOW], seen: 0 }
    }

    /// The interval a frame covers that arrived `gap_us` after the last one used, with
    /// `lost_frames` missing in between by its counter; the gap also updates the estimate.
    pub fn interval_us(&mut self, gap_us: u64, lost_frames: u8) -> u64 {
        let frames = 1.0 + f64::from(lost_frames);
        let per_frame = (gap_us as f64 / frames).clamp(self.configured_us / CLAMP, self.configured_us * CLAMP);
        self.gaps[self.seen % WINDOW] = per_frame;
        self.seen += 1;
        let mut window = self.gaps;
        let n = self.seen.min(WINDOW);
        let sorted = &mut window[..n];
        sorted.sort_unstable_by(f64::total_cmp);
        // the mean of the middle half: neither the skipped periods at the top nor the early
        // frames of late/early pairs at the bottom, and, unlike the median, not thrown to one
        // side when jitter splits the gaps into two groups
        let middle = &sorted[n / 4..n - n / 4];
        self.estimate_us = middle.iter().sum::<f64>() / middle.len() as f64;
        self.covered_us(lost_frames)
    }

    /// The interval of a frame with no previous one to measure from (the first after arming or
    /// a hold): the estimate, times the frames the counter says were lost.
    pub fn covered_us(&self, lost_frames: u8) -> u64 {
        (self.estimate_us * (1.0 + f64::from(lost_frames))).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_averaged_out_and_lost_frames_counted() {
        let mut p = SamplePeriod::new(1000);
        // late, early, late, early: every sample was 1 ms apart
        let dts: Vec<u64> = (0..200).map(|k| p.interval_us(if k % 2 == 0 { 1500 } else { 500 }, 0)).collect();
        assert!(dts[100..].iter().all(|&dt| (990..=1010).contains(&dt)), "{:?}", &dts[100..110]);
        let lost = p.interval_us(2000, 1);
        assert!((1950..=2050).contains(&lost), "a lost frame: two periods, not {lost} µs");
        // a stall of 50 ms with no frame lost does not move the estimate
        let after = p.interval_us(50_000, 0);
        assert!((970..=1030).contains(&after), "{after}");
    }

    #[test]
    fn periods_the_sender_skipped_are_not_a_slower_sender() {
        // the plant emulator under load: one period in five skipped, a gap of 2 ms for 1 ms of its time
        let mut p = SamplePeriod::new(1000);
        let last = (0..200).map(|k| p.interval_us(if k % 5 == 0 { 2000 } else { 1000 }, 0)).last().unwrap();
        assert_eq!(last, 1000);
    }

    #[test]
    fn a_sender_at_another_rate_is_found() {
        // configured for 1 kHz, the sensor sends at 500 Hz
        let mut p = SamplePeriod::new(1000);
        assert_eq!(p.interval_us(2000, 0), 2000, "the first gap is the estimate");
        let last = (0..50).map(|_| p.interval_us(2000, 0)).last().unwrap();
        assert_eq!(last, 2000);
        assert_eq!(p.covered_us(0), 2000);
        // and far beyond the clamp: held at 4× the configured period
        let mut slow = SamplePeriod::new(1000);
        assert_eq!(slow.interval_us(10_000, 0), 4000);
    }
}
