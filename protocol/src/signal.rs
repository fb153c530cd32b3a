//! Signal layout and scaling: the one place that says where a signal sits in a frame and how its
//! raw bits map to a physical value. The typed messages, the DBC file and the range checks all read
//! these definitions.

use crate::ProtocolError;

/// How a signal's raw bits are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawKind {
    /// Unsigned integer.
    Unsigned,
    /// Two's-complement signed integer.
    Signed,
    /// IEEE 754 single precision (length 32, factor 1, offset 0).
    Float32,
}

/// One signal of a message: layout (Intel byte order), scaling and range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalSpec {
    /// Name as in the DBC file.
    pub name: &'static str,
    /// Position of the least significant bit, Intel (little-endian) numbering.
    pub start_bit: u8,
    /// Length in bits (1..=32).
    pub length: u8,
    /// How the raw bits are read.
    pub kind: RawKind,
    /// physical = raw · factor + offset.
    pub factor: f64,
    /// physical = raw · factor + offset.
    pub offset: f64,
    /// Lowest valid physical value.
    pub min: f64,
    /// Highest valid physical value.
    pub max: f64,
    /// Unit of the physical value.
    pub unit: &'static str,
    /// Human description, copied into the DBC as a comment.
    pub comment: &'static str,
    /// Named raw values (enumerations), copied into the DBC as a value table.
    pub values: &'static [(u64, &'static str)],
}

impl SignalSpec {
    /// `value` limited to the signal's range; NaN becomes 0 (which every signal's range holds).
    pub fn clamp(&self, value: f64) -> f64 {
        if value.is_nan() {
            0.0
        } else {
            value.clamp(self.min, self.max)
        }
    }

    fn mask(&self) -> u64 {
        if self.length >= 64 {
            u64::MAX
        } else {
            (1u64 << self.length) - 1
        }
    }

    /// Reads the raw bits of this signal from an 8-byte payload.
    pub fn read_raw(&self, data: &[u8; 8]) -> u64 {
        (u64::from_le_bytes(*data) >> self.start_bit) & self.mask()
    }

    /// Writes raw bits into an 8-byte payload, leaving the other bits as they are.
    pub fn write_raw(&self, data: &mut [u8; 8], raw: u64) {
        let mask = self.mask() << self.start_bit;
        let word = (u64::from_le_bytes(*data) & !mask) | ((raw << self.start_bit) & mask);
        *data = word.to_le_bytes();
    }

    /// The physical value of the raw bits, without a range check.
    pub fn raw_to_physical(&self, raw: u64) -> f64 {
        match self.kind {
            RawKind::Unsigned => raw as f64 * self.factor + self.offset,
            RawKind::Signed => {
                let shift = 64 - u32::from(self.length);
                let signed = ((raw << shift) as i64) >> shift;
                signed as f64 * self.factor + self.offset
            }
            RawKind::Float32 => f64::from(f32::from_bits(raw as u32)),
        }
    }

    fn out_of_range(&self, message: &'static str, value: f64) -> ProtocolError {
        ProtocolError::OutOfRange { message, signal: self.name, value, min: self.min, max: self.max }
    }

    /// Decodes this signal and checks it against its range.
    pub fn decode(&self, message: &'static str, data: &[u8; 8]) -> Result<f64, ProtocolError> {
        let value = self.raw_to_physical(self.read_raw(data));
        // Half a resolution step of slack: a value encoded exactly at a limit rounds either way.
        let slack = self.factor.abs() * 0.5;
        if !value.is_finite() || value < self.min - slack || value > self.max + slack {
            return Err(self.out_of_range(message, value));
        }
        Ok(value)
    }

    /// Encodes a physical value into the payload; fails for a non-finite value or one outside the
    /// signal's range (the caller saturates first if saturation is what it wants).
    pub fn encode(&self, message: &'static str, value: f64, data: &mut [u8; 8]) -> Result<(), ProtocolError> {
        let slack = self.factor.abs() * 0.5;
        if !value.is_finite() || value < self.min - slack || value > self.max + slack {
            return Err(self.out_of_range(message, if value.is_finite() { value } else { f64::NAN }));
        }
        let raw = match self.kind {
            RawKind::Float32 => u64::from((value as f32).to_bits()),
            RawKind::Unsigned | RawKind::Signed => {
                let steps = ((value - self.offset) / self.factor).round() as i64;
                // Two's complement truncated to the signal length; the range check above keeps
                // `steps` within what the length can hold (a unit test checks every signal).
                (steps as u64) & self.mask()
            }
        };
        self.write_raw(data, raw);
        Ok(())
    }

    /// The range that the raw bits can represent, in physical units.
    pub fn representable_range(&self) -> (f64, f64) {
        match self.kind {
            RawKind::Float32 => (f64::from(f32::MIN), f64::from(f32::MAX)),
            RawKind::Unsigned => (self.offset, self.mask() as f64 * self.factor + self.offset),
            RawKind::Signed => {
                let half = (1u64 << (self.length - 1)) as f64;
                (-half * self.factor + self.offset, (half - 1.0) * self.factor + self.offset)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: SignalSpec = SignalSpec {
        name: "S",
        start_bit: 12,
        length: 20,
        kind: RawKind::Signed,
        factor: 0.5,
        offset: 0.0,
        min: -100.0,
        max: 100.0,
        unit: "",
        comment: "",
        values: &[],
    };

    #[test]
    fn signed_round_trip_and_neighbours_untouched() {
        let mut data = [0xFFu8; 8];
        S.encode("M", -42.5, &mut data).expect("in range");
        assert_eq!(S.decode("M", &data), Ok(-42.5));
        // bits 0..12 and 32..64 stay set
        assert_eq!(data[0], 0xFF);
        assert_eq!(data[1] & 0x0F, 0x0F);
        assert_eq!(&data[4..], &[0xFF; 4]);
    }

    #[test]
    fn range_is_enforced_both_ways() {
        let mut data = [0u8; 8];
        assert!(matches!(S.encode("M", 100.5, &mut data), Err(ProtocolError::OutOfRange { .. })));
        assert!(matches!(S.encode("M", f64::NAN, &mut data), Err(ProtocolError::OutOfRange { .. })));
        S.write_raw(&mut data, 1000); // 500.0, representable but out of range
        assert!(matches!(S.decode("M", &data), Err(ProtocolError::OutOfRange { .. })));
    }
}
