//! The bus arguments every bus-facing binary flattens in, opening the transport they describe, and
//! running a node on it until a signal.

use std::path::PathBuf;

use ehps_bus::{
    run_node, AnyTransport, BusError, FaultConfig, FaultInjector, FaultSide, Recorder, RunReport, SocketCan,
};
use ehps_protocol::Node;

use crate::usage;

/// The transport stack the binaries use: recording around fault injection around the bus.
pub type RigTransport = Recorder<FaultInjector<AnyTransport>>;

/// Where the node talks and what is done to the traffic.
#[derive(Debug, Clone, clap::Args)]
pub struct BusArgs {
    /// CAN interface (`vcan0`, `can0`, …).
    #[arg(long, value_name = "IFACE")]
    pub bus: String,
    /// Record every frame sent and received, in candump's log format (`candump -L`), as this
    /// node sent and received them: with `--faults`, sent frames before the injector and received
    /// ones after it (a capture of what the bus carried is `candump -L` on the interface).
    #[arg(long, value_name = "FILE.log")]
    pub record: Option<PathBuf>,
    /// Inject faults into the traffic (TOML: side = "send" or "receive", drop, duplicate, corrupt,
    /// delay, delay_us, seed; config/faults.toml lists them).
    #[arg(long, value_name = "FAULTS.toml")]
    pub faults: Option<PathBuf>,
}

impl BusArgs {
    /// Reads the fault configuration, if any; a file that cannot be read or is not valid is a
    /// usage error naming it.
    pub fn fault_config(&self) -> anyhow::Result<FaultConfig> {
        let config: FaultConfig = crate::load_or_default(self.faults.as_deref(), "faults", toml::from_str)?;
        let path = self.faults.as_deref().unwrap_or(std::path::Path::new("faults"));
        config.validate().map_err(|e| usage(format!("{}: {e}", path.display())))?;
        Ok(config)
    }

    /// Opens the SocketCAN interface with the recording and fault layers. An interface that
    /// cannot be opened, or a recording that cannot be created, is the user's to fix (exit code 2);
    /// so are send-side faults for a program that sends nothing (`sends_frames` false: the
    /// gateway), which would do nothing.
    pub fn open(&self, sends_frames: bool) -> anyhow::Result<RigTransport> {
        self.open_passing(sends_frames, &[])
    }

    /// The fault injection's settings, checked as [`Self::open_passing`] checks them (a program
    /// that sends nothing, `sends_frames` false, can have faults injected only into what it
    /// reads), without opening the interface.
    pub fn check_faults(&self, sends_frames: bool) -> anyhow::Result<FaultConfig> {
        let faults = self.fault_config()?;
        if !sends_frames && faults.any() && faults.side == FaultSide::Send {
            let file = self.faults.as_deref().map(|p| p.display().to_string()).unwrap_or_default();
            return Err(usage(format!(
                "{file}: this program sends nothing; set side = \"receive\" to inject faults into what it reads"
            )));
        }
        Ok(faults)
    }

    /// Refuses a `--record` file that exists and holds something other than a candump log: one of
    /// the user's own files (node settings, a DBC, a scenario; the command's inputs among them),
    /// which creating the recording would truncate. A log of an earlier run, or an empty file,
    /// is overwritten as before. Why: `--record config/plant-node.toml`, a completion slip, had
    /// emptied the file the run had just read its settings from.
    pub fn check_record_target(&self) -> anyhow::Result<()> {
        let Some(path) = self.record.as_deref() else { return Ok(()) };
        crate::check_replaceable("--record", path, "a candump log", begins_as_candump, "recording would overwrite it")
    }

    /// The same, passing on the extended frames with these 29-bit identifiers (the sensor map's
    /// messages); other extended frames are counted and dropped in the transport.
    pub fn open_passing(&self, sends_frames: bool, extended_ids: &[u32]) -> anyhow::Result<RigTransport> {
        let faults = self.check_faults(sends_frames)?;
        self.check_record_target()?;
        let mut socket = SocketCan::open(&self.bus).map_err(open_error)?;
        socket.pass_extended(extended_ids);
        let bus = AnyTransport::SocketCan(socket);
        Recorder::new(FaultInjector::new(bus, faults), self.record.as_deref()).map_err(|e| usage(e.to_string()))
    }

    /// What the bus-facing binaries do: opens the interface and runs `node` on a single-threaded
    /// runtime until the node is finished or SIGINT/SIGTERM, then writes out the recording. Every
    /// event the node reports goes to `on_event`.
    pub fn run_until_signal<N: Node>(
        &self,
        node: &mut N,
        on_event: impl FnMut(ehps_protocol::NodeEvent<N::Step>),
    ) -> anyhow::Result<RunReport> {
        self.run_until_signal_passing(node, on_event, &[])
    }

    /// The same, passing on the extended frames with these 29-bit identifiers (see
    /// [`BusArgs::open_passing`]).
    pub fn run_until_signal_passing<N: Node>(
        &self,
        node: &mut N,
        on_event: impl FnMut(ehps_protocol::NodeEvent<N::Step>),
        extended_ids: &[u32],
    ) -> anyhow::Result<RunReport> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|source| BusError::Io { interface: self.bus.clone(), source })?;
        runtime.block_on(async {
            let mut transport = self.open_passing(true, extended_ids)?;
            tracing::info!(bus = %self.bus, "running");
            let report = run_node(node, &mut transport, shutdown_signal(), on_event).await?;
            transport.flush()?;
            Ok(report)
        })
    }
}

/// Logs what a node reports, other than its steps: state changes, bus trouble, rejected frames.
pub fn log_event<S>(event: ehps_protocol::NodeEvent<S>) {
    use ehps_protocol::NodeEvent;
    match event {
        NodeEvent::Step(_) => {}
        NodeEvent::StateChanged { from, to } => tracing::info!("state {} -> {}", from.name(), to.name()),
        NodeEvent::BusTrouble { recovered: false } => tracing::warn!("bus trouble"),
        NodeEvent::BusTrouble { recovered: true } => tracing::info!("bus recovered"),
        NodeEvent::InvalidFrame(class) => tracing::debug!("frame rejected: {}", class.name()),
    }
}

/// A bus that cannot be opened is the user's to fix (exit code 2); other bus errors are failures.
pub fn open_error(e: BusError) -> anyhow::Error {
    match e {
        BusError::Open { .. } => usage(e.to_string()),
        e => e.into(),
    }
}

/// Completes on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => tracing::info!("SIGINT: stopping"),
        () = term => tracing::info!("SIGTERM: stopping"),
    }
}

/// Whether a file's first bytes are a candump log's: its first line that is not blank parses as
/// one (blank lines only count as a log, as an empty file does).
fn begins_as_candump(head: &[u8]) -> bool {
    let text = String::from_utf8_lossy(head);
    match text.lines().find(|l| !l.trim().is_empty()) {
        Some(line) => ehps_protocol::candump::parse_line(line.trim_end()).is_ok(),
        None => true,
    }
}

#[cfg(test)]
mod tests {
    /// What `--record` may overwrite: a candump log (after blank lines, with CRLF too) or blank
    /// lines only; not settings, nor an MCAP recording.
    #[test]
    fn a_candump_log_is_told_from_other_files() {
        use super::begins_as_candump;
        assert!(begins_as_candump(b"\n\n(1700000000.123456) vcan0 101#0011\n"));
        assert!(begins_as_candump(b"(1700000000.123456) vcan0 101#0011\r\n(1700000000.2) vcan0 102#\r\n"));
        assert!(begins_as_candump(b"\n  \n"));
        assert!(!begins_as_candump(b"rate_hz = 1000.0\n"));
        assert!(!begins_as_candump(b"\x89MCAP0\r\n\x01\x02"));
    }
}
