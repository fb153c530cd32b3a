//! The Zenoh configuration and opening the session: secure by default (multicast and gossip
//! scouting off, listening on 127.0.0.1 only); remote exposure is explicit (`--listen
//! tcp/0.0.0.0:7447`, or a Zenoh json5 configuration file with TLS and access control). With
//! `--connect` and no `--listen` the session is a *client* of a Zenoh router (`zenohd`, or
//! `config/zenohd-lab.json5` loaded by the `zenoh` crate's router mode), as each rig of a lab is.
//!
//! [`open`] fails at once and says what to fix: a port already taken, a router that does not
//! answer, a router that refuses the login. Zenoh itself reports a refused login only as "Unable
//! to connect to any of [...]" (see `../shared/field-notes.md`), so when a router is reachable
//! over TCP but the session is refused, the error says *authentication*.
//!
//! What it does not do: write TLS and access control itself (those come only with a configuration
//! file), or retry: a session that cannot be opened is a usage error of the command.

use std::path::PathBuf;
use std::time::Duration;

use crate::GatewayError;

/// The default endpoint the gateway listens on (and the dashboard and recorder connect to).
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Where the Zenoh session listens and connects, and as whom.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZenohOptions {
    /// A Zenoh configuration file (json5, Zenoh's own format); replaces the secure default.
    pub config_file: Option<PathBuf>,
    /// Endpoints to listen on (replace the configuration's).
    pub listen: Vec<String>,
    /// Endpoints to connect to (replace the configuration's). Without `listen` and without a
    /// configuration file, the session is a client of these.
    pub connect: Vec<String>,
    /// Username and password for a router with `transport/auth/usrpwd` (replace the file's).
    pub credentials: Option<Credentials>,
    /// Without a configuration file, `listen` or `connect`: what the session does.
    pub fallback: Fallback,
}

/// A username and its password (Zenoh's `usrpwd` authentication).
#[derive(Clone, PartialEq)]
pub struct Credentials {
    /// The username, as in the router's dictionary file.
    pub user: String,
    /// The password.
    pub password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials").field("user", &self.user).field("password", &"<hidden>").finish()
    }
}

/// What a session does when it is told neither where to listen nor where to connect.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Fallback {
    /// Listen on [`DEFAULT_LISTEN`] in peer mode (the gateway and the demo).
    #[default]
    Listen,
    /// Connect to [`DEFAULT_LISTEN`] as a client (the dashboard and the recorder, which watch a
    /// gateway or a router).
    Connect,
}

fn zerr(e: impl std::fmt::Display) -> GatewayError {
    GatewayError::ZenohConfig(crate::zenoh_words(e))
}

fn secure_default(mode: &str, listen: &[String]) -> String {
    serde_json::json!({
        "mode": mode,
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "listen": { "endpoints": listen },
    })
    .to_string()
}

fn insert_list(config: &mut zenoh::Config, key: &str, list: &[String]) -> Result<(), GatewayError> {
    let json = serde_json::to_string(list).map_err(zerr)?;
    config.insert_json5(key, &json).map_err(|e| zerr(format!("{key}: {e}")))
}

/// A Zenoh configuration in peer mode with scouting off that listens and connects exactly where
/// it is told (nothing, when both are empty): what the tests, examples and benchmarks use, on
/// 127.0.0.1.
pub fn loopback(listen: &[String], connect: &[String]) -> Result<zenoh::Config, GatewayError> {
    let mut config = zenoh::Config::from_json5(&secure_default("peer", listen)).map_err(zerr)?;
    if !connect.is_empty() {
        insert_list(&mut config, "connect/endpoints", connect)?;
    }
    Ok(config)
}

/// A client of the routers at `connect`, scouting off, listening nowhere, optionally logging in:
/// what a rig or a viewer of a lab is.
pub fn client(connect: &[String], credentials: Option<&Credentials>) -> Result<zenoh::Config, GatewayError> {
    let mut config = zenoh::Config::from_json5(&secure_default("client", &[])).map_err(zerr)?;
    insert_list(&mut config, "connect/endpoints", connect)?;
    if let Some(c) = credentials {
        set_credentials(&mut config, c)?;
    }
    Ok(config)
}

fn set_credentials(config: &mut zenoh::Config, c: &Credentials) -> Result<(), GatewayError> {
    for (key, value) in [("transport/auth/usrpwd/user", &c.user), ("transport/auth/usrpwd/password", &c.password)] {
        let json = serde_json::to_string(value).map_err(zerr)?;
        config.insert_json5(key, &json).map_err(|e| zerr(format!("{key}: {e}")))?;
    }
    Ok(())
}

/// Builds the session's configuration from the options.
pub fn build(options: &ZenohOptions) -> Result<zenoh::Config, GatewayError> {
    let mut config = match &options.config_file {
        Some(path) => {
            let mut config = zenoh::Config::from_file(path).map_err(|e| zerr(format!("{}: {e}", path.display())))?;
            for (key, endpoints) in [("listen/endpoints", &options.listen), ("connect/endpoints", &options.connect)] {
                if !endpoints.is_empty() {
                    insert_list(&mut config, key, endpoints)?;
                }
            }
            config
        }
        None if !options.connect.is_empty() && options.listen.is_empty() => client(&options.connect, None)?,
        None if options.connect.is_empty() && options.listen.is_empty() && options.fallback == Fallback::Connect => {
            client(&[DEFAULT_LISTEN.to_string()], None)?
        }
        None => {
            let listen =
                if options.listen.is_empty() { vec![DEFAULT_LISTEN.to_string()] } else { options.listen.clone() };
            loopback(&listen, &options.connect)?
        }
    };
    if let Some(c) = &options.credentials {
        set_credentials(&mut config, c)?;
    }
    Ok(config)
}

/// The session's mode and endpoints as the configuration holds them (for banners and errors).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Where {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints it listens on.
    pub listen: Vec<String>,
    /// Endpoints it connects to.
    pub connect: Vec<String>,
    /// A username is configured.
    pub has_user: bool,
}

/// Reads [`Where`] back from a configuration.
pub fn where_of(config: &zenoh::Config) -> Where {
    let list = |key: &str| -> Vec<String> {
        config.get_json(key).ok().and_then(|j| serde_json::from_str(&j).ok()).unwrap_or_default()
    };
    let mode: Option<String> = config.get_json("mode").ok().and_then(|j| serde_json::from_str(&j).ok());
    let user: Option<String> =
        config.get_json("transport/auth/usrpwd/user").ok().and_then(|j| serde_json::from_str(&j).ok());
    Where {
        mode: mode.unwrap_or_else(|| "peer".into()),
        listen: list("listen/endpoints"),
        connect: list("connect/endpoints"),
        has_user: user.is_some_and(|u| !u.is_empty()),
    }
}

/// `host:port` of a `tcp/…` or `tls/…` endpoint (without its `#…` or `?…` parts).
fn socket_of(endpoint: &str) -> Option<String> {
    let rest = endpoint.strip_prefix("tcp/").or_else(|| endpoint.strip_prefix("tls/"))?;
    Some(rest.split(['#', '?']).next().unwrap_or(rest).to_string())
}

fn answers_tcp(endpoint: &str) -> bool {
    use std::net::ToSocketAddrs;
    let Some(addr) = socket_of(endpoint) else { return false };
    let Ok(addrs) = addr.to_socket_addrs() else { return false };
    addrs.into_iter().any(|a| std::net::TcpStream::connect_timeout(&a, Duration::from_millis(500)).is_ok())
}

/// Turns Zenoh's error on open into one that says what to do.
pub fn diagnose(at: &Where, error: &str) -> GatewayError {
    let error = &crate::zenoh_words(error);
    let lower = error.to_lowercase();
    let endpoint = || at.listen.iter().find(|e| error.contains(e.as_str())).or(at.listen.first()).cloned();
    if lower.contains("address already in use") {
        return GatewayError::ListenTaken { endpoint: endpoint().unwrap_or_default(), detail: error.to_string() };
    }
    if lower.contains("listener") || lower.contains("bind") {
        return GatewayError::Zenoh(format!(
            "cannot listen on {}: {error} (an address of this machine? e.g. --listen tcp/127.0.0.1:7447)",
            endpoint().unwrap_or_default()
        ));
    }
    if lower.contains("unable to connect") {
        if let Some(endpoint) = at.connect.iter().find(|e| answers_tcp(e)) {
            return GatewayError::Refused { endpoint: endpoint.clone(), had_credentials: at.has_user };
        }
        let endpoints =
            if at.connect.is_empty() { "the configuration's endpoints".to_string() } else { at.connect.join(", ") };
        return GatewayError::Unreachable { endpoints };
    }
    // Zenoh's own words seldom name the endpoint (an unparsable port is "invalid port value")
    let mut endpoints = Vec::new();
    if !at.listen.is_empty() {
        endpoints.push(format!("listening on {}", at.listen.join(", ")));
    }
    if !at.connect.is_empty() {
        endpoints.push(format!("connecting to {}", at.connect.join(", ")));
    }
    if endpoints.is_empty() {
        GatewayError::Zenoh(format!("opening the session: {error}"))
    } else {
        GatewayError::Zenoh(format!("opening the session ({}): {error}", endpoints.join("; ")))
    }
}

/// Opens the session, or says why it could not (see [`diagnose`]). A client whose router does not
/// answer fails after one try (Zenoh's client default), not after a retry loop.
pub async fn open(config: zenoh::Config) -> Result<zenoh::Session, GatewayError> {
    let at = where_of(&config);
    zenoh::open(config).await.map_err(|e| diagnose(&at, &e.to_string()))
}

/// [`open`] for a caller outside any async runtime (a binary's `main`, before its runtime starts).
pub fn open_blocking(config: zenoh::Config) -> Result<zenoh::Session, GatewayError> {
    use zenoh::Wait;
    let at = where_of(&config);
    zenoh::open(config).wait().map_err(|e| diagnose(&at, &e.to_string()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn options(listen: &[&str], connect: &[&str], fallback: Fallback) -> ZenohOptions {
        ZenohOptions {
            listen: listen.iter().map(|s| s.to_string()).collect(),
            connect: connect.iter().map(|s| s.to_string()).collect(),
            fallback,
            ..ZenohOptions::default()
        }
    }

    #[test]
    fn connect_alone_makes_a_client_and_nothing_makes_the_fallback() {
        let w = where_of(&build(&options(&[], &["tcp/127.0.0.1:7500"], Fallback::Listen)).unwrap());
        assert_eq!(
            (w.mode.as_str(), w.listen.len(), w.connect.as_slice()),
            ("client", 0, &["tcp/127.0.0.1:7500".to_string()][..])
        );
        let w = where_of(&build(&options(&[], &[], Fallback::Listen)).unwrap());
        assert_eq!((w.mode.as_str(), w.listen.as_slice()), ("peer", &[DEFAULT_LISTEN.to_string()][..]));
        let w = where_of(&build(&options(&[], &[], Fallback::Connect)).unwrap());
        assert_eq!((w.mode.as_str(), w.connect.as_slice()), ("client", &[DEFAULT_LISTEN.to_string()][..]));
        let w = where_of(&build(&options(&["tcp/127.0.0.1:7501"], &["tcp/127.0.0.1:7500"], Fallback::Listen)).unwrap());
        assert_eq!((w.mode.as_str(), w.listen.len(), w.connect.len()), ("peer", 1, 1));
    }

    #[test]
    fn credentials_go_into_usrpwd() {
        let mut o = options(&[], &["tcp/127.0.0.1:7500"], Fallback::Listen);
        o.credentials = Some(Credentials { user: "rig1".into(), password: "s3cret".into() });
        let config = build(&o).unwrap();
        assert!(where_of(&config).has_user);
        assert_eq!(config.get_json("transport/auth/usrpwd/password").unwrap(), "\"s3cret\"");
        assert!(!format!("{:?}", o.credentials).contains("s3cret"), "the password is never printed");
    }

    #[test]
    fn a_bad_endpoint_is_told_in_zenoh_words() {
        let e = build(&options(&[], &["garbage"], Fallback::Listen)).unwrap_err().to_string();
        assert_eq!(
            e,
            "zenoh configuration: connect/endpoints: Endpoints must be of the form \
             <protocol>/<address>[?<metadata>][#<config>]: garbage (line 1, column 2)"
        );
    }

    #[test]
    fn errors_are_told_apart() {
        let at =
            Where { mode: "client".into(), listen: vec![], connect: vec!["tcp/127.0.0.1:1".into()], has_user: false };
        assert!(matches!(
            diagnose(&at, "Unable to connect to any of [tcp/127.0.0.1:1]"),
            GatewayError::Unreachable { .. }
        ));
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let ep = format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port());
        let at = Where { connect: vec![ep.clone()], ..at };
        let e = diagnose(&at, &format!("Unable to connect to any of [{ep}]! "));
        assert!(matches!(e, GatewayError::Refused { .. }), "{e}");
        assert!(e.to_string().contains("authentication"), "{e}");
        let at = Where { mode: "peer".into(), listen: vec![DEFAULT_LISTEN.into()], ..Where::default() };
        let e = diagnose(
            &at,
            "Can not create a new TCP listener bound to tcp/127.0.0.1:7447: Address already in use at \
             /root/.cargo/registry/src/x/zenoh-link-tcp-1.10.2/src/unicast.rs:338.",
        );
        assert!(e.to_string().contains("--connect"), "{e}");
        assert!(!e.to_string().contains(".rs:") && e.to_string().ends_with("Address already in use"), "{e}");
        let at = Where { listen: vec!["tcp/127.0.0.1:notaport".into()], ..at };
        let e =
            diagnose(&at, "invalid port value at /root/.cargo/registry/src/x/zenoh-link-commons-1.10.2/src/lib.rs:62.");
        assert_eq!(
            e.to_string(),
            "zenoh: opening the session (listening on tcp/127.0.0.1:notaport): invalid port value"
        );
    }
}
