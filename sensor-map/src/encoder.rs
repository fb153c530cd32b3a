//! The sending end, for the plant emulator: [`Sensors`] in, the map's frames out.

use std::sync::Arc;

use ehps_protocol::e2e::{next_counter, p02_crc};
use ehps_protocol::{CanFrame, Sensors};

use crate::map::Compiled;
use crate::SensorMapError;

/// Encodes [`Sensors`] as the map's frames, with a running E2E counter per message.
#[derive(Debug, Clone)]
pub struct SensorEncoder {
    map: Arc<Compiled>,
    counters: Vec<u8>,
}

impl SensorEncoder {
    pub(crate) fn new(map: Arc<Compiled>) -> Self {
        let counters = vec![0; map.messages.len()];
        Self { map, counters }
    }

    /// Every counter back to 0.
    pub fn reset(&mut self) {
        self.counters.iter_mut().for_each(|c| *c = 0);
    }

    /// Appends one frame per message of the map to `out` (in [`crate::SensorMap::messages`]'
    /// order). Each role's SI value becomes physical = (SI − offset) / scale, saturated to the
    /// signal's DBC range (when `min < max`) and to what its bits carry (NaN as 0): an encoder
    /// never fails on a value. The message's other signals are 0; E2E counter (advanced per
    /// frame, from 0) and CRC are filled in when configured. Fails only if a frame cannot be
    /// built, which the map's checks prevent.
    pub fn encode(&mut self, sensors: &Sensors, out: &mut Vec<CanFrame>) -> Result<(), SensorMapError> {
        let values = [sensors.x_m, sensors.p1_pa, sensors.p2_pa];
        for (message, counter) in self.map.messages.iter().zip(self.counters.iter_mut()) {
            let mut data = [0u8; 8];
            for r in &message.roles {
                let physical = (values[r.role.index()] - r.offset) / r.scale;
                r.layout.write_raw(&mut data, r.layout.raw_saturating(physical));
            }
            let len = usize::from(message.info.size);
            if let Some(e2e) = &message.info.e2e {
                // the map checked that the counter signal is this nibble and the CRC this byte
                data[1] = (data[1] & 0xF0) | *counter;
                data[0] = p02_crc(&e2e.data_id_list, &data[..len]);
                *counter = next_counter(*counter);
            }
            let built = if message.info.extended {
                CanFrame::new_extended(message.info.id, &data[..len])
            } else {
                CanFrame::new(message.info.id, &data[..len])
            };
            out.push(built.map_err(|source| SensorMapError::Frame { message: message.info.name.to_string(), source })?);
        }
        Ok(())
    }
}
