//! The bus arguments every bus-facing binary flattens in, and opening the transport they describe.

use std::path::PathBuf;

use ehps_protocol::Node;

use crate::{
    run_node, AnyTransport, BusError, FaultConfig, FaultInjector, InProcessBus, Recorder, RunReport, SocketCan,
};

/// The transport stack the binaries use: recording around fault injection around the bus.
pub type RigTransport = Recorder<FaultInjector<AnyTransport>>;

/// Where the node talks and what is done to the traffic.
#[derive(Debug, Clone, clap::Args)]
pub struct BusArgs {
    /// CAN interface (`vcan0`, `can0`, …).
    #[arg(long, value_name = "IFACE")]
    pub bus: String,
    /// Record every frame sent and received, in candump's log format (`candump -L`).
    #[arg(long, value_name = "FILE.log")]
    pub record: Option<PathBuf>,
    /// Inject faults into what this node sends (TOML: drop, duplicate, corrupt, delay, delay_us, seed).
    #[arg(long, value_name = "FAULTS.toml")]
    pub faults: Option<PathBuf>,
}

impl BusArgs {
    /// Reads the fault configuration, if any; errors name the file and the problem.
    pub fn fault_config(&self) -> Result<FaultConfig, String> {
        let Some(path) = &self.faults else { return Ok(FaultConfig::default()) };
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read faults {}: {e}", path.display()))?;
        let config: FaultConfig = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        config.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(config)
    }

    /// Opens the SocketCAN interface with the recording and fault layers.
    pub fn open(&self, faults: FaultConfig) -> Result<RigTransport, BusError> {
        let bus = AnyTransport::SocketCan(SocketCan::open(&self.bus)?);
        Recorder::new(FaultInjector::new(bus, faults), self.record.as_deref())
    }

    /// What the bus-facing binaries do: opens the interface and runs `node` on a single-threaded
    /// runtime until the node is finished or SIGINT/SIGTERM, then writes out the recording. An
    /// interface that cannot be opened comes back as [`BusError::Open`].
    pub fn run_until_signal<N: Node>(&self, node: &mut N, faults: FaultConfig) -> Result<RunReport, BusError> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|source| BusError::Io { interface: self.bus.clone(), source })?;
        runtime.block_on(async {
            let mut transport = self.open(faults)?;
            tracing::info!(bus = %self.bus, "running");
            let report = run_node(node, &mut transport, shutdown_signal()).await?;
            transport.flush()?;
            Ok(report)
        })
    }

    /// The same stack on an in-process bus (one-process runs and tests).
    pub fn open_in_process(&self, bus: &InProcessBus, faults: FaultConfig) -> Result<RigTransport, BusError> {
        Recorder::new(FaultInjector::new(AnyTransport::InProcess(bus.endpoint()), faults), self.record.as_deref())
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
