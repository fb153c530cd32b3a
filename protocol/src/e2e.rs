//! End-to-end protection in the manner of AUTOSAR E2E profile 11 (DataIDMode BOTH).
//!
//! Layout of a protected frame: byte 0 is the CRC, the low nibble of byte 1 the alive counter
//! (0..=14, wrapping), the rest the payload. The CRC is CRC-8 SAE J1850 (polynomial 0x1D, initial
//! value 0xFF, final XOR 0xFF, no reflection) computed over the message's 16-bit data ID, low byte
//! first, then the frame's bytes 1..len. The data ID never travels on the bus: a frame that ends up
//! under the wrong identifier fails its CRC.

/// Largest alive counter value; the counter wraps from 14 to 0 (profile 11 leaves 15 unused).
pub const COUNTER_MAX: u8 = 14;

const fn crc8_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x1D } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

static CRC8_TABLE: [u8; 256] = crc8_table();

/// Continues a CRC-8 SAE J1850 register over `bytes` (no final XOR).
fn crc8_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc = CRC8_TABLE[usize::from(crc ^ b)];
    }
    crc
}

/// CRC-8 SAE J1850 of `bytes` (init 0xFF, xorout 0xFF). Check value over "123456789": 0x4B.
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    crc8_update(0xFF, bytes) ^ 0xFF
}

/// The E2E CRC of a protected frame: over the data ID (low byte, high byte) and bytes 1..len.
pub fn e2e_crc(data_id: u16, frame_bytes: &[u8]) -> u8 {
    let [lo, hi] = data_id.to_le_bytes();
    let crc = crc8_update(0xFF, &[lo, hi]);
    let tail = frame_bytes.get(1..).unwrap_or(&[]);
    crc8_update(crc, tail) ^ 0xFF
}

/// The counter that follows `counter`.
pub fn next_counter(counter: u8) -> u8 {
    if counter >= COUNTER_MAX {
        0
    } else {
        counter + 1
    }
}

/// How far `now` is ahead of `previous` on the wrapping 0..=14 counter (0 = repeated).
pub fn counter_delta(previous: u8, now: u8) -> u8 {
    let modulus = COUNTER_MAX + 1;
    (now + modulus - previous % modulus) % modulus
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_catalogue_check_value() {
        // CRC-8/SAE-J1850 in the CRC catalogue: check = 0x4B, residue 0xC4.
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_sae_j1850(&[]), 0x00);
    }

    #[test]
    fn e2e_crc_depends_on_data_id_and_payload_only() {
        let frame = [0x00, 0x03, 0x10, 0x20];
        let with_other_crc_byte = [0xAB, 0x03, 0x10, 0x20];
        assert_eq!(e2e_crc(0x0101, &frame), e2e_crc(0x0101, &with_other_crc_byte));
        assert_ne!(e2e_crc(0x0101, &frame), e2e_crc(0x0100, &frame));
        // the data ID is fed low byte first, then the payload: same as the plain CRC of the bytes
        assert_eq!(e2e_crc(0x0201, &frame), crc8_sae_j1850(&[0x01, 0x02, 0x03, 0x10, 0x20]));
    }

    #[test]
    fn counter_wraps_at_fourteen() {
        assert_eq!(next_counter(13), 14);
        assert_eq!(next_counter(14), 0);
        assert_eq!(counter_delta(14, 0), 1);
        assert_eq!(counter_delta(5, 5), 0);
        assert_eq!(counter_delta(3, 6), 3);
        assert_eq!(counter_delta(12, 2), 5);
    }
}
