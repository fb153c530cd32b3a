//! SYNC (CiA 301 §7.2.5): no data, or one byte of counter when 0x1019 (synchronous counter
//! overflow value) is 2..=240.

use ehps_protocol::CanFrame;

use crate::{cob, frame, CanopenError};

/// A SYNC frame on 0x080, without counter (`None`) or with one.
pub fn encode_sync(counter: Option<u8>) -> CanFrame {
    match counter {
        None => frame(cob::SYNC, &[]),
        Some(c) => frame(cob::SYNC, &[c]),
    }
}

/// Decodes a SYNC on 0x080 into its counter; `None` for another COB-ID.
pub fn decode_sync(f: &CanFrame) -> Option<Result<Option<u8>, CanopenError>> {
    if cob::cob_id(f) != cob::SYNC {
        return None;
    }
    Some(match f.data() {
        [] => Ok(None),
        [c] => Ok(Some(*c)),
        d => Err(CanopenError::MalformedFrame { what: "SYNC", id: cob::SYNC, len: d.len(), expected: "0 or 1" }),
    })
}

/// Produces SYNC at a period (0x1006 communication cycle period), with the counter of 0x1019.
#[derive(Debug, Clone)]
pub struct SyncProducer {
    period_us: u64,
    overflow: u8,
    counter: u8,
    next_due_us: Option<u64>,
}

impl SyncProducer {
    /// A producer every `period_us`; `counter_overflow` 0 sends no counter, 2..=240 counts
    /// 1..=overflow (CiA 301 §7.5.2.22). Other overflow values are an error.
    pub fn new(period_us: u64, counter_overflow: u8) -> Result<Self, CanopenError> {
        if counter_overflow == 1 || counter_overflow > 240 {
            return Err(CanopenError::Config(format!(
                "0x1019:00 synchronous counter overflow value {counter_overflow} must be 0 or 2..=240"
            )));
        }
        if period_us == 0 {
            return Err(CanopenError::Config("0x1006:00 communication cycle period must be > 0".into()));
        }
        Ok(Self { period_us, overflow: counter_overflow, counter: 0, next_due_us: None })
    }

    /// Sends the next SYNC now, whatever the period (a caller that paces the cycle itself).
    pub fn send(&mut self, out: &mut Vec<CanFrame>) {
        let counter = (self.overflow > 0).then(|| {
            self.counter = if self.counter >= self.overflow { 1 } else { self.counter + 1 };
            self.counter
        });
        out.push(encode_sync(counter));
    }

    /// Sends a SYNC when one is due: the first at the first poll, then every period on its grid.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let due = *self.next_due_us.get_or_insert(now_us);
        if now_us < due {
            return;
        }
        self.send(out);
        let missed = (now_us - due) / self.period_us;
        self.next_due_us = Some(due + (missed + 1) * self.period_us);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_sync_frames() {
        let f = encode_sync(None);
        assert_eq!((cob::cob_id(&f), f.len()), (0x080, 0));
        assert_eq!(encode_sync(Some(7)).data(), &[7]);
        assert_eq!(decode_sync(&f), Some(Ok(None)));
        assert_eq!(decode_sync(&encode_sync(Some(3))), Some(Ok(Some(3))));
        assert!(matches!(decode_sync(&CanFrame::new(0x080, &[1, 2]).unwrap()), Some(Err(_))));
        assert_eq!(decode_sync(&CanFrame::new(0x081, &[]).unwrap()), None);
    }

    #[test]
    fn the_producer_counts_and_keeps_its_period() {
        let mut p = SyncProducer::new(1_000, 3).unwrap();
        let mut out = Vec::new();
        for t in (0..10_000).step_by(250) {
            p.poll(t, &mut out);
        }
        assert_eq!(out.len(), 10);
        let counters: Vec<u8> = out.iter().map(|f| f.data()[0]).collect();
        assert_eq!(counters, vec![1, 2, 3, 1, 2, 3, 1, 2, 3, 1]);
        let mut plain = SyncProducer::new(1_000, 0).unwrap();
        out.clear();
        plain.send(&mut out);
        assert!(out[0].is_empty());
        assert!(SyncProducer::new(1_000, 1).is_err());
        assert!(SyncProducer::new(1_000, 241).is_err());
        assert!(SyncProducer::new(0, 0).is_err());
    }
}
