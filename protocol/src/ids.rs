//! Which CAN identifier each message travels under: the DBC's defaults, or a configuration that
//! fits an existing bus (a real pump driver on `can0` may dictate its own IDs).

use serde::{Deserialize, Serialize};

use crate::frame::MAX_STANDARD_ID;
use crate::spec::MessageKind;
use crate::ProtocolError;

/// Identifier of every message; defaults are the DBC's.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanIds {
    /// `Sync`.
    pub sync: u16,
    /// `RigCommand`.
    pub rig_command: u16,
    /// `PumpCommand`.
    pub pump_command: u16,
    /// `Sensors`.
    pub sensors: u16,
    /// `ControllerDiag`.
    pub controller_diag: u16,
    /// `ControllerDiagOuterGains`.
    pub controller_diag_outer_gains: u16,
    /// `ControllerDiagInnerGains`.
    pub controller_diag_inner_gains: u16,
    /// `Status_Plant`.
    pub status_plant: u16,
    /// `Status_Controller`.
    pub status_controller: u16,
}

impl Default for CanIds {
    fn default() -> Self {
        let d = |k: MessageKind| k.spec().default_id;
        Self {
            sync: d(MessageKind::Sync),
            rig_command: d(MessageKind::RigCommand),
            pump_command: d(MessageKind::PumpCommand),
            sensors: d(MessageKind::Sensors),
            controller_diag: d(MessageKind::ControllerDiag),
            controller_diag_outer_gains: d(MessageKind::ControllerDiagOuterGains),
            controller_diag_inner_gains: d(MessageKind::ControllerDiagInnerGains),
            status_plant: d(MessageKind::StatusPlant),
            status_controller: d(MessageKind::StatusController),
        }
    }
}

impl CanIds {
    /// The identifier of a message kind.
    pub fn id_of(&self, kind: MessageKind) -> u16 {
        match kind {
            MessageKind::Sync => self.sync,
            MessageKind::RigCommand => self.rig_command,
            MessageKind::PumpCommand => self.pump_command,
            MessageKind::Sensors => self.sensors,
            MessageKind::ControllerDiag => self.controller_diag,
            MessageKind::ControllerDiagOuterGains => self.controller_diag_outer_gains,
            MessageKind::ControllerDiagInnerGains => self.controller_diag_inner_gains,
            MessageKind::StatusPlant => self.status_plant,
            MessageKind::StatusController => self.status_controller,
        }
    }

    /// The message kind configured under `id`, if any.
    pub fn kind_of(&self, id: u16) -> Option<MessageKind> {
        MessageKind::ALL.into_iter().find(|&k| self.id_of(k) == id)
    }

    /// Checks that every identifier fits in 11 bits and no two messages share one.
    pub fn validate(&self) -> Result<(), ProtocolError> {
        for (i, a) in MessageKind::ALL.iter().enumerate() {
            let id = self.id_of(*a);
            if id > MAX_STANDARD_ID {
                return Err(ProtocolError::InvalidId { id: u32::from(id) });
            }
            if let Some(b) = MessageKind::ALL[i + 1..].iter().find(|&&b| self.id_of(b) == id) {
                return Err(ProtocolError::DuplicateId { id, first: a.spec().name, second: b.spec().name });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_collisions_are_reported() {
        let ids = CanIds::default();
        assert_eq!(ids.validate(), Ok(()));
        assert_eq!(ids.kind_of(0x101), Some(MessageKind::Sensors));
        assert_eq!(ids.kind_of(0x0F0), Some(MessageKind::RigCommand));
        assert!(ids.rig_command < ids.pump_command, "the operator's command wins arbitration");
        assert_eq!(ids.kind_of(0x555), None);
        let clash = CanIds { sensors: 0x100, ..CanIds::default() };
        assert!(matches!(clash.validate(), Err(ProtocolError::DuplicateId { id: 0x100, .. })));
        let wide = CanIds { sync: 0x800, ..CanIds::default() };
        assert_eq!(wide.validate(), Err(ProtocolError::InvalidId { id: 0x800 }));
    }
}
