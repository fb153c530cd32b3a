//! Stateful ends of the E2E protection: a sender that numbers frames, and a receiver that checks
//! the counter sequence on top of [`crate::decode`] and classifies every frame.

use crate::e2e::{counter_delta, next_counter};
use crate::ids::CanIds;
use crate::message::{decode, encode, Message};
use crate::spec::MessageKind;
use crate::{CanFrame, ProtocolError};

/// Encodes messages with a running alive counter per message.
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

/// A frame that passed every check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checked {
    /// The decoded message.
    pub message: Message,
    /// Frames missed just before this one, from the counter jump (AUTOSAR's "OK, some lost"):
    /// the message itself is valid and is delivered.
    pub lost_frames: u8,
}

/// Checks identifier, length, CRC, ranges and alive-counter sequence of received frames.
#[derive(Debug, Clone)]
pub struct E2eReceiver {
    ids: CanIds,
    last: [Option<u8>; MessageKind::COUNT],
}

impl E2eReceiver {
    /// A receiver using the given identifiers, with no counter history.
    pub fn new(ids: CanIds) -> Self {
        Self { ids, last: [None; MessageKind::COUNT] }
    }

    /// Checks one frame. A repeated counter is rejected and leaves the history as it was, so the
    /// next fresh frame is accepted.
    pub fn check(&mut self, frame: &CanFrame) -> Result<Checked, ProtocolError> {
        let decoded = decode(frame, &self.ids)?;
        let mut lost_frames = 0;
        if let Some(counter) = decoded.counter {
            let slot = &mut self.last[decoded.message.kind().index()];
            if let Some(previous) = *slot {
                let delta = counter_delta(previous, counter);
                if delta == 0 {
                    return Err(ProtocolError::RepeatedCounter {
                        message: decoded.message.kind().spec().name,
                        counter,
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
    /// Valid, nothing lost.
    Ok,
    /// Valid, but the counter jumped: frames were lost before it.
    LostFrames,
    /// Length does not match the message.
    WrongLength,
    /// CRC mismatch.
    BadCrc,
    /// Same counter as the previous frame.
    RepeatedCounter,
    /// A signal outside its range.
    OutOfRange,
    /// Identifier not in the protocol.
    UnknownId,
}

impl FrameClass {
    /// Number of classes.
    pub const COUNT: usize = 7;
    /// Every class.
    pub const ALL: [FrameClass; Self::COUNT] = [
        FrameClass::Ok,
        FrameClass::LostFrames,
        FrameClass::WrongLength,
        FrameClass::BadCrc,
        FrameClass::RepeatedCounter,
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
            FrameClass::OutOfRange => "out_of_range",
            FrameClass::UnknownId => "unknown_id",
        }
    }
}
