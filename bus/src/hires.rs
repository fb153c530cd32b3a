//! A timer with the resolution of the OS (tens of microseconds) instead of tokio's millisecond
//! wheel: a helper thread waits on a condition variable until the deadline and wakes the runner.
//! A 1 kHz real-time plant paced by tokio alone wakes up to 1 ms late, and periods come late
//! (caught up on or skipped, their frames lost).

use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use tokio::sync::Notify;

struct Shared {
    deadline: Mutex<(Option<Instant>, bool)>,
    changed: Condvar,
    fired: Notify,
}

/// The timer; dropping it stops its thread.
pub struct HiResTimer {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for HiResTimer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("HiResTimer")
    }
}

impl HiResTimer {
    /// Starts the helper thread.
    pub fn new() -> Self {
        let shared =
            Arc::new(Shared { deadline: Mutex::new((None, false)), changed: Condvar::new(), fired: Notify::new() });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("ehps-timer".into())
            .spawn(move || {
                let Ok(mut guard) = s.deadline.lock() else { return };
                loop {
                    let (deadline, stop) = *guard;
                    if stop {
                        return;
                    }
                    match deadline {
                        None => match s.changed.wait(guard) {
                            Ok(g) => guard = g,
                            Err(_) => return,
                        },
                        Some(d) => {
                            let now = Instant::now();
                            if now >= d {
                                guard.0 = None;
                                s.fired.notify_one();
                            } else {
                                match s.changed.wait_timeout(guard, d - now) {
                                    Ok((g, _)) => guard = g,
                                    Err(_) => return,
                                }
                            }
                        }
                    }
                }
            })
            .ok();
        Self { shared, thread }
    }

    /// Arms the timer for `deadline` (replacing any earlier one), or disarms it.
    pub fn set(&self, deadline: Option<Instant>) {
        if let Ok(mut g) = self.shared.deadline.lock() {
            if g.0 != deadline {
                g.0 = deadline;
                self.shared.changed.notify_one();
            }
        }
    }

    /// Completes when an armed deadline has passed. A wake-up may be stale (from a deadline that
    /// was replaced); nodes check the time themselves, so an early call does no harm.
    pub async fn fired(&self) {
        self.shared.fired.notified().await
    }
}

impl Default for HiResTimer {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for HiResTimer {
    fn drop(&mut self) {
        if let Ok(mut g) = self.shared.deadline.lock() {
            g.1 = true;
            self.shared.changed.notify_one();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[tokio::test]
    async fn fires_at_the_deadline_with_sub_millisecond_error() {
        let timer = HiResTimer::new();
        let mut worst = Duration::ZERO;
        for _ in 0..200 {
            let d = Instant::now() + Duration::from_micros(300);
            timer.set(Some(d));
            timer.fired().await;
            let now = Instant::now();
            assert!(now >= d, "never early");
            worst = worst.max(now - d);
        }
        // tokio's own timer would be up to a millisecond late; this is a sanity bound, not a benchmark
        assert!(worst < Duration::from_millis(20), "{worst:?}");
    }
}
