//! The MCAP recorder of ehps-hil, sans IO: the telemetry samples a Zenoh subscriber received
//! under `ehps/<rig>/<key>`, written into an [MCAP](https://mcap.dev) file that Foxglove Studio
//! and Lichtblick open as it is.
//!
//! What it does: [`Recorder`] takes one received sample at a time ([`Incoming`]: key
//! expression, payload bytes, attachment, receive time, optional Zenoh time stamp) and writes it
//! into an [`mcap::Writer`] over any `Write + Seek` (a file, a `Cursor<Vec<u8>>`):
//!
//! - one channel per key expression: topic = the key expression (`ehps/rig/sensors`), message
//!   encoding `json`, channel metadata `rig` and `key`;
//! - one schema per telemetry key ([`schema_name`]: `ehps.sensors`, `ehps.command`,
//!   `ehps.controller`, `ehps.status.plant`, `ehps.status.controller`, `ehps.drive`, `ehps.bus`),
//!   encoding `jsonschema`, data = [`Key::json_schema`] (the schema checked in under
//!   `gateway/telemetry/schema/`); the JSON payload is written as received;
//! - the `raw` key's candump text converted into a JSON [`CanFrame`] (`{t_s, interface, id,
//!   extended, dlc, data, hex}`) on the topic `ehps/<rig>/raw`, schema [`CAN_FRAME_SCHEMA`]
//!   (`ehps.can_frame`, [`CanFrame::json_schema`]);
//! - message `sequence` = the sample's per-key sequence number from its 8-byte little-endian
//!   attachment ([`ehps_telemetry::sequence_of`]), modulo 2³² (MCAP's field is 32 bits); without
//!   one, the channel's own count of messages, and the sample is counted
//!   ([`TopicStats::without_sequence`]);
//! - `log_time` = the receive time; `publish_time` = the payload's `t_s` (the gateway's Unix
//!   time; for a raw frame, the candump line's stamp), else the Zenoh time stamp, else the
//!   receive time;
//! - [`Recorder::finish`] writes the summary section (schemas, channels, statistics, chunk and
//!   message indexes) and the footer; zstd-compressed chunks by default ([`RecorderOptions`]).
//!
//! A sample whose key expression is not `ehps/<rig>/<a telemetry key>` (for instance
//! `ehps/rig/alive/gateway`), whose payload is not JSON with a numeric (or no) `t_s`, or whose raw line is not a
//! classic CAN data frame is skipped and counted ([`Skipped`], [`Stats`]), never an error.
//!
//! What it does not do: subscribe to anything, read clocks or touch the file system (that is
//! `gateway record`, in the gateway binary); validate payloads against their schemas (a payload
//! is recorded as the gateway sent it, so a newer gateway's extra field is kept, not lost); or
//! read recordings back (use the `mcap` crate's reader, or the `mcap` Python package).

#![cfg_attr(test, allow(clippy::unwrap_used))]

mod can_frame;
mod error;

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

pub use can_frame::{CanFrame, NotACandumpLine, CAN_FRAME_SCHEMA};
pub use ehps_telemetry::schema::Key;
pub use error::RecordError;

/// The schema encoding of every schema in the recording.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The message encoding of every channel in the recording.
pub const MESSAGE_ENCODING: &str = "json";

/// Whether `head`, a file's first bytes, begins as an MCAP file does (its magic): what a caller
/// about to replace a file asks, so that it replaces a recording and not another file.
pub fn begins_as_mcap(head: &[u8]) -> bool {
    head.starts_with(mcap::MAGIC)
}

/// One sample as the subscriber received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Incoming<'a> {
    /// The sample's key expression (`ehps/rig/sensors`).
    pub key_expr: &'a str,
    /// The payload bytes: JSON, or for `raw` one candump line.
    pub payload: &'a [u8],
    /// The attachment bytes, if the sample had one (the gateway's: the sequence number, 8 bytes
    /// little-endian).
    pub attachment: Option<&'a [u8]>,
    /// When the subscriber received it, ns of Unix time (the message's `log_time`).
    pub receive_time_ns: u64,
    /// The sample's Zenoh time stamp in ns of Unix time, when the publisher's session stamps
    /// samples (the gateway's does not, by default).
    pub zenoh_time_ns: Option<u64>,
}

/// Why a sample was not recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Skipped {
    /// The key expression is not `ehps/<rig>/<a telemetry key>`.
    UnknownKey,
    /// The payload of a JSON key is not JSON, or its `t_s` is not a number.
    BadJson,
    /// The payload of `raw` is not a candump line of a classic CAN data frame.
    BadCandump,
}

/// What [`Recorder::record`] did with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Written as a message of this key's channel.
    Written {
        /// The telemetry key.
        key: Key,
        /// The MCAP channel id.
        channel_id: u16,
        /// The message's `sequence`.
        sequence: u32,
    },
    /// Not written, and counted in [`Stats`].
    Skipped(Skipped),
}

/// Counts of one channel (topic).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicStats {
    /// The telemetry key of the topic.
    pub key: Key,
    /// The rig, the key expression's second chunk.
    pub rig: String,
    /// Messages written.
    pub messages: u64,
    /// Samples missing between the sequence numbers seen (a count: the sum of the gaps; a
    /// sequence number lower than the last, after a gateway restart, counts none).
    pub lost: u64,
    /// Samples without a sequence-number attachment (their `sequence` is the channel's count).
    pub without_sequence: u64,
    /// The last sequence number seen, full width.
    pub last_sequence: Option<u64>,
}

/// What the recorder has written and skipped so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    /// Per topic (key expression), in topic order.
    pub topics: BTreeMap<String, TopicStats>,
    /// Samples skipped, by reason.
    pub skipped: BTreeMap<Skipped, u64>,
}

impl Stats {
    /// Messages written, all topics.
    pub fn messages(&self) -> u64 {
        self.topics.values().map(|t| t.messages).sum()
    }

    /// Samples skipped, all reasons.
    pub fn skipped_total(&self) -> u64 {
        self.skipped.values().sum()
    }
}

/// How the file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderOptions {
    /// zstd-compress the chunks (else uncompressed chunks).
    pub compress: bool,
    /// Target uncompressed size of a chunk, bytes.
    pub chunk_size: u64,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self { compress: true, chunk_size: 1024 * 1024 }
    }
}

/// The rig and key of a key expression `ehps/<rig>/<suffix>` whose suffix is a telemetry key
/// ([`Key::from_suffix`]; the rig a single non-empty chunk); `None` for any other.
pub fn parse_key_expr(key_expr: &str) -> Option<(&str, Key)> {
    let rest = key_expr.strip_prefix("ehps/")?;
    let (rig, suffix) = rest.split_once('/')?;
    if rig.is_empty() || rig.contains(['*', '$', '?', '#']) {
        return None;
    }
    Some((rig, Key::from_suffix(suffix)?))
}

/// The MCAP schema name of a key's messages: `ehps.` and the suffix with `/` as `.`
/// (`ehps.status.plant`); [`CAN_FRAME_SCHEMA`] for `raw`.
pub fn schema_name(key: Key) -> String {
    match key {
        Key::Raw => CAN_FRAME_SCHEMA.to_string(),
        _ => format!("ehps.{}", key.suffix().replace('/', ".")),
    }
}

/// The JSON Schema of a key's messages in the recording: [`Key::json_schema`], or for `raw`
/// [`CanFrame::json_schema`] (the messages are the decoded frames, not the candump text).
pub fn schema_of(key: Key) -> schemars::Schema {
    match key {
        Key::Raw => CanFrame::json_schema(),
        _ => key.json_schema(),
    }
}

/// The one field of a JSON payload the recorder reads; the rest is recorded untouched.
#[derive(serde::Deserialize)]
struct Stamp {
    t_s: Option<f64>,
}

/// ns of Unix time from s, if representable.
fn secs_to_ns(t_s: f64) -> Option<u64> {
    let ns = (t_s * 1e9).round();
    (ns.is_finite() && ns >= 0.0 && ns < u64::MAX as f64).then_some(ns as u64)
}

/// Writes received samples into an MCAP file (see the crate documentation).
pub struct Recorder<W: Write + Seek> {
    writer: Option<mcap::Writer<W>>,
    schema_ids: BTreeMap<Key, u16>,
    channel_ids: HashMap<String, u16>,
    stats: Stats,
}

impl<W: Write + Seek> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("finished", &self.writer.is_none()).field("stats", &self.stats).finish()
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts a recording with the default options (zstd chunks of 1 MiB): writes the MCAP
    /// header.
    pub fn new(out: W) -> Result<Self, RecordError> {
        Self::with_options(out, RecorderOptions::default())
    }

    /// Starts a recording: writes the MCAP header.
    pub fn with_options(out: W, options: RecorderOptions) -> Result<Self, RecordError> {
        let compression = options.compress.then_some(mcap::Compression::Zstd);
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(options.chunk_size.max(1)))
            .library(concat!("ehps-recorder/", env!("CARGO_PKG_VERSION")))
            // the compressing is done on the recording thread: no zstd worker threads
            .compression_threads(0)
            .create(out)?;
        Ok(Self {
            writer: Some(writer),
            schema_ids: BTreeMap::new(),
            channel_ids: HashMap::new(),
            stats: Stats::default(),
        })
    }

    /// What has been written and skipped so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    fn skip(&mut self, why: Skipped) -> Outcome {
        *self.stats.skipped.entry(why).or_insert(0) += 1;
        Outcome::Skipped(why)
    }

    /// The schema id of a key's messages, writing the schema record the first time.
    fn schema_id(&mut self, key: Key) -> Result<u16, RecordError> {
        if let Some(&id) = self.schema_ids.get(&key) {
            return Ok(id);
        }
        let name = schema_name(key);
        let data =
            serde_json::to_vec(&schema_of(key)).map_err(|source| RecordError::Schema { name: name.clone(), source })?;
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        let id = writer.add_schema(&name, SCHEMA_ENCODING, &data)?;
        self.schema_ids.insert(key, id);
        Ok(id)
    }

    /// The channel id of a topic, writing the channel (and its schema) record the first time.
    fn channel_id(&mut self, topic: &str, rig: &str, key: Key) -> Result<u16, RecordError> {
        if let Some(&id) = self.channel_ids.get(topic) {
            return Ok(id);
        }
        let schema_id = self.schema_id(key)?;
        let metadata =
            BTreeMap::from([("rig".to_string(), rig.to_string()), ("key".to_string(), key.suffix().to_string())]);
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        let id = writer.add_channel(schema_id, topic, MESSAGE_ENCODING, &metadata)?;
        self.channel_ids.insert(topic.to_string(), id);
        self.stats.topics.insert(
            topic.to_string(),
            TopicStats { key, rig: rig.to_string(), messages: 0, lost: 0, without_sequence: 0, last_sequence: None },
        );
        Ok(id)
    }

    /// Records one sample: a message on its key expression's channel, or a skip (see the crate
    /// documentation). Errors only when the file cannot be written, or after [`Self::finish`].
    pub fn record(&mut self, sample: &Incoming<'_>) -> Result<Outcome, RecordError> {
        if self.writer.is_none() {
            return Err(RecordError::Finished);
        }
        let Some((rig, key)) = parse_key_expr(sample.key_expr) else {
            return Ok(self.skip(Skipped::UnknownKey));
        };
        // the message's data and the payload's own time
        let converted;
        let (data, stamp_ns): (&[u8], Option<u64>) = if key == Key::Raw {
            let Some((frame, stamp_ns)) =
                std::str::from_utf8(sample.payload).ok().and_then(|line| CanFrame::parse_candump(line).ok())
            else {
                return Ok(self.skip(Skipped::BadCandump));
            };
            let Ok(json) = serde_json::to_vec(&frame) else {
                return Ok(self.skip(Skipped::BadCandump));
            };
            converted = json;
            (&converted, Some(stamp_ns))
        } else {
            let Ok(stamp) = serde_json::from_slice::<Stamp>(sample.payload) else {
                return Ok(self.skip(Skipped::BadJson));
            };
            (sample.payload, stamp.t_s.and_then(secs_to_ns))
        };
        let channel_id = self.channel_id(sample.key_expr, rig, key)?;
        let stats = self
            .stats
            .topics
            .get_mut(sample.key_expr)
            .ok_or_else(|| RecordError::NoChannel(sample.key_expr.to_string()))?;
        let full_sequence = match sample.attachment.and_then(ehps_telemetry::sequence_of) {
            Some(seq) => {
                if let Some(last) = stats.last_sequence {
                    if seq > last {
                        stats.lost += seq - last - 1;
                    }
                }
                stats.last_sequence = Some(seq);
                seq
            }
            None => {
                stats.without_sequence += 1;
                stats.messages
            }
        };
        // MCAP's sequence is 32 bits: the low half (wraps after 2^32 samples of one key)
        let sequence = (full_sequence & u64::from(u32::MAX)) as u32;
        let publish_time = stamp_ns.or(sample.zenoh_time_ns).unwrap_or(sample.receive_time_ns);
        let header =
            mcap::records::MessageHeader { channel_id, sequence, log_time: sample.receive_time_ns, publish_time };
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        writer.write_to_known_channel(&header, data)?;
        stats.messages += 1;
        Ok(Outcome::Written { key, channel_id, sequence })
    }

    /// Writes a metadata record (a name and string pairs: the rig, the command line, …).
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<(), RecordError> {
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        writer.write_metadata(&mcap::records::Metadata { name: name.to_string(), metadata })?;
        Ok(())
    }

    /// Ends the recording: writes the last chunk, the summary section (schemas, channels,
    /// statistics, indexes) and the footer, and hands back the output (to sync a file) with the
    /// final counts.
    pub fn finish(mut self) -> Result<(W, Stats), RecordError> {
        let mut writer = self.writer.take().ok_or(RecordError::Finished)?;
        writer.finish()?;
        Ok((writer.into_inner(), std::mem::take(&mut self.stats)))
    }
}

#[cfg(test)]
mod tests;
