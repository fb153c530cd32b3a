//! Stateful ends of the E2E protection: a sender that numbers frames, and a receiver that checks
//! the counter sequence on top of [`crate::decode`] and classifies every frame.
//!
//! The receiver's states, per protected message, as AUTOSAR profile 2's `E2E_P02Check` names
//! them (the [`FrameClass`] each one is counted as in brackets):
//!
//! | state | when | frame |
//! |---|---|---|
//! | init (INITIAL) | no frame of this message accepted yet | the first valid one is accepted whatever its counter [`FrameClass::Ok`] |
//! | valid (OK) | counter one ahead of the last accepted | used [`FrameClass::Ok`] |
//! | valid, some lost (OKSOMELOST) | 2 ..= `max_delta_counter` ahead | used, [`Checked::lost_frames`] = jump − 1 [`FrameClass::LostFrames`] |
//! | no new data (REPEATED) | the same counter as the last accepted | not used [`FrameClass::RepeatedCounter`] |
//! | wrong sequence (WRONGSEQUENCE) | more than `max_delta_counter` ahead | not used, history unchanged [`FrameClass::WrongSequence`] |
//! | bad CRC (WRONGCRC) | CRC over payload and `DataIDList[Counter]` differs | not used [`FrameClass::BadCrc`] |
//! | wrong length, out of range, unknown ID | the frame is not the message's | not used |
//!
//! Only a used frame moves the history on: a stale or replayed frame (wrong sequence) or a copy
//! (no new data) costs nothing, the next fresh frame is accepted. The other side of that: once
//! more than `max_delta_counter` consecutive frames are lost, or the sender restarts, frames are
//! refused until the sender's counter comes round to within `max_delta_counter` of the last one
//! accepted, at most `16 − max_delta_counter` frames later (13 at the default 3). Profile 2's other
//! "no new data" (nothing arrived at all) is the nodes' watchdog.

use serde::{Deserialize, Serialize};

use crate::e2e::{counter_delta, next_counter, COUNTER_MAX};
use crate::ids::CanIds;
use crate::message::{decode, encode, Message};
use crate::spec::MessageKind;
use crate::{CanFrame, ProtocolError};

/// Encodes messages with a running counter per message.
#[derive(Debug, Clone)]
pub struct E2eSender {
    ids: CanIds,
    next: [u8; MessageKind::COUNT],
}

impl E2eSender {
    /// A sender using the given identifiers, all counters at 0.
    pub fn new(ids: CanIds) -> Self {
        Self { ids, next: [0; MessageKind::COUNT] }
    }

    /// Encodes `message` and advances its counter (only when encoding succeeded).
    pub fn encode(&mut self, message: &Message) -> Result<CanFrame, ProtocolError> {
        let slot = &mut self.next[message.kind().index()];
        let frame = encode(message, *slot, &self.ids)?;
        *slot = next_counter(*slot);
        Ok(frame)
    }
}

/// The E2E receiver's settings (a node configuration's `[e2e]` table).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct E2eConfig {
    /// Largest counter jump since the last accepted frame that is still used (AUTOSAR's
    /// `MaxDeltaCounter`), 1..=15: 1 tolerates no loss, the default 3 tolerates two lost frames
    /// in a row (2 ms at 1 kHz). A larger jump is a wrong sequence: the frame is not used.
    pub max_delta_counter: u8,
}

impl E2eConfig {
    /// The default largest counter jump: 3.
    pub const DEFAULT_MAX_DELTA_COUNTER: u8 = 3;

    /// Checks that `max_delta_counter` is within 1..=15.
    pub fn validate(&self) -> Result<(), ProtocolError> {
        if (1..=COUNTER_MAX).contains(&self.max_delta_counter) {
            Ok(())
        } else {
            Err(ProtocolError::BadE2eConfig { max_delta_counter: self.max_delta_counter })
        }
    }
}

impl Default for E2eConfig {
    fn default() -> Self {
        Self { max_delta_counter: Self::DEFAULT_MAX_DELTA_COUNTER }
    }
}

/// A frame that passed every check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checked {
    /// The decoded message.
    pub message: Message,
    /// Frames missed just before this one, from the counter jump (AUTOSAR's "OK, some lost"):
    /// the message itself is valid and is delivered.
    pub lost_frames: u8,
}

/// Checks identifier, length, CRC, ranges and counter sequence of received frames (the states
/// are in the [module documentation](self)).
#[derive(Debug, Clone)]
pub struct E2eReceiver {
    ids: CanIds,
    max_delta_counter: u8,
    last: [Option<u8>; MessageKind::COUNT],
}

impl E2eReceiver {
    /// A receiver using the given identifiers and the default [`E2eConfig`], with no counter
    /// history.
    pub fn new(ids: CanIds) -> Self {
        Self::with_config(ids, E2eConfig::default())
    }

    /// A receiver using the given identifiers and settings, with no counter history. A
    /// `max_delta_counter` outside 1..=15 (see [`E2eConfig::validate`]) is taken as the nearest
    /// limit.
    pub fn with_config(ids: CanIds, config: E2eConfig) -> Self {
        Self {
            ids,
            max_delta_counter: config.max_delta_counter.clamp(1, COUNTER_MAX),
            last: [None; MessageKind::COUNT],
        }
    }

    /// The largest counter jump used.
    pub fn max_delta_counter(&self) -> u8 {
        self.max_delta_counter
    }

    /// The counter of the last accepted frame of `kind`; `None` in the init state.
    pub fn last_counter(&self, kind: MessageKind) -> Option<u8> {
        self.last[kind.index()]
    }

    /// Checks one frame. Only an accepted frame moves the counter history on: a repeated counter
    /// (no new data) or a wrong sequence is rejected and leaves it as it was, so the next fresh
    /// frame is accepted.
    pub fn check(&mut self, frame: &CanFrame) -> Result<Checked, ProtocolError> {
        let decoded = decode(frame, &self.ids)?;
        let mut lost_frames = 0;
        if let Some(counter) = decoded.counter {
            let kind = decoded.message.kind();
            let slot = &mut self.last[kind.index()];
            if let Some(previous) = *slot {
                let delta = counter_delta(previous, counter);
                if delta == 0 {
                    return Err(ProtocolError::RepeatedCounter { message: kind.spec().name, counter });
                }
                if delta > self.max_delta_counter {
                    return Err(ProtocolError::WrongSequence {
                        message: kind.spec().name,
                        previous,
                        counter,
                        max_delta_counter: self.max_delta_counter,
                    });
                }
                lost_frames = delta - 1;
            }
            *slot = Some(counter);
        }
        Ok(Checked { message: decoded.message, lost_frames })
    }
}

/// The class of a received frame, for counting by kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FrameClass {
    /// Valid, nothing lost (or the first of its message).
    Ok,
    /// Valid, but the counter jumped by 2..=`max_delta_counter`: frames were lost before it.
    LostFrames,
    /// Length does not match the message.
    WrongLength,
    /// CRC mismatch.
    BadCrc,
    /// Same counter as the last accepted frame: no new data.
    RepeatedCounter,
    /// The counter jumped by more than `max_delta_counter`: not used.
    WrongSequence,
    /// A signal outside its range.
    OutOfRange,
    /// Identifier not in the protocol.
    UnknownId,
}

impl FrameClass {
    /// Number of classes.
    pub const COUNT: usize = 8;
    /// Every class.
    pub const ALL: [FrameClass; Self::COUNT] = [
        FrameClass::Ok,
        FrameClass::LostFrames,
        FrameClass::WrongLength,
        FrameClass::BadCrc,
        FrameClass::RepeatedCounter,
        FrameClass::WrongSequence,
        FrameClass::OutOfRange,
        FrameClass::UnknownId,
    ];

    /// Classifies the result of [`E2eReceiver::check`].
    pub fn of(result: &Result<Checked, ProtocolError>) -> Self {
        match result {
            Ok(c) if c.lost_frames > 0 => FrameClass::LostFrames,
            Ok(_) => FrameClass::Ok,
            Err(ProtocolError::WrongLength { .. }) => FrameClass::WrongLength,
            Err(ProtocolError::BadCrc { .. }) => FrameClass::BadCrc,
            Err(ProtocolError::RepeatedCounter { .. }) => FrameClass::RepeatedCounter,
            Err(ProtocolError::WrongSequence { .. }) => FrameClass::WrongSequence,
            Err(ProtocolError::UnknownId { .. }) | Err(ProtocolError::InvalidId { .. }) => FrameClass::UnknownId,
            Err(_) => FrameClass::OutOfRange,
        }
    }

    /// `name=count` for every class, space-separated, as the binaries log it.
    pub fn summary(counts: &[u64; Self::COUNT]) -> String {
        let parts: Vec<String> = Self::ALL.iter().map(|c| format!("{}={}", c.name(), counts[c.index()])).collect();
        parts.join(" ")
    }

    /// Position in [`FrameClass::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// snake_case name, as in logs and telemetry.
    pub fn name(self) -> &'static str {
        match self {
            FrameClass::Ok => "ok",
            FrameClass::LostFrames => "lost_frames",
            FrameClass::WrongLength => "wrong_length",
            FrameClass::BadCrc => "bad_crc",
            FrameClass::RepeatedCounter => "repeated_counter",
            FrameClass::WrongSequence => "wrong_sequence",
            FrameClass::OutOfRange => "out_of_range",
            FrameClass::UnknownId => "unknown_id",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PumpCommand, Sensors};

    fn sensors() -> Message {
        Message::Sensors(Sensors { x_m: 0.1, p1_pa: 2e5, p2_pa: 3e5 })
    }

    #[test]
    fn classes_are_listed_in_index_order_with_distinct_names() {
        for (i, c) in FrameClass::ALL.into_iter().enumerate() {
            assert_eq!(c.index(), i);
        }
        let mut names: Vec<&str> = FrameClass::ALL.map(FrameClass::name).to_vec();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), FrameClass::COUNT);
        let counts: [u64; FrameClass::COUNT] = std::array::from_fn(|i| i as u64);
        assert_eq!(
            FrameClass::summary(&counts),
            "ok=0 lost_frames=1 wrong_length=2 bad_crc=3 repeated_counter=4 wrong_sequence=5 out_of_range=6 unknown_id=7"
        );
    }

    #[test]
    fn the_config_defaults_to_three_and_is_validated() {
        assert_eq!(E2eConfig::default().max_delta_counter, 3);
        assert_eq!(E2eReceiver::new(CanIds::default()).max_delta_counter(), 3);
        for ok in [1, 3, 15] {
            assert_eq!(E2eConfig { max_delta_counter: ok }.validate(), Ok(()));
        }
        for bad in [0, 16, 255] {
            let config = E2eConfig { max_delta_counter: bad };
            assert_eq!(config.validate(), Err(ProtocolError::BadE2eConfig { max_delta_counter: bad }));
        }
        assert_eq!(
            E2eReceiver::with_config(CanIds::default(), E2eConfig { max_delta_counter: 0 }).max_delta_counter(),
            1
        );
        let parsed: E2eConfig = serde_json::from_str(r#"{"max_delta_counter": 5}"#).unwrap();
        assert_eq!(parsed.max_delta_counter, 5);
        assert_eq!(serde_json::from_str::<E2eConfig>("{}").unwrap(), E2eConfig::default());
        assert!(serde_json::from_str::<E2eConfig>(r#"{"max_delta": 5}"#).is_err());
    }

    /// Every jump from the last accepted counter, for every allowed maximum.
    #[test]
    fn jumps_up_to_the_maximum_are_used_and_larger_ones_are_wrong_sequences() {
        for max in 1..=15u8 {
            for delta in 0..16u8 {
                let frames: Vec<CanFrame> =
                    (0..16u8).map(|c| crate::encode(&sensors(), c, &CanIds::default()).unwrap()).collect();
                let mut rx = E2eReceiver::with_config(CanIds::default(), E2eConfig { max_delta_counter: max });
                let start = 9u8;
                assert_eq!(FrameClass::of(&rx.check(&frames[usize::from(start)])), FrameClass::Ok, "init");
                let now = (start + delta) % 16;
                let r = rx.check(&frames[usize::from(now)]);
                let expected = match delta {
                    0 => FrameClass::RepeatedCounter,
                    1 => FrameClass::Ok,
                    d if d <= max => FrameClass::LostFrames,
                    _ => FrameClass::WrongSequence,
                };
                assert_eq!(FrameClass::of(&r), expected, "max {max}, delta {delta}");
                let used = matches!(expected, FrameClass::Ok | FrameClass::LostFrames);
                assert_eq!(rx.last_counter(MessageKind::Sensors), Some(if used { now } else { start }));
                if used {
                    assert_eq!(r.unwrap().lost_frames, delta - 1);
                }
                // whatever happened, the next frame in sequence after the last accepted one is fine
                let next = (rx.last_counter(MessageKind::Sensors).unwrap() + 1) % 16;
                assert_eq!(FrameClass::of(&rx.check(&frames[usize::from(next)])), FrameClass::Ok);
            }
        }
    }

    #[test]
    fn a_stale_frame_costs_nothing_and_a_restarted_sender_is_taken_back_within_thirteen_frames() {
        let mut tx = E2eSender::new(CanIds::default());
        let mut rx = E2eReceiver::new(CanIds::default());
        let stale = tx.encode(&sensors()).unwrap(); // counter 0
        for _ in 0..7 {
            assert!(rx.check(&tx.encode(&sensors()).unwrap()).is_ok()); // 1..=7
        }
        let r = rx.check(&stale);
        assert_eq!(
            r,
            Err(ProtocolError::WrongSequence { message: "Sensors", previous: 7, counter: 0, max_delta_counter: 3 })
        );
        assert_eq!(FrameClass::of(&rx.check(&tx.encode(&sensors()).unwrap())), FrameClass::Ok, "8 after 7");
        // the sender restarts at 0, the receiver's last is 8: counters 0..=7 jump by 8..=15
        // (wrong sequence), 8 repeats the last (no new data), 9 is taken
        let mut restarted = E2eSender::new(CanIds::default());
        let mut refused = 0;
        loop {
            let r = rx.check(&restarted.encode(&sensors()).unwrap());
            if r.is_ok() {
                break;
            }
            refused += 1;
        }
        assert_eq!(refused, 9);
        // the worst case, a restart 4 ahead of the last: 16 - max_delta_counter frames refused
        let mut worst = 0;
        for start in 0..16u8 {
            let mut rx = E2eReceiver::new(CanIds::default());
            rx.check(&crate::encode(&sensors(), 0, &CanIds::default()).unwrap()).unwrap();
            let refused = (0..32u8)
                .map(|k| crate::encode(&sensors(), (start + k) % 16, &CanIds::default()).unwrap())
                .take_while(|f| rx.check(f).is_err())
                .count();
            worst = worst.max(refused);
        }
        assert_eq!(worst, 16 - 3);
    }

    #[test]
    fn each_message_has_its_own_history() {
        let mut tx = E2eSender::new(CanIds::default());
        let mut rx = E2eReceiver::new(CanIds::default());
        let cmd = Message::PumpCommand(PumpCommand { speed_rad_s: 1.0, enable: true });
        for _ in 0..10 {
            tx.encode(&cmd).unwrap();
        }
        assert!(rx.check(&tx.encode(&sensors()).unwrap()).is_ok());
        assert!(rx.check(&tx.encode(&cmd).unwrap()).is_ok());
        assert_eq!(rx.last_counter(MessageKind::Sensors), Some(0));
        assert_eq!(rx.last_counter(MessageKind::PumpCommand), Some(10));
    }
}
