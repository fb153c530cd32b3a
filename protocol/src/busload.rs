//! Worst-case bus load of the protocol's schedule, counting stuff bits.

use crate::spec::{self, MessageSpec};

/// Worst-case length in bits of a classic base-format (11-bit ID) data frame with `dlc` bytes,
/// including the 3-bit interframe space: 8n + 47 + ⌊(34 + 8n − 1)/4⌋ (stuff bits can occur in the
/// 34 + 8n bits from start of frame to the end of the CRC; Davis et al., 2007).
pub fn worst_case_frame_bits(dlc: u8) -> u32 {
    let n = 8 * u32::from(dlc);
    n + 47 + (34 + n - 1) / 4
}

/// Worst-case length in bits of a classic extended-format (29-bit ID) data frame with `dlc`
/// bytes, including the interframe space: 8n + 67 + ⌊(54 + 8n − 1)/4⌋ (20 more arbitration and
/// control bits than the base format, all of them stuffable).
pub fn worst_case_extended_frame_bits(dlc: u8) -> u32 {
    let n = 8 * u32::from(dlc);
    n + 67 + (54 + n - 1) / 4
}

/// Worst-case length in bits of `frame` as it is on the wire, base or extended format.
pub fn worst_case_bits(frame: &crate::CanFrame) -> u32 {
    if frame.is_extended() {
        worst_case_extended_frame_bits(frame.len())
    } else {
        worst_case_frame_bits(frame.len())
    }
}

/// How often each message is sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Control rate: `Sensors` and `PumpCommand` once each per period.
    pub control_rate_hz: f64,
    /// `Status` rate of each of the two nodes.
    pub status_rate_hz: f64,
    /// Rate of the three `ControllerDiag*` frames.
    pub diag_rate_hz: f64,
    /// `Sync` once per period (lock-step runs only, on a virtual bus).
    pub sync_every_period: bool,
    /// `RigCommand` frames per second: event-driven (cycle time 0), so 0 in the nominal schedule;
    /// an operator's command is one or two frames now and then.
    pub rig_command_rate_hz: f64,
}

impl Default for Schedule {
    fn default() -> Self {
        Self {
            control_rate_hz: 1000.0,
            status_rate_hz: 10.0,
            diag_rate_hz: 50.0,
            sync_every_period: false,
            rig_command_rate_hz: f64::from(spec::RIG_COMMAND.cycle_time_ms),
        }
    }
}

fn bits(m: &MessageSpec) -> f64 {
    f64::from(worst_case_frame_bits(m.dlc))
}

impl Schedule {
    /// Worst-case bits per second of the control loop alone (`Sensors` + `PumpCommand`, and
    /// `Sync` when sent every period).
    pub fn loop_bits_per_s(&self) -> f64 {
        let sync = if self.sync_every_period { bits(&spec::SYNC) } else { 0.0 };
        self.control_rate_hz * (bits(&spec::SENSORS) + bits(&spec::PUMP_COMMAND) + sync)
    }

    /// Worst-case bits per second of everything the schedule sends.
    pub fn total_bits_per_s(&self) -> f64 {
        self.loop_bits_per_s()
            + self.rig_command_rate_hz * bits(&spec::RIG_COMMAND)
            + self.status_rate_hz * (bits(&spec::STATUS_PLANT) + bits(&spec::STATUS_CONTROLLER))
            + self.diag_rate_hz
                * (bits(&spec::CONTROLLER_DIAG)
                    + bits(&spec::CONTROLLER_DIAG_OUTER)
                    + bits(&spec::CONTROLLER_DIAG_INNER))
    }

    /// Worst-case load of the control loop as a fraction of `bitrate` bit/s.
    pub fn loop_load(&self, bitrate: f64) -> f64 {
        self.loop_bits_per_s() / bitrate
    }

    /// Worst-case load of the whole schedule as a fraction of `bitrate` bit/s.
    pub fn total_load(&self, bitrate: f64) -> f64 {
        self.total_bits_per_s() / bitrate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lengths_match_the_published_worst_case() {
        // 8 bytes: 64 + 47 + 24 = 135 bits (the figure quoted for base-format frames).
        assert_eq!(worst_case_frame_bits(8), 135);
        // extended format: 160 bits for 8 bytes, 80 for none (Davis et al., 2007)
        assert_eq!(worst_case_extended_frame_bits(8), 160);
        assert_eq!(worst_case_extended_frame_bits(0), 80);
        let j1939 = crate::CanFrame::new_extended(0x18FE_F100, &[0; 8]).unwrap();
        assert_eq!(worst_case_bits(&j1939), 160);
        assert_eq!(worst_case_frame_bits(0), 55);
        assert_eq!(worst_case_frame_bits(5), 105);
        assert_eq!(worst_case_frame_bits(spec::RIG_COMMAND.dlc), 85);
    }

    #[test]
    fn the_loop_at_1_khz_stays_under_35_percent_of_1_mbit() {
        let s = Schedule::default();
        let loop_load = s.loop_load(1.0e6);
        assert!((loop_load - 0.240).abs() < 1e-9, "{loop_load}");
        assert!(s.total_load(1.0e6) < 0.35, "{}", s.total_load(1.0e6));
        // the figure the README quotes; RigCommand is event-driven and adds nothing nominal
        assert!((s.total_load(1.0e6) - 0.26215).abs() < 1e-9, "{}", s.total_load(1.0e6));
        assert_eq!(s.rig_command_rate_hz, 0.0);
        let busy = Schedule { rig_command_rate_hz: 10.0, ..s };
        assert!((busy.total_bits_per_s() - s.total_bits_per_s() - 850.0).abs() < 1e-9);
    }
}
