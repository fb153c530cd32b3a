//! The telemetry gateway of ehps-hil: it listens to the CAN bus and republishes it over Eclipse
//! Zenoh under `ehps/<rig>/` (`sensors`, `command`, `controller`, `status/<node>`, `drive`, `bus`,
//! `raw`, and the liveliness token `alive/gateway`), as JSON with units in the field names.
//!
//! The sensor frames are the native `Sensors` frame or a user's DBC-mapped messages (decoded by
//! `ehps-sensor-map`), and `drive` is a CANopen CiA 402 drive's state (decoded with
//! `ehps-canopen`), both sans IO like the protocol.
//!
//! What it does: define the telemetry schema, one typed payload per key with its JSON Schema
//! ([`schema`]; the generated schemas are checked in under `gateway/telemetry/schema/`),
//! translate frames into those payloads ([`telemetry`], sans IO), build a Zenoh configuration
//! that is secure by default ([`zconfig`]), and run the bus-to-Zenoh loop with a bounded, dropping
//! queue so that Zenoh never slows the bus ([`gateway`]). Readers deserialise samples into the
//! same structs ([`schema::Payload::decode`], or `serde_json` into one payload type).
//!
//! What it does not do: send anything on the bus. Telemetry is read-only; nothing received over
//! Zenoh reaches the bus.

mod error;
pub mod gateway;
pub mod history;
pub mod schema;
pub mod telemetry;
pub mod zconfig;
pub mod zenoh_words;

pub use error::GatewayError;
pub use gateway::{run_gateway, sequence_of, GatewayConfig, GatewayCounters};
pub use zenoh_words::zenoh_words;
