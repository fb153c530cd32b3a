//! End-to-end protection as AUTOSAR E2E profile 2 computes it (`E2E_P02Protect`/`E2E_P02Check`).
//!
//! Layout of a protected frame: byte 0 is the CRC, the low nibble of byte 1 the counter (0..=15,
//! wrapping), the rest the payload. The CRC is CRC-8H2F (polynomial 0x2F, initial value 0xFF,
//! final XOR 0xFF, no reflection) over the frame's bytes 1..len and then one data ID byte,
//! `DataIDList[Counter]`: each protected message has its own list of 16 data IDs
//! ([`crate::spec::MessageSpec::e2e_data_id_list`]). The data ID never travels on the bus: a frame
//! that ends up under the wrong identifier, or whose counter nibble was corrupted, fails its CRC.
//!
//! The sequence check on top (repeated counter, lost frames, wrong sequence) is
//! [`crate::E2eReceiver`]'s.

/// Largest counter value; the counter wraps from 15 to 0 (profile 2 uses all 16 values).
pub const COUNTER_MAX: u8 = 15;

/// Number of counter values, and of entries in a data ID list.
pub const COUNTER_MODULUS: usize = 16;

/// A message's data IDs, indexed by the counter (AUTOSAR's `DataIDList`).
pub type DataIdList = [u8; COUNTER_MODULUS];

/// The CRC-8H2F generator polynomial (AUTOSAR's `Crc_CalculateCRC8H2F`), normal form.
pub const CRC8H2F_POLY: u8 = 0x2F;

const fn crc8_table(poly: u8) -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ poly } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

static CRC8H2F_TABLE: [u8; 256] = crc8_table(CRC8H2F_POLY);

/// Continues a CRC-8H2F register over `bytes` (no final XOR).
fn crc8h2f_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc = CRC8H2F_TABLE[usize::from(crc ^ b)];
    }
    crc
}

/// CRC-8H2F of `bytes` (init 0xFF, xorout 0xFF). Check value over "123456789": 0xDF.
pub fn crc8_h2f(bytes: &[u8]) -> u8 {
    crc8h2f_update(0xFF, bytes) ^ 0xFF
}

/// The counter in the low nibble of byte 1 (0 for a frame shorter than 2 bytes).
pub fn counter_of(frame_bytes: &[u8]) -> u8 {
    frame_bytes.get(1).map_or(0, |b| b & 0x0F)
}

/// The profile 2 CRC of a protected frame: CRC-8H2F over bytes 1..len, then
/// `data_id_list[counter]`, the counter read from the frame itself. Byte 0 (the CRC) is not read.
pub fn p02_crc(data_id_list: &DataIdList, frame_bytes: &[u8]) -> u8 {
    let tail = frame_bytes.get(1..).unwrap_or(&[]);
    let data_id = data_id_list[usize::from(counter_of(frame_bytes))];
    crc8h2f_update(crc8h2f_update(0xFF, tail), &[data_id]) ^ 0xFF
}

/// Whether byte 0 of a protected frame (at least 2 bytes) is its profile 2 CRC: the CRC part of
/// `E2E_P02Check`, without the sequence check.
pub fn p02_check(data_id_list: &DataIdList, frame_bytes: &[u8]) -> bool {
    frame_bytes.len() >= 2 && frame_bytes[0] == p02_crc(data_id_list, frame_bytes)
}

/// The counter that follows `counter`.
pub fn next_counter(counter: u8) -> u8 {
    (counter + 1) & COUNTER_MAX
}

/// How far `now` is ahead of `previous` on the wrapping 0..=15 counter (0 = repeated).
pub fn counter_delta(previous: u8, now: u8) -> u8 {
    now.wrapping_sub(previous) & COUNTER_MAX
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_catalogue_and_autosar_check_values() {
        // CRC-8/AUTOSAR in the CRC catalogue: check = 0xDF
        assert_eq!(crc8_h2f(b"123456789"), 0xDF);
        // the examples of AUTOSAR's CRC library specification (SWS_Crc, CRC8H2F)
        let examples: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x12),
            (&[0xF2, 0x01, 0x83], 0xC2),
            (&[0x0F, 0xAA, 0x00, 0x55], 0xC6),
            (&[0x00, 0xFF, 0x55, 0x11], 0x77),
            (&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF], 0x11),
            (&[0x92, 0x6B, 0x55], 0x33),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x6C),
        ];
        for (bytes, crc) in examples {
            assert_eq!(crc8_h2f(bytes), crc, "{bytes:02X?}");
        }
    }

    #[test]
    fn p02_crc_covers_the_tail_then_the_counters_data_id() {
        let list: DataIdList = std::array::from_fn(|i| 0xA0 + i as u8);
        let frame = [0x00, 0x73, 0x10, 0x20];
        let with_other_crc_byte = [0xAB, 0x73, 0x10, 0x20];
        assert_eq!(p02_crc(&list, &frame), p02_crc(&list, &with_other_crc_byte));
        // counter 3: bytes 1..len, then DataIDList[3]
        assert_eq!(p02_crc(&list, &frame), crc8_h2f(&[0x73, 0x10, 0x20, 0xA3]));
        let mut other = list;
        other[3] ^= 0x01;
        assert_ne!(p02_crc(&list, &frame), p02_crc(&other, &frame));
        let mut protected = frame;
        protected[0] = p02_crc(&list, &frame);
        assert!(p02_check(&list, &protected));
        assert!(!p02_check(&other, &protected));
        assert!(!p02_check(&list, &protected[..1]));
    }

    #[test]
    fn counter_wraps_at_fifteen() {
        assert_eq!(next_counter(14), 15);
        assert_eq!(next_counter(15), 0);
        assert_eq!(counter_delta(15, 0), 1);
        assert_eq!(counter_delta(5, 5), 0);
        assert_eq!(counter_delta(3, 6), 3);
        assert_eq!(counter_delta(12, 2), 6);
        assert_eq!(counter_delta(2, 1), 15);
    }
}
