//! What the master writes to the drive and how it watches it: `config/drive-cia402.toml`.

use serde::{Deserialize, Serialize};

use crate::cia402::OperationMode;
use crate::sdo::SdoWrite;
use crate::CanopenError;

/// 0x6007 abort connection option code: what the drive does when the connection is lost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConnectionLostAction {
    /// 0: no action.
    None,
    /// 1: fault signal (the drive goes to fault).
    #[default]
    Fault,
    /// 2: disable voltage command.
    DisableVoltage,
    /// 3: quick stop command.
    QuickStop,
}

impl ConnectionLostAction {
    /// The 0x6007 value.
    pub fn code(self) -> i16 {
        match self {
            Self::None => 0,
            Self::Fault => 1,
            Self::DisableVoltage => 2,
            Self::QuickStop => 3,
        }
    }
}

/// How `stop` takes the drive out of operation enabled.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopAction {
    /// Controlword 0x0007: transition 5 to switched on (the drive decelerates per 0x6084).
    #[default]
    DisableOperation,
    /// Controlword 0x0002: transition 11, the quick stop of 0x605A.
    QuickStop,
}

/// The NMT command `stop` ends with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NmtOnStop {
    /// NMT stop (0x02): only NMT and heartbeat remain.
    #[default]
    Stop,
    /// NMT enter pre-operational (0x80): SDO remains, PDOs stop.
    PreOperational,
}

/// One extra SDO download for a vendor object (as ros2_canopen's `sdo:` list), written in order
/// after the heartbeat, 0x6007, ramp and quick-stop writes and before the PDO remap and the mode,
/// so that a vendor object the mapping or the mode depends on is set first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraSdo {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The value; negative for signed objects.
    pub value: i64,
    /// Its size in bytes: 1, 2 or 4.
    pub size: u8,
}

impl ExtraSdo {
    /// The write, little-endian in `size` bytes; an error when the value does not fit.
    pub fn to_write(&self) -> Result<SdoWrite, CanopenError> {
        let bits = u32::from(self.size) * 8;
        if !matches!(self.size, 1 | 2 | 4) {
            return Err(CanopenError::Config(format!(
                "sdo 0x{:04X}:{:02X}: size {} must be 1, 2 or 4",
                self.index, self.sub, self.size
            )));
        }
        let (min, max) = (-(1i64 << (bits - 1)), (1i64 << bits) - 1);
        if !(min..=max).contains(&self.value) {
            return Err(CanopenError::Config(format!(
                "sdo 0x{:04X}:{:02X}: value {} does not fit {} bytes ({min}..={max})",
                self.index, self.sub, self.value, self.size
            )));
        }
        let data = self.value.to_le_bytes()[..usize::from(self.size)].to_vec();
        Ok(SdoWrite { index: self.index, sub: self.sub, data })
    }
}

/// Everything the CiA 402 master needs to know about its drive. Times in seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// The drive's node-id (not 1 or 2: this project's native 0x201, 0x701, 0x702 are node 1's
    /// RPDO1 and nodes 1's and 2's heartbeats).
    pub node_id: u8,
    /// The master's own node-id: its heartbeat COB-ID and the producer in the drive's 0x1016.
    pub master_node_id: u8,
    /// Mode of operation (0x6060).
    pub mode: OperationMode,
    /// Drive velocity units per rad/s (0x60FF, 0x606C); the default is 0.1 rpm per unit.
    pub velocity_units_per_rad_s: f64,
    /// The drive's heartbeat period, written to 0x1017.
    pub heartbeat_producer_s: f64,
    /// How long the drive waits for the master's heartbeat, written to 0x1016:01.
    pub heartbeat_timeout_s: f64,
    /// The master's own heartbeat period.
    pub master_heartbeat_s: f64,
    /// How long the master waits for the drive's heartbeat before it trips.
    pub drive_heartbeat_timeout_s: f64,
    /// What the drive does when it loses the master (0x6007).
    pub on_connection_lost: ConnectionLostAction,
    /// Profile acceleration 0x6083, drive units (per second: 0.1 rpm/s with the default
    /// velocity unit). The default, 10⁷ (≈ 1.05·10⁵ rad/s²), lets the drive follow the
    /// controller's command within a period: the controller limits the slew itself
    /// (`[safety] slew_max_rad_s2`), and a profile ramp slower than the loop would filter it.
    pub acceleration: u32,
    /// Profile deceleration 0x6084, drive units (as `acceleration`).
    pub deceleration: u32,
    /// Quick stop option code 0x605A (2: quick stop ramp, then switch on disabled).
    pub quick_stop_option: i16,
    /// How long each SDO response may take.
    pub sdo_timeout_s: f64,
    /// SDO transfers repeated after a timeout (not after an abort by the drive).
    pub sdo_retries: u32,
    /// How long the master waits for the drive's boot-up.
    pub boot_timeout_s: f64,
    /// How long each CiA 402 transition may take.
    pub transition_timeout_s: f64,
    /// Transitions repeated after a timeout.
    pub transition_retries: u32,
    /// How `stop` leaves operation enabled.
    pub stop: StopAction,
    /// The NMT command `stop` ends with.
    pub nmt_on_stop: NmtOnStop,
    /// The RPDO (1..=4) that carries controlword and target velocity.
    pub rpdo: u8,
    /// The TPDO (1..=4) that carries statusword and velocity actual value.
    pub tpdo: u8,
    /// Start with NMT reset communication and wait for the boot-up.
    pub reset_communication_at_start: bool,
    /// Extra SDO downloads, in order, after the heartbeat, 0x6007, ramp and quick-stop writes
    /// and before the PDO remap and the mode.
    pub sdo: Vec<ExtraSdo>,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            node_id: 4,
            master_node_id: 100,
            mode: OperationMode::ProfileVelocity,
            velocity_units_per_rad_s: 600.0 / std::f64::consts::TAU,
            heartbeat_producer_s: 0.1,
            heartbeat_timeout_s: 0.3,
            master_heartbeat_s: 0.1,
            drive_heartbeat_timeout_s: 0.3,
            on_connection_lost: ConnectionLostAction::Fault,
            acceleration: 10_000_000,
            deceleration: 10_000_000,
            quick_stop_option: 2,
            sdo_timeout_s: 0.5,
            sdo_retries: 2,
            boot_timeout_s: 5.0,
            transition_timeout_s: 0.5,
            transition_retries: 3,
            stop: StopAction::DisableOperation,
            nmt_on_stop: NmtOnStop::Stop,
            rpdo: 1,
            tpdo: 1,
            reset_communication_at_start: true,
            sdo: Vec::new(),
        }
    }
}

/// Longest time a drive configuration may give (a timeout or a heartbeat period), s.
pub const MAX_TIME_S: f64 = 3600.0;

/// Seconds to whole microseconds (validated times are positive and finite).
pub(crate) fn us(s: f64) -> u64 {
    (s * 1e6).round() as u64
}

/// Seconds to whole milliseconds, as 0x1016/0x1017 carry them.
pub(crate) fn ms(s: f64) -> u64 {
    (s * 1e3).round() as u64
}

impl DriveConfig {
    /// Checks every rule the master relies on; the message names the key.
    pub fn validate(&self) -> Result<(), CanopenError> {
        let err = |m: String| Err(CanopenError::Config(m));
        for (key, id) in [("node_id", self.node_id), ("master_node_id", self.master_node_id)] {
            if !(1..=127).contains(&id) {
                return err(format!("{key} = {id} is outside 1..=127"));
            }
        }
        if self.node_id == self.master_node_id {
            return err(format!(
                "node_id and master_node_id are both {}: their heartbeats would collide",
                self.node_id
            ));
        }
        if !(self.velocity_units_per_rad_s.is_finite() && self.velocity_units_per_rad_s > 0.0) {
            return err(format!(
                "velocity_units_per_rad_s = {} must be finite and > 0",
                ehps_protocol::number::Readable(self.velocity_units_per_rad_s)
            ));
        }
        for (key, s) in [
            ("heartbeat_producer_s", self.heartbeat_producer_s),
            ("heartbeat_timeout_s", self.heartbeat_timeout_s),
            ("master_heartbeat_s", self.master_heartbeat_s),
            ("drive_heartbeat_timeout_s", self.drive_heartbeat_timeout_s),
            ("sdo_timeout_s", self.sdo_timeout_s),
            ("boot_timeout_s", self.boot_timeout_s),
            ("transition_timeout_s", self.transition_timeout_s),
        ] {
            // at most an hour, as the node configurations' periods: a deadline is now + this in
            // µs, and 1e14 s saturated to u64::MAX and wrapped, a timeout at once
            if !(s.is_finite() && s > 0.0 && s <= MAX_TIME_S) {
                return err(format!(
                    "{key} = {} must be a time in (0, {MAX_TIME_S}] s",
                    ehps_protocol::number::Readable(s)
                ));
            }
        }
        // 0x1017 and the time field of 0x1016:01 are UNSIGNED16 milliseconds; 0 would disable them.
        for (key, s) in
            [("heartbeat_producer_s", self.heartbeat_producer_s), ("heartbeat_timeout_s", self.heartbeat_timeout_s)]
        {
            if !(1..=65_535).contains(&ms(s)) {
                return err(format!("{key} = {s} s is {} ms, outside the 1..=65535 ms of 0x1016/0x1017", ms(s)));
            }
        }
        if self.heartbeat_timeout_s <= self.master_heartbeat_s {
            return err(format!(
                "heartbeat_timeout_s = {} must exceed master_heartbeat_s = {}: the drive would time out between two heartbeats",
                self.heartbeat_timeout_s, self.master_heartbeat_s
            ));
        }
        if self.drive_heartbeat_timeout_s <= self.heartbeat_producer_s {
            return err(format!(
                "drive_heartbeat_timeout_s = {} must exceed heartbeat_producer_s = {}: the master would trip between two heartbeats",
                self.drive_heartbeat_timeout_s, self.heartbeat_producer_s
            ));
        }
        if !(0..=8).contains(&self.quick_stop_option) {
            return err(format!("quick_stop_option = {} is outside CiA 402's 0..=8", self.quick_stop_option));
        }
        for (key, n) in [("rpdo", self.rpdo), ("tpdo", self.tpdo)] {
            if !(1..=4).contains(&n) {
                return err(format!("{key} = {n} is outside 1..=4"));
            }
        }
        for extra in &self.sdo {
            extra.to_write()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bundled_file_is_the_defaults() {
        let text = include_str!("../../config/drive-cia402.toml");
        let parsed: DriveConfig = toml::from_str(text).unwrap();
        assert_eq!(parsed, DriveConfig::default());
        let listed: toml::Table = toml::from_str(text).unwrap();
        let all = toml::Table::try_from(DriveConfig::default()).unwrap();
        let mut listed_keys: Vec<&String> = listed.keys().collect();
        let mut all_keys: Vec<&String> = all.keys().collect();
        listed_keys.sort();
        all_keys.sort();
        assert_eq!(listed_keys, all_keys);
        DriveConfig::default().validate().unwrap();
    }

    #[test]
    fn the_default_scale_is_a_tenth_of_an_rpm() {
        let c = DriveConfig::default();
        assert!((c.velocity_units_per_rad_s - 95.492_965_855_137_2).abs() < 1e-12);
        // 1 rpm = 2π/60 rad/s = 10 units.
        assert!((c.velocity_units_per_rad_s * std::f64::consts::TAU / 60.0 - 10.0).abs() < 1e-12);
    }

    #[test]
    fn invalid_configurations_name_the_key() {
        let bad = |f: fn(&mut DriveConfig)| {
            let mut c = DriveConfig::default();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert_eq!(bad(|c| c.node_id = 0), "drive configuration: node_id = 0 is outside 1..=127");
        assert!(bad(|c| c.master_node_id = 4).contains("node_id and master_node_id are both 4"));
        assert!(bad(|c| c.velocity_units_per_rad_s = f64::NAN).contains("velocity_units_per_rad_s = NaN"));
        assert!(bad(|c| c.velocity_units_per_rad_s = 0.0).contains("velocity_units_per_rad_s = 0"));
        assert!(bad(|c| c.sdo_timeout_s = -1.0).contains("sdo_timeout_s = -1 must be a time in (0, 3600] s"));
        assert!(bad(|c| c.boot_timeout_s = 1e14).contains("boot_timeout_s = 1e14 must be a time"));
        assert!(bad(|c| c.boot_timeout_s = f64::INFINITY).contains("boot_timeout_s = inf"));
        assert!(
            bad(|c| c.heartbeat_timeout_s = 0.1).contains("heartbeat_timeout_s = 0.1 must exceed master_heartbeat_s")
        );
        assert!(bad(|c| c.drive_heartbeat_timeout_s = 0.05).contains("must exceed heartbeat_producer_s"));
        assert!(bad(|c| c.heartbeat_producer_s = 70.0).contains("outside the 1..=65535 ms"));
        assert!(bad(|c| c.heartbeat_producer_s = 0.0001).contains("heartbeat_producer_s = 0.0001 s is 0 ms"));
        assert!(bad(|c| c.tpdo = 5).contains("tpdo = 5 is outside 1..=4"));
        assert!(bad(|c| c.quick_stop_option = 9).contains("quick_stop_option = 9"));
        assert!(bad(|c| c.sdo = vec![ExtraSdo { index: 0x2000, sub: 1, value: 256, size: 1 }])
            .contains("sdo 0x2000:01: value 256 does not fit 1 bytes"));
        assert!(bad(|c| c.sdo = vec![ExtraSdo { index: 0x2000, sub: 1, value: 1, size: 3 }]).contains("size 3"));
    }

    #[test]
    fn extra_sdos_parse_and_encode_little_endian() {
        let c: DriveConfig = toml::from_str(
            "sdo = [ { index = 0x2001, sub = 0, value = -2, size = 2 }, { index = 0x2002, sub = 3, value = 0xDEADBEEF, size = 4 } ]",
        )
        .unwrap();
        let w: Vec<SdoWrite> = c.sdo.iter().map(|s| s.to_write().unwrap()).collect();
        assert_eq!(w[0], SdoWrite { index: 0x2001, sub: 0, data: vec![0xFE, 0xFF] });
        assert_eq!(w[1], SdoWrite { index: 0x2002, sub: 3, data: vec![0xEF, 0xBE, 0xAD, 0xDE] });
        assert!(toml::from_str::<DriveConfig>("nodeid = 3").is_err(), "unknown keys are refused");
        assert!(toml::from_str::<DriveConfig>("sdo = [ { index = 1, sub = 0, value = 1 } ]").is_err(), "size required");
        let c: DriveConfig =
            toml::from_str("mode = \"cyclic_sync_velocity\"\non_connection_lost = \"quick_stop\"").unwrap();
        assert_eq!((c.mode, c.on_connection_lost.code()), (OperationMode::CyclicSyncVelocity, 3));
    }
}
