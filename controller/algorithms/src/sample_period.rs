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
//! configured one is found within tens of frames (a running mean of the first 64 gaps, then an
//! exponential one over 64), and lost frames count through the E2E counter. What it does not do:
//! see a sender that stops sampling without losing a counter value (a stalled plant emulator,
//! whose own time then stands still too), or a period beyond 4× or below ¼ of the configured one
//! (each gap is clamped there, so one long stall moves the estimate by a few per cent at most).

/// How many gaps the estimate averages over once it has seen that many.
const WINDOW: f64 = 64.0;
/// Each gap is clamped to this factor of the configured period, either way.
const CLAMP: f64 = 4.0;

/// The estimate of the sender's sampling period.
#[derive(Debug, Clone)]
pub struct SamplePeriod {
    configured_us: f64,
    estimate_us: f64,
    gaps: f64,
}

impl SamplePeriod {
    /// Starts at the configured period.
    pub fn new(configured_us: u64) -> Self {
        let configured_us = configured_us as f64;
        Self { configured_us, estimate_us: configured_us, gaps: 0.0 }
    }

    /// The interval a frame covers that arrived `gap_us` after the last one used, with
    /// `lost_frames` missing in between by its counter; the gap also updates the estimate.
    pub fn interval_us(&mut self, gap_us: u64, lost_frames: u8) -> u64 {
        let frames = 1.0 + f64::from(lost_frames);
        let per_frame = (gap_us as f64 / frames).clamp(self.configured_us / CLAMP, self.configured_us * CLAMP);
        self.gaps = (self.gaps + 1.0).min(WINDOW);
        self.estimate_us += (per_frame - self.estimate_us) / self.gaps;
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
        assert!((1980..=2020).contains(&lost), "a lost frame: two periods, not {lost} µs");
        // a stall of 50 ms with no frame lost moves the estimate by a few per cent, not 50×
        let after = p.interval_us(50_000, 0);
        assert!((1000..1060).contains(&after), "{after}");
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
