//! The Zenoh options every subcommand takes (`run`, `demo`, `dashboard`, `record`), and opening the
//! session with them before anything else starts, so that a port taken or a login refused ends the
//! command at once with exit code 2 and a message saying what to do.

use std::path::PathBuf;

use anyhow::Context;
use ehps_cli::usage;
use ehps_telemetry::zconfig::{Credentials, Fallback, ZenohOptions};

/// Where the Zenoh session listens and connects, and as whom.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// A Zenoh configuration file (json5, Zenoh's format: mode, TLS, credentials, …); replaces the
    /// default (peer, scouting off, listening on tcp/127.0.0.1:7447; a client of 127.0.0.1:7447
    /// for `dashboard` and `record`).
    #[arg(long, value_name = "FILE.json5")]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoint to listen on (repeatable); remote exposure is explicit: `--listen tcp/0.0.0.0:7447`.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint of a Zenoh router to connect to (repeatable); without `--listen`, the session is a
    /// client of it, e.g. `--connect tcp/127.0.0.1:7447` with `zenohd -c config/zenohd-lab.json5`.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Username for a router with access control (Zenoh's usrpwd authentication).
    #[arg(long, value_name = "USER", requires = "zenoh_password_file")]
    pub zenoh_user: Option<String>,
    /// File holding that user's password (its first line).
    #[arg(long, value_name = "FILE", requires = "zenoh_user")]
    pub zenoh_password_file: Option<PathBuf>,
}

impl ZenohArgs {
    /// The options, with the password read from its file.
    pub fn options(&self, fallback: Fallback) -> anyhow::Result<ZenohOptions> {
        let credentials = match (&self.zenoh_user, &self.zenoh_password_file) {
            (Some(user), Some(file)) => {
                let text = std::fs::read_to_string(file)
                    .with_context(|| format!("cannot read the password file {}", file.display()))
                    .map_err(|e| usage(format!("{e:#}")))?;
                let password = text.lines().next().unwrap_or_default().trim_end().to_string();
                if password.is_empty() {
                    return Err(usage(format!("the password file {} is empty", file.display())));
                }
                Some(Credentials { user: user.clone(), password })
            }
            _ => None,
        };
        Ok(ZenohOptions {
            config_file: self.zenoh_config.clone(),
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            credentials,
            fallback,
        })
    }

    /// The session's configuration, validated (a file that does not load is a usage error).
    pub fn config(&self, fallback: Fallback) -> anyhow::Result<zenoh::Config> {
        ehps_telemetry::zconfig::build(&self.options(fallback)?).map_err(usage)
    }

    /// Where the session will be reached, for banners: what it listens on, else what it connects to.
    pub fn banner(config: &zenoh::Config) -> String {
        let at = ehps_telemetry::zconfig::where_of(config);
        if at.listen.is_empty() {
            format!("{} of {}", at.mode, at.connect.join(", "))
        } else {
            at.listen.join(", ")
        }
    }
}

/// Opens the session (from outside any async runtime: call it before the command's runtime
/// starts); every failure is a usage error with the diagnosis of
/// [`ehps_telemetry::zconfig::diagnose`].
pub fn open(config: zenoh::Config) -> anyhow::Result<zenoh::Session> {
    ehps_telemetry::zconfig::open_blocking(config).map_err(usage)
}
