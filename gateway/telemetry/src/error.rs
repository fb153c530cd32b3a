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
    /// The session could not listen where it was told: the port is taken (most often by another
    /// gateway or demo).
    #[error(
        "cannot listen on {endpoint}: the port is taken (another gateway or demo?). Listen elsewhere \
         (--listen tcp/127.0.0.1:7448) or join the one running there (--connect {endpoint}). Zenoh: {detail}"
    )]
    ListenTaken {
        /// The endpoint.
        endpoint: String,
        /// Zenoh's own words.
        detail: String,
    },
    /// A router answers at the endpoint but refused the session: with access control, a missing
    /// or wrong username or password (or a TLS setting the router does not accept).
    #[error(
        "the Zenoh router at {endpoint} refused the session: authentication failed ({}). Set \
         --zenoh-user and --zenoh-password-file, or transport/auth/usrpwd in --zenoh-config, to a \
         user of the router's dictionary (if the credentials are right: is it a Zenoh router, with \
         the same TLS settings?)",
        if *had_credentials { "the username or password was not accepted" } else { "no credentials were given" }
    )]
    Refused {
        /// The endpoint.
        endpoint: String,
        /// Whether a username was configured.
        had_credentials: bool,
    },
    /// Nothing answers at the endpoints to connect to.
    #[error(
        "no Zenoh router or gateway answers at {endpoints}: start one (zenohd -c config/zenohd-lab.json5, \
         or a gateway demo) or fix --connect"
    )]
    Unreachable {
        /// The endpoints, comma-separated.
        endpoints: String,
    },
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
