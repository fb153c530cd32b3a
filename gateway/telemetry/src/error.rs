//! The gateway crate's one error type.

/// What can go wrong in the gateway.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// The Zenoh configuration file or an endpoint is not usable; the text says which.
    #[error("zenoh configuration: {0}")]
    ZenohConfig(String),
    /// Zenoh failed at run time (opening the session, declaring a publisher).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The bus failed for good.
    #[error(transparent)]
    Bus(#[from] ehps_bus::BusError),
    /// The translation's settings do not fit together (the sensor map, the drive configuration,
    /// an identifier read twice); the text says which.
    #[error("{0}")]
    Config(String),
    /// The rig name cannot be part of a key expression.
    #[error("rig name `{0}` must be a non-empty key chunk (letters, digits, '-', '_'; no '/', '*', '$', '?', '#')")]
    BadRig(String),
}
