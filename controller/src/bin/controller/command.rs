//! `controller command`: the operator's `RigCommand` on the bus (arm, disarm, reset), for the
//! controller and the plant emulator alike.

use ehps_bus::Transport;
use ehps_cli::usage;
use ehps_protocol::{CanIds, E2eSender, Message, RigCommand, RigCommandKind};

/// What to tell the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CommandArg {
    /// Arm: the controller arms once enough good Sensors frames have come.
    Arm,
    /// Disarm: back to disabled (a trip stays until reset).
    Disarm,
    /// Reset a latched trip (does not arm).
    Reset,
}

/// Arguments of `controller command`.
#[derive(Debug, clap::Args)]
pub struct CommandArgs {
    #[command(flatten)]
    bus: ehps_cli::bus::BusArgs,
    /// The command.
    #[arg(value_enum)]
    command: CommandArg,
    /// CAN identifiers (TOML, as the [ids] table of a node configuration).
    #[arg(long, value_name = "IDS.toml")]
    ids: Option<std::path::PathBuf>,
}

/// Sends the command twice, with consecutive E2E counters: each command is idempotent, and a
/// receiver takes a `RigCommand` whose counter differs from the last it took, so one of the two
/// is always taken even though every run of this tool starts its counter afresh.
pub fn run(args: &CommandArgs) -> anyhow::Result<()> {
    let ids: CanIds = ehps_cli::load_or_default(args.ids.as_deref(), "CAN ids", toml::from_str)?;
    ids.validate().map_err(usage)?;
    let command = match args.command {
        CommandArg::Arm => RigCommandKind::Arm,
        CommandArg::Disarm => RigCommandKind::Disarm,
        CommandArg::Reset => RigCommandKind::Reset,
    };
    let mut tx = E2eSender::new(ids);
    let message = Message::RigCommand(RigCommand { command });
    let frames = [tx.encode(&message)?, tx.encode(&message)?];
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(async {
        let mut transport = args.bus.open(true)?;
        for frame in &frames {
            transport.send(frame).await?;
        }
        transport.flush()?;
        anyhow::Ok(())
    })?;
    tracing::info!(bus = %args.bus.bus, "sent {:?}", args.command);
    Ok(())
}
