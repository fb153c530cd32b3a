//! Where a DBC signal sits in a classic CAN frame and how its raw bits map to a physical value.
//!
//! DBC numbering, which is easy to get wrong:
//!
//! - Intel (`@1`, little-endian): the start bit is the signal's least significant bit, bit `i` of
//!   byte `b` being number `8·b + i`; the signal runs towards higher numbers, so reading the
//!   8 bytes as one little-endian word, the signal is `(word >> start) & mask`.
//! - Motorola (`@0`, big-endian): the start bit is the signal's *most* significant bit in the
//!   same "sawtooth" numbering (byte 0 holds 7..0 left to right, byte 1 holds 15..8, ...); the
//!   signal runs from there towards the end of the byte, then on into the next byte's high bits.
//!   Reading the 8 bytes as one big-endian word, the MSB is at linear position
//!   `8·(start / 8) + 7 − start % 8` counted from the word's top, so the signal is
//!   `(word >> (64 − msb − length)) & mask`.
//!
//! Both come down to a shift and a mask on a 64-bit word, little- or big-endian.

use can_dbc::{ByteOrder, NumericValue, Signal, SignalExtendedValueType, ValueType};

/// How the raw bits are interpreted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Encoding {
    Unsigned,
    Signed,
    Float32,
    Float64,
}

/// One signal, ready to read and write.
#[derive(Debug, Clone)]
pub(crate) struct SignalLayout {
    pub name: String,
    big_endian: bool,
    /// Shift of the signal's LSB in the (little- or big-endian) 64-bit word.
    shift: u32,
    length: u32,
    pub encoding: Encoding,
    pub factor: f64,
    pub offset: f64,
    pub min: f64,
    pub max: f64,
    pub unit: String,
}

fn numeric(v: NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

impl SignalLayout {
    /// The layout of `signal` in a message of `message_bytes` (≤ 8) bytes; the error is the reason
    /// it cannot be read.
    pub fn new(signal: &Signal, extended: Option<SignalExtendedValueType>, message_bytes: u64) -> Result<Self, String> {
        let length = signal.size;
        if !(1..=64).contains(&length) {
            return Err(format!("length {length} bits is outside 1..=64"));
        }
        let encoding = match extended {
            Some(SignalExtendedValueType::IEEEfloat32Bit) => {
                if length != 32 {
                    return Err(format!("an IEEE float32 signal (SIG_VALTYPE_ 1) must be 32 bits, not {length}"));
                }
                Encoding::Float32
            }
            Some(SignalExtendedValueType::IEEEdouble64bit) => {
                if length != 64 {
                    return Err(format!("an IEEE float64 signal (SIG_VALTYPE_ 2) must be 64 bits, not {length}"));
                }
                Encoding::Float64
            }
            Some(SignalExtendedValueType::SignedOrUnsignedInteger) | None => match signal.value_type {
                ValueType::Signed => Encoding::Signed,
                ValueType::Unsigned => Encoding::Unsigned,
            },
        };
        if !signal.factor.is_finite() || signal.factor == 0.0 || !signal.offset.is_finite() {
            return Err(format!(
                "factor {} and offset {} must be finite, the factor not 0",
                signal.factor, signal.offset
            ));
        }
        let bits = message_bytes * 8;
        let start = signal.start_bit;
        let (big_endian, shift) = match signal.byte_order {
            ByteOrder::LittleEndian => {
                if start + length > bits {
                    return Err(format!(
                        "Intel start bit {start} + length {length} runs past the message's {message_bytes} bytes"
                    ));
                }
                (false, start as u32)
            }
            ByteOrder::BigEndian => {
                if start >= bits {
                    return Err(format!("Motorola start bit {start} is past the message's {message_bytes} bytes"));
                }
                let msb = (start / 8) * 8 + (7 - start % 8);
                if msb + length > bits {
                    return Err(format!(
                        "Motorola start bit {start} (MSB) with length {length} runs past the message's {message_bytes} bytes"
                    ));
                }
                (true, (64 - msb - length) as u32)
            }
        };
        Ok(Self {
            name: signal.name.clone(),
            big_endian,
            shift,
            length: length as u32,
            encoding,
            factor: signal.factor,
            offset: signal.offset,
            min: numeric(signal.min),
            max: numeric(signal.max),
            unit: signal.unit.trim().to_string(),
        })
    }

    fn mask(&self) -> u64 {
        if self.length >= 64 {
            u64::MAX
        } else {
            (1u64 << self.length) - 1
        }
    }

    fn word(&self, data: &[u8; 8]) -> u64 {
        if self.big_endian {
            u64::from_be_bytes(*data)
        } else {
            u64::from_le_bytes(*data)
        }
    }

    fn bytes(&self, word: u64) -> [u8; 8] {
        if self.big_endian {
            word.to_be_bytes()
        } else {
            word.to_le_bytes()
        }
    }

    /// The bits this signal covers, per byte (bit `i` of entry `b` is bit `i` of byte `b`).
    pub fn byte_masks(&self) -> [u8; 8] {
        self.bytes(self.mask() << self.shift)
    }

    /// Whether the signal is a plain unsigned integer without scaling.
    pub fn is_raw_unsigned(&self) -> bool {
        self.encoding == Encoding::Unsigned && self.factor == 1.0 && self.offset == 0.0
    }

    /// The raw bits from a frame's data padded to 8 bytes.
    pub fn read_raw(&self, data: &[u8; 8]) -> u64 {
        (self.word(data) >> self.shift) & self.mask()
    }

    /// Writes raw bits, leaving the other bits as they are.
    pub fn write_raw(&self, data: &mut [u8; 8], raw: u64) {
        let mask = self.mask() << self.shift;
        let word = (self.word(data) & !mask) | ((raw << self.shift) & mask);
        *data = self.bytes(word);
    }

    /// raw · factor + offset, without a range check.
    pub fn physical(&self, raw: u64) -> f64 {
        let value = match self.encoding {
            Encoding::Unsigned => raw as f64,
            Encoding::Signed => {
                let shift = 64 - self.length;
                (((raw << shift) as i64) >> shift) as f64
            }
            Encoding::Float32 => f64::from(f32::from_bits(raw as u32)),
            Encoding::Float64 => f64::from_bits(raw),
        };
        value * self.factor + self.offset
    }

    /// Whether the DBC gives a range (`min < max`; `[0|0]` means none).
    pub fn has_range(&self) -> bool {
        self.min < self.max
    }

    /// Whether a decoded physical value is acceptable: finite and, when the DBC gives a range,
    /// within it up to half a resolution step (a value encoded exactly at a limit rounds either
    /// way), as `ehps_protocol::signal::SignalSpec::decode` checks.
    pub fn in_range(&self, value: f64) -> bool {
        if !value.is_finite() {
            return false;
        }
        if !self.has_range() {
            return true;
        }
        let slack = self.factor.abs() * 0.5;
        value >= self.min - slack && value <= self.max + slack
    }

    /// The raw bits closest to `physical`, saturated to the DBC range (when given) and to what
    /// the bits can carry; NaN counts as 0.
    pub fn raw_saturating(&self, physical: f64) -> u64 {
        let mut value = if physical.is_nan() { 0.0 } else { physical };
        if self.has_range() {
            value = value.clamp(self.min, self.max);
        }
        let steps = (value - self.offset) / self.factor;
        match self.encoding {
            Encoding::Float32 => {
                let v = if steps.is_nan() { 0.0 } else { steps.clamp(f64::from(f32::MIN), f64::from(f32::MAX)) };
                u64::from((v as f32).to_bits())
            }
            Encoding::Float64 => {
                let v = if steps.is_nan() { 0.0 } else { steps.clamp(f64::MIN, f64::MAX) };
                v.to_bits()
            }
            Encoding::Unsigned => {
                // float-to-int `as` saturates (and maps NaN to 0)
                let top = self.mask();
                let rounded = steps.round();
                if rounded >= top as f64 {
                    top
                } else {
                    rounded.max(0.0) as u64
                }
            }
            Encoding::Signed => {
                let half = 1i128 << (self.length - 1);
                let rounded = steps.round();
                let clamped = if rounded.is_nan() { 0 } else { (rounded as i128).clamp(-half, half - 1) };
                (clamped as i64 as u64) & self.mask()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_dbc::MultiplexIndicator;

    fn signal(start: u64, size: u64, order: ByteOrder, vt: ValueType) -> Signal {
        Signal {
            name: "S".into(),
            multiplexer_indicator: MultiplexIndicator::Plain,
            start_bit: start,
            size,
            byte_order: order,
            value_type: vt,
            factor: 1.0,
            offset: 0.0,
            min: NumericValue::Uint(0),
            max: NumericValue::Uint(0),
            unit: String::new(),
            receivers: vec![],
        }
    }

    #[test]
    fn motorola_start_bit_is_the_msb_in_sawtooth_numbering() {
        // 16 bits, MSB at bit 7 of byte 2 (start 23): bytes 2 (high) and 3 (low)
        let s = SignalLayout::new(&signal(23, 16, ByteOrder::BigEndian, ValueType::Unsigned), None, 8).unwrap();
        let mut data = [0u8; 8];
        s.write_raw(&mut data, 0x04D2);
        assert_eq!(data, [0, 0, 0x04, 0xD2, 0, 0, 0, 0]);
        assert_eq!(s.read_raw(&data), 0x04D2);
        assert_eq!(s.byte_masks(), [0, 0, 0xFF, 0xFF, 0, 0, 0, 0]);
        // 12 bits from bit 3 of byte 1 (start 11): low nibble of byte 1, then all of byte 2
        let s = SignalLayout::new(&signal(11, 12, ByteOrder::BigEndian, ValueType::Unsigned), None, 3).unwrap();
        let mut data = [0xFFu8; 8];
        s.write_raw(&mut data, 0xABC);
        assert_eq!(&data[..3], &[0xFF, 0xFA, 0xBC]);
        assert!(SignalLayout::new(&signal(11, 13, ByteOrder::BigEndian, ValueType::Unsigned), None, 3).is_err());
    }

    #[test]
    fn intel_signals_cross_bytes_from_the_lsb() {
        let s = SignalLayout::new(&signal(12, 20, ByteOrder::LittleEndian, ValueType::Signed), None, 8).unwrap();
        let mut data = [0u8; 8];
        s.write_raw(&mut data, s.raw_saturating(-2.0));
        assert_eq!(s.physical(s.read_raw(&data)), -2.0);
        assert_eq!(data[1] & 0x0F, 0);
        assert_eq!(s.byte_masks(), [0, 0xF0, 0xFF, 0xFF, 0, 0, 0, 0]);
        assert!(SignalLayout::new(&signal(60, 5, ByteOrder::LittleEndian, ValueType::Signed), None, 8).is_err());
    }

    #[test]
    fn saturation_respects_range_and_width() {
        let mut sig = signal(0, 8, ByteOrder::LittleEndian, ValueType::Signed);
        let s = SignalLayout::new(&sig, None, 1).unwrap();
        assert_eq!(s.raw_saturating(1e9), 0x7F);
        assert_eq!(s.raw_saturating(-1e9), 0x80);
        assert_eq!(s.raw_saturating(f64::NAN), 0);
        sig.value_type = ValueType::Unsigned;
        sig.max = NumericValue::Uint(200);
        let s = SignalLayout::new(&sig, None, 1).unwrap();
        assert_eq!(s.raw_saturating(1e9), 200);
        assert_eq!(s.raw_saturating(-5.0), 0);
        let s = SignalLayout::new(&signal(0, 64, ByteOrder::LittleEndian, ValueType::Unsigned), None, 8).unwrap();
        assert_eq!(s.raw_saturating(f64::INFINITY), u64::MAX);
    }
}
