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
//! see a sender that stops sampling without losing a counter value (the plant emulator spends
//! the counter values of the periods it catches up on after a stall, up to `catch_up_periods`;
//! beyond those it skips periods, and its own time then stands still too), or a period beyond 4×
//! or below ¼ of the configured one (each gap is clamped there). A gap of more than twice the
//! period a frame counts once, whatever the frames it covers, so one long stall moves the
//! estimate by 5 % at most.

/// How many gaps the estimate averages over once it has seen that many.
const WINDOW: f64 = 64.0;
/// Each gap is clamped to this factor of the configured period, either way.
const CLAMP: f64 = 4.0;
/// A gap of more than this factor of the configured period a frame is a stall: it counts once in
/// the estimate, not once per frame it covers.
const STALL: f64 = 2.0;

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
    /// `lost_frames` missing in between by its counter; the gap also updates the estimate, as
    /// one gap per frame it covers (once, if it is a stall's: more than twice the period a frame).
    ///
    /// Why per frame: a sender that stalls sends the frame that ends the stall late, after the
    /// lost ones (a plant emulator catching up on its periods), and the next on time, soon after.
    /// A stall of 1.8 periods reads as a gap of 2.8 periods over two frames, then one of 0.2: 1.4
    /// and 0.25 a frame (clamped), whose plain mean, 0.83, would take 17 % off the estimate, where
    /// three frames in three periods are 1.02. Why once for a stall: it is not the sender's
    /// sampling, and counted for each frame it would move the estimate that many times as far
    /// (14 % for a 12–50 ms stall with two frames lost, where once is 4.7 %); counted per frame
    /// up to twice the period, three frames move it 4.6 % at most.
    pub fn interval_us(&mut self, gap_us: u64, lost_frames: u8) -> u64 {
        let frames = 1.0 + f64::from(lost_frames);
        let (lo, hi) = (self.configured_us / CLAMP, self.configured_us * CLAMP);
        let raw = gap_us as f64 / frames;
        let per_frame = raw.clamp(lo, hi);
        let weight = if raw <= self.configured_us * STALL { lost_frames } else { 0 };
        for _ in 0..=weight {
            self.gaps = (self.gaps + 1.0).min(WINDOW);
            self.estimate_us += (per_frame - self.estimate_us) / self.gaps;
        }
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

    /// A sender that stalls and catches up: in one period of five the frame comes 1.8 periods
    /// late with one lost before it, and the next on time. Every frame covers its periods: the
    /// estimate stays the period, where an average over the frames received took 9 % off it;
    /// and a long stall with frames lost moves it as a long stall without.
    #[test]
    fn a_late_frame_after_lost_ones_weighs_as_the_frames_it_covers() {
        let mut p = SamplePeriod::new(1000);
        let mut covered = 0;
        for k in 0..4000u64 {
            covered += match k % 4 {
                0 => p.interval_us(2800, 1), // periods 1 and 2 of five
                1 => p.interval_us(200, 0),  // period 3, on time
                _ => p.interval_us(1000, 0),
            };
        }
        // 5000 periods of 1 ms in 1000 cycles; the clamp at a quarter period reads 0.2 ms as 0.25
        assert!((4_950_000..=5_070_000).contains(&covered), "{covered} µs for 5 s");
        assert!((990..=1020).contains(&p.covered_us(0)), "{}", p.covered_us(0));
        // stalls with two frames lost: beyond the clamp, within it, and at twice the period
        for gap_us in [50_000, 11_900, 6_000] {
            let before = p.covered_us(0);
            p.interval_us(gap_us, 2);
            let moved = p.covered_us(0) - before;
            assert!(moved <= 50, "{gap_us} µs: {before} -> {} µs", p.covered_us(0));
            for _ in 0..200 {
                p.interval_us(1000, 0);
            }
        }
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
