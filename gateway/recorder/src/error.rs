//! The recorder's error type.

/// What can go wrong while recording. A sample the recorder cannot use (a key outside the
/// telemetry, a payload that is not what its key carries) is not an error: it is skipped and
/// counted ([`crate::Skipped`]).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The MCAP writer failed: writing or seeking the output, compressing a chunk, or a
    /// record the format refuses (more than 65 535 channels or schemas).
    #[error("writing the MCAP file: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A JSON Schema could not be serialised into its schema record (it cannot happen for the
    /// generated schemas; kept so that it is reported, not unwrapped).
    #[error("serialising the JSON Schema {name}: {source}")]
    Schema {
        /// The MCAP schema name (`ehps.sensors`, …).
        name: String,
        /// What serde_json said.
        source: serde_json::Error,
    },
    /// A message for a channel the writer has not declared (an internal inconsistency).
    #[error("no channel for topic {0}")]
    NoChannel(String),
    /// The recording was already finished: nothing more can be written to it.
    #[error("the recording is already finished")]
    Finished,
}
