//! The Zenoh configuration: secure by default (peer mode, multicast and gossip scouting off,
//! listening on 127.0.0.1 only); remote exposure is explicit (`--listen tcp/0.0.0.0:7447`, or a
//! Zenoh json5 configuration file with TLS and access control).
//!
//! What it does not do: open a session, check that an endpoint is reachable, or write TLS and
//! access control itself (those come only with a configuration file).

use std::path::PathBuf;

use crate::GatewayError;

/// The default endpoint the gateway listens on.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Where the Zenoh session listens and connects.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZenohOptions {
    /// A Zenoh configuration file (json5, Zenoh's own format); replaces the secure default.
    pub config_file: Option<PathBuf>,
    /// Endpoints to listen on (replace the configuration's).
    pub listen: Vec<String>,
    /// Endpoints to connect to (replace the configuration's).
    pub connect: Vec<String>,
}

fn secure_default(listen: &[String]) -> String {
    serde_json::json!({
        "mode": "peer",
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "listen": { "endpoints": listen },
    })
    .to_string()
}

/// A Zenoh configuration in peer mode with scouting off that listens and connects exactly where
/// it is told (nothing, when both are empty): what the tests, examples and benchmarks use, on
/// 127.0.0.1.
pub fn loopback(listen: &[String], connect: &[String]) -> Result<zenoh::Config, GatewayError> {
    let mut config =
        zenoh::Config::from_json5(&secure_default(listen)).map_err(|e| GatewayError::Zenoh(e.to_string()))?;
    if !connect.is_empty() {
        let endpoints = serde_json::to_string(connect).map_err(|e| GatewayError::Zenoh(e.to_string()))?;
        config.insert_json5("connect/endpoints", &endpoints).map_err(|e| GatewayError::Zenoh(e.to_string()))?;
    }
    Ok(config)
}

/// Builds the session's configuration from the options.
pub fn build(options: &ZenohOptions) -> Result<zenoh::Config, GatewayError> {
    let Some(path) = &options.config_file else {
        let listen = if options.listen.is_empty() { vec![DEFAULT_LISTEN.to_string()] } else { options.listen.clone() };
        return loopback(&listen, &options.connect);
    };
    let mut config =
        zenoh::Config::from_file(path).map_err(|e| GatewayError::ZenohConfig(format!("{}: {e}", path.display())))?;
    for (key, endpoints) in [("listen/endpoints", &options.listen), ("connect/endpoints", &options.connect)] {
        if !endpoints.is_empty() {
            let list = serde_json::to_string(endpoints).map_err(|e| GatewayError::Zenoh(e.to_string()))?;
            config.insert_json5(key, &list).map_err(|e| GatewayError::ZenohConfig(format!("{key}: {e}")))?;
        }
    }
    Ok(config)
}
