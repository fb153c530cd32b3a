//! The receiving end: frames in, checked SI values and complete samples out.

use std::sync::Arc;

use ehps_protocol::e2e::{counter_delta, counter_of, p02_check, p02_crc};
use ehps_protocol::{CanFrame, FrameClass, Sensors};

use crate::map::Compiled;
use crate::Role;

/// Which roles a frame carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Roles {
    /// The position.
    pub position: bool,
    /// The bore-side pressure.
    pub p1: bool,
    /// The rod-side pressure.
    pub p2: bool,
}

impl Roles {
    /// All three.
    pub const ALL: Roles = Roles { position: true, p1: true, p2: true };

    /// Whether `role` is among them.
    pub fn contains(self, role: Role) -> bool {
        match role {
            Role::Position => self.position,
            Role::P1 => self.p1,
            Role::P2 => self.p2,
        }
    }

    fn insert(&mut self, role: Role) {
        match role {
            Role::Position => self.position = true,
            Role::P1 => self.p1 = true,
            Role::P2 => self.p2 = true,
        }
    }

    fn is_all(self) -> bool {
        self == Roles::ALL
    }
}

/// A frame of the map that passed every check; its values are taken.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Update {
    /// The message (DBC name).
    pub message: Arc<str>,
    /// The roles it updated.
    pub roles: Roles,
    /// Frames of this message missed just before it (counter jump − 1; 0 without E2E).
    pub lost_frames: u8,
}

impl Update {
    /// [`FrameClass::LostFrames`] when frames were missed, else [`FrameClass::Ok`].
    pub fn class(&self) -> FrameClass {
        if self.lost_frames > 0 {
            FrameClass::LostFrames
        } else {
            FrameClass::Ok
        }
    }
}

/// A frame of the map that failed a check; its values are not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}: {reason}")]
pub struct Rejected {
    /// The message (DBC name).
    pub message: Arc<str>,
    /// Why, as the native receiver counts it: [`FrameClass::WrongLength`],
    /// [`FrameClass::BadCrc`], [`FrameClass::OutOfRange`], [`FrameClass::RepeatedCounter`] or
    /// [`FrameClass::WrongSequence`].
    pub class: FrameClass,
    /// What was wrong, for logs.
    pub reason: String,
}

/// What [`SensorDecoder::on_frame`] made of one of the map's frames.
pub type Decoded = Result<Update, Rejected>;

/// A complete set of measurements.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    /// Position in m, pressures in Pa absolute (after the map's conversion).
    pub sensors: Sensors,
    /// Most frames lost before any of the frames that make up the sample (max over its messages).
    pub lost_frames: u8,
    /// Time (µs, as passed to `on_frame`) of the frame that completed the sample.
    pub t_us: u64,
}

/// A message that has not come (valid) for longer than its `timeout_s`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Timeout {
    /// The message (DBC name).
    pub message: Arc<str>,
    /// Its timeout in µs.
    pub timeout_us: u64,
    /// Time since its last valid frame (or since the decoder started or was reset) in µs.
    pub silent_us: u64,
}

#[derive(Debug, Clone, Default)]
struct MessageState {
    last_counter: Option<u8>,
    last_valid_us: Option<u64>,
    timed_out: bool,
}

/// Turns the map's frames into [`Sensors`]: checks length, E2E CRC and counter sequence and the
/// DBC ranges exactly as `ehps_protocol::E2eReceiver` does, converts to SI, and assembles a
/// sample once every role has a fresh value.
#[derive(Debug, Clone)]
pub struct SensorDecoder {
    map: Arc<Compiled>,
    states: Vec<MessageState>,
    values: [f64; 3],
    fresh: Roles,
    lost_frames: u8,
    completed_us: u64,
    started_us: Option<u64>,
}

impl SensorDecoder {
    pub(crate) fn new(map: Arc<Compiled>) -> Self {
        let states = vec![MessageState::default(); map.messages.len()];
        Self {
            map,
            states,
            values: [0.0; 3],
            fresh: Roles::default(),
            lost_frames: 0,
            completed_us: 0,
            started_us: None,
        }
    }

    /// Back to the state of a new decoder: no counter history, no values, timers restart.
    pub fn reset(&mut self) {
        *self = Self::new(self.map.clone());
    }

    /// The counter of the last accepted frame of `message`; `None` before the first, or without
    /// E2E, or for a message the map does not have.
    pub fn last_counter(&self, message: &str) -> Option<u8> {
        let i = self.map.messages.iter().position(|m| &*m.info.name == message)?;
        self.states[i].last_counter
    }

    /// Checks one frame received at `now_us`. `None`: not one of the map's messages (other
    /// identifier, or the other identifier format). The checks, in the native receiver's order:
    ///
    /// 1. length: shorter than the DBC's size, or (E2E-protected only: the CRC spans the
    ///    size) longer → [`FrameClass::WrongLength`]; an unprotected longer frame is read as far
    ///    as the DBC's size (as cantools does);
    /// 2. profile 2 CRC → [`FrameClass::BadCrc`];
    /// 3. every role's value finite and within the DBC's `[min, max]` (when `min < max`, with
    ///    half a resolution step of slack) → [`FrameClass::OutOfRange`];
    /// 4. counter: the same as the last accepted → [`FrameClass::RepeatedCounter`], more than
    ///    `max_delta_counter` ahead → [`FrameClass::WrongSequence`] (both leave the history as
    ///    it was); the first frame is accepted whatever its counter.
    pub fn on_frame(&mut self, now_us: u64, frame: &CanFrame) -> Option<Decoded> {
        let index = self.map.find(frame.id(), frame.is_extended())?;
        self.started_us.get_or_insert(now_us);
        let message = &self.map.messages[index];
        let name = &message.info.name;
        let reject = |class: FrameClass, reason: String| Some(Err(Rejected { message: name.clone(), class, reason }));
        let size = message.info.size;
        if frame.len() < size || (message.info.e2e.is_some() && frame.len() > size) {
            return reject(FrameClass::WrongLength, format!("wrong length {} bytes, expected {size}", frame.len()));
        }
        let data = frame.padded();
        let mut counter = None;
        if let Some(e2e) = &message.info.e2e {
            let bytes = &frame.data()[..usize::from(size)];
            // the layout check keeps a protected message at 2 bytes or more
            if !p02_check(&e2e.data_id_list, bytes) {
                let computed = p02_crc(&e2e.data_id_list, bytes);
                return reject(FrameClass::BadCrc, format!("bad CRC 0x{:02X}, computed 0x{computed:02X}", bytes[0]));
            }
            counter = Some(counter_of(bytes));
        }
        let mut values = [0.0; 3];
        for r in &message.roles {
            let physical = r.layout.physical(r.layout.read_raw(data));
            if !r.layout.in_range(physical) {
                let range = if r.layout.has_range() {
                    format!("outside [{}, {}]", r.layout.min, r.layout.max)
                } else {
                    "not a finite number".to_string()
                };
                return reject(FrameClass::OutOfRange, format!("{}.{} = {physical} is {range}", name, r.layout.name));
            }
            values[r.role.index()] = physical * r.scale + r.offset;
        }
        let state = &mut self.states[index];
        let mut lost_frames = 0;
        if let (Some(counter), Some(e2e)) = (counter, &message.info.e2e) {
            if let Some(previous) = state.last_counter {
                let delta = counter_delta(previous, counter);
                if delta == 0 {
                    return reject(FrameClass::RepeatedCounter, format!("counter {counter} repeated (no new data)"));
                }
                if delta > e2e.max_delta_counter {
                    return reject(
                        FrameClass::WrongSequence,
                        format!(
                            "counter {counter} after {previous} jumps by more than {} (wrong sequence)",
                            e2e.max_delta_counter
                        ),
                    );
                }
                lost_frames = delta - 1;
            }
            state.last_counter = Some(counter);
        }
        state.last_valid_us = Some(now_us);
        state.timed_out = false;
        let mut roles = Roles::default();
        for r in &message.roles {
            let i = r.role.index();
            self.values[i] = values[i];
            roles.insert(r.role);
            self.fresh.insert(r.role);
        }
        self.lost_frames = self.lost_frames.max(lost_frames);
        self.completed_us = now_us;
        Some(Ok(Update { message: name.clone(), roles, lost_frames }))
    }

    /// The latest sample, once every role has a fresh value since the last one taken (a message
    /// carrying all three completes it at once; position and pressures in two messages complete
    /// it when both came). Taking it starts the next.
    pub fn take_sample(&mut self) -> Option<SensorSample> {
        if !self.fresh.is_all() {
            return None;
        }
        let [x_m, p1_pa, p2_pa] = self.values;
        let sample = SensorSample {
            sensors: Sensors { x_m, p1_pa, p2_pa },
            lost_frames: self.lost_frames,
            t_us: self.completed_us,
        };
        self.fresh = Roles::default();
        self.lost_frames = 0;
        Some(sample)
    }

    /// The first message whose `timeout_s` has lapsed at `now_us` without a valid frame (since
    /// its last one, or since the decoder's first `poll` or frame), reported once per lapse;
    /// call until `None`. The next valid frame of the message ends the lapse.
    pub fn poll(&mut self, now_us: u64) -> Option<Timeout> {
        let started = *self.started_us.get_or_insert(now_us);
        for (message, state) in self.map.messages.iter().zip(self.states.iter_mut()) {
            let Some(timeout_us) = message.info.timeout_us else { continue };
            if state.timed_out {
                continue;
            }
            let silent_us = now_us.saturating_sub(state.last_valid_us.unwrap_or(started));
            if silent_us > timeout_us {
                state.timed_out = true;
                return Some(Timeout { message: message.info.name.clone(), timeout_us, silent_us });
            }
        }
        None
    }
}
