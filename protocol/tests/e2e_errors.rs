//! Every 1-, 2- and 3-bit error of protected frames is caught, exhaustively: CRC-8H2F has a
//! Hamming distance of 4 at these lengths, and the data ID lists (`spec::DATA_ID_STEP`) keep it
//! so when the flipped bits include the counter, which makes the receiver append another data ID.
//!
//! Why a few frames stand for all: the CRC is affine, so whether an error pattern passes it
//! depends only on the pattern and the data IDs it makes the receiver use, not on the payload. The
//! frames are tried at every counter value. `examples/e2e_campaign.rs` measures the same on random
//! frames and errors, and the 4-bit figure.
#![allow(clippy::unwrap_used)]

use ehps_protocol::*;

fn frames_of(message: &Message) -> Vec<CanFrame> {
    (0..16u8).map(|c| encode(message, c, &CanIds::default()).unwrap()).collect()
}

/// Every set of `weight` distinct bit positions out of `bits`, as flip masks over the frame.
fn for_each_pattern(bits: usize, weight: usize, mut f: impl FnMut(&[usize])) {
    let mut pos: Vec<usize> = (0..weight).collect();
    if weight > bits {
        return;
    }
    loop {
        f(&pos);
        // next combination in lexicographic order
        let mut i = weight;
        while i > 0 && pos[i - 1] == bits - weight + i - 1 {
            i -= 1;
        }
        if i == 0 {
            return;
        }
        pos[i - 1] += 1;
        for j in i..weight {
            pos[j] = pos[j - 1] + 1;
        }
    }
}

fn binomial(n: u64, k: u64) -> u64 {
    (0..k).fold(1, |acc, i| acc * (n - i) / (i + 1))
}

/// (patterns tried, accepted by the CRC alone, accepted by a receiver that saw the previous frame)
fn errors_caught(message: &Message, weight: usize) -> (u64, u64, u64) {
    let kind = message.kind();
    let list = kind.spec().e2e_data_id_list.unwrap();
    let frames = frames_of(message);
    let (mut tried, mut crc_ok, mut rx_ok) = (0, 0, 0);
    for c in 0..16usize {
        let mut primed = E2eReceiver::new(CanIds::default());
        primed.check(&frames[(c + 15) % 16]).unwrap();
        let good = frames[c];
        let bits = usize::from(good.len()) * 8;
        for_each_pattern(bits, weight, |pos| {
            let mut data = good.data().to_vec();
            for &p in pos {
                data[p / 8] ^= 1 << (p % 8);
            }
            tried += 1;
            if e2e::p02_check(&list, &data) {
                crc_ok += 1;
            }
            let mut rx = primed.clone();
            if rx.check(&good.with_data(&data).unwrap()).is_ok() {
                rx_ok += 1;
            }
        });
    }
    (tried, crc_ok, rx_ok)
}

#[test]
fn every_one_two_and_three_bit_error_is_caught_at_every_counter() {
    let messages = [
        Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 }),
        Message::Sensors(Sensors { x_m: 0.999_999, p1_pa: 399.99e5, p2_pa: 0.0 }),
        Message::PumpCommand(PumpCommand { speed_rad_s: -123.456, enable: true }),
        Message::PumpCommand(PumpCommand { speed_rad_s: 0.0, enable: false }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Arm }),
        Message::RigCommand(RigCommand { command: RigCommandKind::Reset }),
    ];
    for m in &messages {
        let bits = u64::from(m.kind().spec().dlc) * 8;
        for weight in 1..=3 {
            let (tried, crc_ok, rx_ok) = errors_caught(m, weight);
            assert_eq!(tried, 16 * binomial(bits, weight as u64), "{m:?}");
            assert_eq!((crc_ok, rx_ok), (0, 0), "{m:?}: {weight}-bit errors accepted, of {tried}");
        }
    }
    // all 41 664 3-bit patterns of an 8-byte frame, at each of the 16 counters
    assert_eq!(binomial(64, 3), 41_664);
}

/// The property depends on the lists: a list whose neighbouring entries differ in one bit (the
/// counter itself, say) lets a flipped counter bit cancel against a second flip.
#[test]
fn a_naive_list_would_let_counter_errors_through() {
    let naive: e2e::DataIdList = std::array::from_fn(|c| 0x40 | c as u8);
    let frame =
        encode(&Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 }), 4, &CanIds::default()).unwrap();
    let mut data = frame.data().to_vec();
    data[0] = e2e::p02_crc(&naive, &data);
    let mut accepted = 0;
    for_each_pattern(64, 3, |pos| {
        let mut d = data.clone();
        for &p in pos {
            d[p / 8] ^= 1 << (p % 8);
        }
        if e2e::p02_check(&naive, &d) {
            accepted += 1;
        }
    });
    // 48 of the 41 664 (the campaign's figure; with a linear list it is the same at every counter)
    assert_eq!(accepted, 48, "3-bit errors the naive list lets through");
}
