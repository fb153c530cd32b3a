//! The pump driver and the sensor frames, as both programs take them: `--drive native|cia402`,
//! `--drive-config DRIVE.toml`, `--sensor-map MAP.toml`.

use std::path::PathBuf;

use ehps_canopen::config::DriveConfig;
use ehps_sensor_map::SensorMap;

use crate::{load_or_default, usage};

/// Which pump driver is on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DriveKind {
    /// This project's `PumpCommand` and `Sensors` frames.
    Native,
    /// A CANopen CiA 402 drive in a velocity mode (the controller its master, the SYNC producer).
    Cia402,
}

/// The drive and sensor arguments, flattened into `controller run` and `plant-emulator run`.
#[derive(Debug, Clone, clap::Args)]
pub struct DriveArgs {
    /// The pump driver: `native` (this project's PumpCommand) or `cia402` (a CANopen CiA 402
    /// drive in profile or cyclic synchronous velocity mode).
    #[arg(long, value_enum, default_value_t = DriveKind::Native)]
    pub drive: DriveKind,
    /// CiA 402 drive settings (TOML: node_id, mode, velocity_units_per_rad_s, heartbeats, ramps,
    /// extra SDO writes; config/drive-cia402.toml lists every key at its default). Only with
    /// `--drive cia402`.
    #[arg(long, value_name = "DRIVE.toml")]
    pub drive_config: Option<PathBuf>,
    /// Which signals of the user's DBC are the position and the two chamber pressures (TOML:
    /// `dbc = "…"`, `[position]`, `[p1]`, `[p2]` with message and signal; see
    /// config/sensor-map-rig.toml); default the native `Sensors` frame. The plant emulator
    /// sends the user's frames only as the CANopen rig, with `--drive cia402`.
    #[arg(long, value_name = "MAP.toml")]
    pub sensor_map: Option<PathBuf>,
}

impl DriveArgs {
    /// The CiA 402 settings (`None` with `--drive native`), validated; a bad file or a
    /// `--drive-config` without `--drive cia402` is a usage error.
    pub fn drive_config(&self) -> anyhow::Result<Option<DriveConfig>> {
        match self.drive {
            DriveKind::Native => {
                if let Some(p) = &self.drive_config {
                    return Err(usage(format!(
                        "--drive-config {} is for a CiA 402 drive: add --drive cia402",
                        p.display()
                    )));
                }
                Ok(None)
            }
            DriveKind::Cia402 => {
                let config: DriveConfig =
                    load_or_default(self.drive_config.as_deref(), "drive configuration", toml::from_str)?;
                let origin = self
                    .drive_config
                    .as_ref()
                    .map_or("the default drive configuration".into(), |p| p.display().to_string());
                config.validate().map_err(|e| usage(format!("{origin}: {e}")))?;
                Ok(Some(config))
            }
        }
    }

    /// The user's sensor map, or `native` without `--sensor-map`; a map that does not load
    /// (unknown message or signal, a unit that does not convert, a DBC that does not parse) is a
    /// usage error naming the problem.
    pub fn sensor_map(&self, native: impl FnOnce() -> anyhow::Result<SensorMap>) -> anyhow::Result<SensorMap> {
        match &self.sensor_map {
            None => native(),
            Some(p) => SensorMap::load(p).map_err(|e| usage(format!("--sensor-map {}: {e}", p.display()))),
        }
    }
}
