//! PDO mapping (CiA 301 §7.4.8 and §7.5.2.35–38): entries, validation, packing of little-endian
//! integers into frame bytes, and the remap sequence that CANopenNode accepts.

use crate::sdo::{AbortCode, SdoWrite};
use crate::{cob, CanopenError};

/// One mapped object: the u32 form 0xIIIISSLL (index, sub-index, length in bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MappingEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length in bits.
    pub bits: u8,
}

impl MappingEntry {
    /// An entry.
    pub const fn new(index: u16, sub: u8, bits: u8) -> Self {
        Self { index, sub, bits }
    }

    /// The value written to a 0x16xx/0x1Axx sub-index.
    pub fn to_u32(self) -> u32 {
        (u32::from(self.index) << 16) | (u32::from(self.sub) << 8) | u32::from(self.bits)
    }

    /// The entry of a 0x16xx/0x1Axx value.
    pub fn from_u32(v: u32) -> Self {
        Self { index: (v >> 16) as u16, sub: (v >> 8) as u8, bits: v as u8 }
    }
}

/// Controlword 0x6040, 16 bits.
pub const CONTROLWORD: MappingEntry = MappingEntry::new(0x6040, 0, 16);
/// Statusword 0x6041, 16 bits.
pub const STATUSWORD: MappingEntry = MappingEntry::new(0x6041, 0, 16);
/// Target velocity 0x60FF, 32 bits.
pub const TARGET_VELOCITY: MappingEntry = MappingEntry::new(0x60FF, 0, 32);
/// Velocity actual value 0x606C, 32 bits.
pub const VELOCITY_ACTUAL: MappingEntry = MappingEntry::new(0x606C, 0, 32);

/// A validated mapping: at most 8 entries and 64 bits (one classic CAN frame), whole bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PdoMapping {
    entries: Vec<MappingEntry>,
}

impl PdoMapping {
    /// Validates the entries. Bit granularity is 8 (EDS `Granularity=8`): sub-byte entries and
    /// length 0 are refused with the code a device gives (0x06040041), more than 8 entries or 64
    /// bits with 0x06040042.
    pub fn new(entries: Vec<MappingEntry>) -> Result<Self, CanopenError> {
        if entries.len() > 8 {
            return Err(CanopenError::PdoMapping {
                reason: format!("{} entries, at most 8", entries.len()),
                code: AbortCode::PDO_LENGTH_EXCEEDED,
            });
        }
        if let Some(e) = entries.iter().find(|e| e.bits == 0 || e.bits % 8 != 0) {
            return Err(CanopenError::PdoMapping {
                reason: format!("0x{:04X}:{:02X} has {} bits, not whole bytes", e.index, e.sub, e.bits),
                code: AbortCode::NOT_MAPPABLE,
            });
        }
        let bits: u32 = entries.iter().map(|e| u32::from(e.bits)).sum();
        if bits > 64 {
            return Err(CanopenError::PdoMapping {
                reason: format!("{bits} bits, at most 64"),
                code: AbortCode::PDO_LENGTH_EXCEEDED,
            });
        }
        Ok(Self { entries })
    }

    /// The entries in frame order.
    pub fn entries(&self) -> &[MappingEntry] {
        &self.entries
    }

    /// The frame's data length.
    pub fn byte_len(&self) -> usize {
        self.entries.iter().map(|e| usize::from(e.bits / 8)).sum()
    }

    /// Packs raw values (two's complement for signed objects), one per entry, little-endian,
    /// into at most 8 bytes without allocating (a PDO goes out every period).
    pub fn pack(&self, values: &[u64]) -> Result<PdoData, CanopenError> {
        if values.len() != self.entries.len() {
            return Err(CanopenError::PdoLength { expected: self.entries.len(), got: values.len() });
        }
        let mut data = PdoData { bytes: [0; 8], len: 0 };
        for (e, &v) in self.entries.iter().zip(values) {
            let n = usize::from(e.bits / 8);
            if n < 8 && v >> e.bits != 0 {
                return Err(CanopenError::ValueTooWide { index: e.index, sub: e.sub, bits: e.bits, value: v });
            }
            let at = usize::from(data.len);
            // the mapping is at most 64 bits (checked at construction), so this fits
            data.bytes[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
            data.len += n as u8;
        }
        Ok(data)
    }

    /// Splits frame data into each entry's bytes; the data must be exactly as long as the mapping.
    pub fn split<'a>(&self, data: &'a [u8]) -> Result<Vec<&'a [u8]>, CanopenError> {
        if data.len() != self.byte_len() {
            return Err(CanopenError::PdoLength { expected: self.byte_len(), got: data.len() });
        }
        let mut at = 0;
        Ok(self
            .entries
            .iter()
            .map(|e| {
                let n = usize::from(e.bits / 8);
                at += n;
                &data[at - n..at]
            })
            .collect())
    }

    /// Unpacks frame data into raw values, one per entry (sign with [`sign_extend`]), without
    /// allocating.
    pub fn unpack(&self, data: &[u8]) -> Result<PdoValues, CanopenError> {
        if data.len() != self.byte_len() {
            return Err(CanopenError::PdoLength { expected: self.byte_len(), got: data.len() });
        }
        let mut values = PdoValues { values: [0; 8], len: 0 };
        let mut at = 0;
        for e in &self.entries {
            let n = usize::from(e.bits / 8);
            values.values[usize::from(values.len)] =
                data[at..at + n].iter().rev().fold(0u64, |acc, x| (acc << 8) | u64::from(*x));
            values.len += 1;
            at += n;
        }
        Ok(values)
    }
}

/// The data of one PDO: up to 8 bytes, held inline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoData {
    bytes: [u8; 8],
    len: u8,
}

impl std::ops::Deref for PdoData {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

/// The raw values of one PDO, one per mapped object (at most 8), held inline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoValues {
    values: [u64; 8],
    len: u8,
}

impl std::ops::Deref for PdoValues {
    type Target = [u64];
    fn deref(&self) -> &[u64] {
        &self.values[..usize::from(self.len)]
    }
}

/// A raw value of `bits` bits read as two's complement.
pub fn sign_extend(raw: u64, bits: u8) -> i64 {
    let shift = 64 - u32::from(bits.clamp(1, 64));
    ((raw << shift) as i64) >> shift
}

/// Which PDO, numbered 1..=4 as in the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PdoKind {
    /// Receive PDO `n` (master → drive): 0x1400 + n − 1, 0x1600 + n − 1.
    Rpdo(u8),
    /// Transmit PDO `n` (drive → master): 0x1800 + n − 1, 0x1A00 + n − 1.
    Tpdo(u8),
}

impl PdoKind {
    fn number(self) -> Result<u8, CanopenError> {
        let (Self::Rpdo(n) | Self::Tpdo(n)) = self;
        if (1..=4).contains(&n) {
            Ok(n)
        } else {
            Err(CanopenError::InvalidPdoNumber { number: n })
        }
    }

    /// The communication parameter object (0x1400.. or 0x1800..).
    pub fn comm_index(self) -> Result<u16, CanopenError> {
        let n = u16::from(self.number()?);
        Ok(match self {
            Self::Rpdo(_) => 0x1400 + n - 1,
            Self::Tpdo(_) => 0x1800 + n - 1,
        })
    }

    /// The mapping parameter object (0x1600.. or 0x1A00..).
    pub fn mapping_index(self) -> Result<u16, CanopenError> {
        Ok(self.comm_index()? + 0x200)
    }

    /// The predefined-connection-set COB-ID on `node_id`.
    pub fn default_cob_id(self, node_id: u8) -> Result<u32, CanopenError> {
        match self {
            Self::Rpdo(n) => cob::rpdo(n, node_id),
            Self::Tpdo(n) => cob::tpdo(n, node_id),
        }
    }
}

/// 0x14xx/0x18xx:01 bit 31: the PDO does not exist (is not valid).
pub const COB_ID_INVALID: u32 = 0x8000_0000;
/// 0x18xx:01 bit 30: no RTR allowed on this TPDO.
pub const COB_ID_NO_RTR: u32 = 0x4000_0000;
/// 0x14xx/0x18xx:01 bit 29: 29-bit identifier.
pub const COB_ID_EXTENDED: u32 = 0x2000_0000;

/// The writes that remap a PDO, in the order CANopenNode enforces (CiA 301 §7.4.8): invalidate
/// the PDO (bit 31 of :01, predefined COB-ID kept), clear the mapping count, write the entries,
/// set the count, set the transmission type (:02), validate the PDO. TPDOs are written with bit
/// 30 (no RTR): every device accepts it, while some refuse RTR-allowed.
pub fn remap_sequence(
    kind: PdoKind,
    node_id: u8,
    entries: &[MappingEntry],
    transmission_type: u8,
) -> Result<Vec<SdoWrite>, CanopenError> {
    cob::validate_node_id(node_id)?;
    let mapping = PdoMapping::new(entries.to_vec())?;
    let (comm, map) = (kind.comm_index()?, kind.mapping_index()?);
    let cob_id = kind.default_cob_id(node_id)? | if matches!(kind, PdoKind::Tpdo(_)) { COB_ID_NO_RTR } else { 0 };
    let mut writes = vec![SdoWrite::u32(comm, 1, cob_id | COB_ID_INVALID), SdoWrite::u8(map, 0, 0)];
    writes.extend(mapping.entries().iter().zip(1u8..).map(|(e, sub)| SdoWrite::u32(map, sub, e.to_u32())));
    writes.push(SdoWrite::u8(map, 0, mapping.entries().len() as u8));
    writes.push(SdoWrite::u8(comm, 2, transmission_type));
    writes.push(SdoWrite::u32(comm, 1, cob_id));
    Ok(writes)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn entries_have_the_iiiissll_form() {
        assert_eq!(CONTROLWORD.to_u32(), 0x6040_0010);
        assert_eq!(TARGET_VELOCITY.to_u32(), 0x60FF_0020);
        assert_eq!(MappingEntry::from_u32(0x606C_0020), VELOCITY_ACTUAL);
        assert_eq!(MappingEntry::from_u32(0x1018_0420), MappingEntry::new(0x1018, 4, 32));
    }

    #[test]
    fn golden_rpdo_and_tpdo_frames() {
        let rpdo = PdoMapping::new(vec![CONTROLWORD, TARGET_VELOCITY]).unwrap();
        // controlword 0x000F, target −9549 (−100 rad/s in 0.1 rpm)
        let data = rpdo.pack(&[0x000F, (-9549i32) as u32 as u64]).unwrap();
        assert_eq!(&*data, [0x0F, 0x00, 0xB3, 0xDA, 0xFF, 0xFF]);
        let tpdo = PdoMapping::new(vec![STATUSWORD, VELOCITY_ACTUAL]).unwrap();
        let raw = tpdo.unpack(&[0x27, 0x06, 0x4D, 0x25, 0x00, 0x00]).unwrap();
        assert_eq!(&*raw, [0x0627, 9549]);
        assert_eq!(sign_extend(0xFFFF_DAB3, 32), -9549);
        assert_eq!(sign_extend(0x7F, 8), 127);
        assert_eq!(sign_extend(0x80, 8), -128);
        assert!(matches!(tpdo.unpack(&[0; 5]), Err(CanopenError::PdoLength { expected: 6, got: 5 })));
        assert!(matches!(rpdo.pack(&[0x1_0000, 0]), Err(CanopenError::ValueTooWide { index: 0x6040, .. })));
    }

    #[test]
    fn mappings_beyond_a_frame_are_refused_with_the_devices_code() {
        let e = PdoMapping::new(vec![VELOCITY_ACTUAL; 3]).unwrap_err();
        assert!(matches!(e, CanopenError::PdoMapping { code: AbortCode::PDO_LENGTH_EXCEEDED, .. }));
        assert_eq!(
            e.to_string(),
            "PDO mapping: 96 bits, at most 64 (0x06040042 PDO length exceeded: the number and length of the objects to be mapped would exceed the PDO length)"
        );
        assert!(PdoMapping::new(vec![MappingEntry::new(0x6041, 0, 8); 9]).is_err());
        let e = PdoMapping::new(vec![MappingEntry::new(0x6041, 0, 12)]).unwrap_err();
        assert!(matches!(e, CanopenError::PdoMapping { code: AbortCode::NOT_MAPPABLE, .. }));
        assert_eq!(PdoMapping::new(vec![MappingEntry::new(0x6041, 0, 8); 8]).unwrap().byte_len(), 8);
    }

    #[test]
    fn the_remap_sequence_is_canopennodes() {
        let w = remap_sequence(PdoKind::Rpdo(1), 4, &[CONTROLWORD, TARGET_VELOCITY], 1).unwrap();
        let got: Vec<(u16, u8, Vec<u8>)> = w.into_iter().map(|w| (w.index, w.sub, w.data)).collect();
        assert_eq!(
            got,
            vec![
                (0x1400, 1, vec![0x04, 0x02, 0x00, 0x80]),
                (0x1600, 0, vec![0]),
                (0x1600, 1, vec![0x10, 0x00, 0x40, 0x60]),
                (0x1600, 2, vec![0x20, 0x00, 0xFF, 0x60]),
                (0x1600, 0, vec![2]),
                (0x1400, 2, vec![1]),
                (0x1400, 1, vec![0x04, 0x02, 0x00, 0x00]),
            ]
        );
        let w = remap_sequence(PdoKind::Tpdo(2), 4, &[STATUSWORD, VELOCITY_ACTUAL], 1).unwrap();
        assert_eq!((w[0].index, w[0].value()), (0x1801, 0xC000_0284));
        assert_eq!((w[1].index, w[2].index), (0x1A01, 0x1A01));
        assert_eq!((w[6].index, w[6].sub, w[6].value()), (0x1801, 1, 0x4000_0284));
        assert!(remap_sequence(PdoKind::Tpdo(5), 4, &[STATUSWORD], 1).is_err());
        assert!(remap_sequence(PdoKind::Tpdo(1), 0, &[STATUSWORD], 1).is_err());
    }

    proptest! {
        #[test]
        fn pack_then_unpack_is_the_identity(widths in proptest::collection::vec(prop_oneof![Just(8u8), Just(16), Just(32)], 1..=4), seed in any::<u64>()) {
            prop_assume!(widths.iter().map(|&b| u32::from(b)).sum::<u32>() <= 64);
            let entries: Vec<MappingEntry> = widths.iter().enumerate().map(|(i, &b)| MappingEntry::new(0x2000 + i as u16, 0, b)).collect();
            let m = PdoMapping::new(entries).unwrap();
            let values: Vec<u64> = widths.iter().enumerate().map(|(i, &b)| seed.rotate_left(i as u32 * 13) & ((1u64 << b) - 1)).collect();
            let data = m.pack(&values).unwrap();
            prop_assert_eq!(data.len(), m.byte_len());
            prop_assert_eq!(m.unpack(&data).unwrap().to_vec(), values);
        }
    }
}
