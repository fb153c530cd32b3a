//! The telemetry gateway of ehps-hil: it listens to the CAN bus and republishes it over Eclipse
//! Zenoh under `ehps/<rig>/` (`sensors`, `command`, `controller`, `status/<node>`, `bus`, `raw`,
//! and the liveliness token `alive/gateway`), as JSON with units in the field names.
//!
//! What it does: translate frames ([`telemetry`], sans IO), build a Zenoh configuration that is
//! secure by default ([`zconfig`]), and run the bus-to-Zenoh loop with a bounded, dropping queue
//! so that Zenoh never slows the bus ([`gateway`]).
//!
//! What it does not do: send anything on the bus. Telemetry is read-only; nothing received over
//! Zenoh reaches the bus.

mod error;
pub mod gateway;
pub mod telemetry;
pub mod zconfig;

pub use error::GatewayError;
pub use gateway::{run_gateway, GatewayConfig, GatewayCounters};

/// The bus load (0..1) in a `bus` sample's JSON payload, if it carries one.
pub fn read_bus_load(payload: &[u8]) -> Option<f64> {
    serde_json::from_slice::<serde_json::Value>(payload).ok().and_then(|v| v["bus_load"].as_f64())
}
