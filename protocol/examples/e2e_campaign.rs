//! A measured E2E campaign: how many corrupted frames does the receiver take?
//!
//!     cargo run --release -p ehps-protocol --example e2e_campaign [-- --frames 1000000 --seed 1]
//!
//! (a) `--frames` valid `Sensors` and as many valid `PumpCommand` frames (random, realistic
//!     values; consecutive counters from one sender), each corrupted with 1, 2, 3 and, separately,
//!     4 random distinct bit flips anywhere in the frame (CRC byte included). Each corrupted frame
//!     goes to a copy of a live receiver that has seen the previous valid frame, so the counter
//!     check applies as in the loop; the CRC alone (`e2e::p02_check`) is counted too.
//! (a') Exhaustively, every 1- to 4-bit error of one fixed frame of each message at every counter;
//!     for comparison, the same frame under profile 2 with a constant data ID or the naive list
//!     `base | counter`, and under the old CRC-8 SAE J1850 profile (data ID 0x1101/0x1100 before
//!     the payload).
//! (b) `--frames` random frames: random 11-bit identifiers, lengths 0..=8 and bytes, through the
//!     receiver and `decode` (nothing may panic), acceptance by class; and as many random payloads
//!     of the right length on the protected identifiers (the 8-bit CRC's 1/256 floor).
//!
//! Seeded (SplitMix64), so every figure is reproducible; progress on stderr, the table on stdout.

use std::io::Write;

use ehps_protocol::{
    decode, e2e, CanFrame, CanIds, E2eReceiver, E2eSender, FrameClass, Message, MessageKind, PumpCommand, Sensors,
};

/// SplitMix64: small, seedable, good enough for test inputs.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in 0..n (n > 0), by rejection.
    fn below(&mut self, n: u64) -> u64 {
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let x = self.next_u64();
            if x < zone {
                return x % n;
            }
        }
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The old profile's CRC (CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF) over the 16-bit
/// data ID, low byte first, and bytes 1..len; kept here only for the comparison.
fn old_crc(data_id: u16, frame: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in data_id.to_le_bytes().iter().chain(&frame[1..]) {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x1D } else { crc << 1 };
        }
    }
    crc ^ 0xFF
}

fn progress(label: &str, done: u64, total: u64) {
    if done % 50_000 == 0 || done == total {
        eprint!("\r{label}: {done}/{total}   ");
        if done == total {
            eprintln!();
        }
        let _ = std::io::stderr().flush();
    }
}

fn random_message(kind: MessageKind, rng: &mut Rng) -> Message {
    match kind {
        // a stroke of 0.5 m, chambers between tank and relief pressure, a pump of ±100π rad/s
        MessageKind::Sensors => Message::Sensors(Sensors {
            x_m: rng.uniform(0.0, 0.5),
            p1_pa: rng.uniform(1.0e5, 110.0e5),
            p2_pa: rng.uniform(1.0e5, 110.0e5),
        }),
        _ => Message::PumpCommand(PumpCommand {
            speed_rad_s: rng.uniform(-314.159, 314.159),
            enable: rng.below(20) != 0,
        }),
    }
}

/// Flips `k` distinct random bits of `data`.
fn flip(data: &mut [u8], k: usize, rng: &mut Rng) {
    let bits = data.len() * 8;
    let mut chosen = [usize::MAX; 4];
    for i in 0..k {
        let p = loop {
            let p = rng.below(bits as u64) as usize;
            if !chosen[..i].contains(&p) {
                break p;
            }
        };
        chosen[i] = p;
        data[p / 8] ^= 1 << (p % 8);
    }
}

#[derive(Default, Clone, Copy)]
struct Tally {
    tried: u64,
    crc_ok: u64,
    rx_ok: u64,
}

/// (a): random valid frames with k random flips.
fn random_flips(kind: MessageKind, frames: u64, rng: &mut Rng) -> [Tally; 4] {
    let ids = CanIds::default();
    let list = kind.spec().e2e_data_id_list.expect("a protected message");
    let mut tx = E2eSender::new(ids.clone());
    let mut live = E2eReceiver::new(ids);
    let mut tally = [Tally::default(); 4];
    for i in 1..=frames {
        let frame = tx.encode(&random_message(kind, rng)).expect("in range");
        for (k, t) in tally.iter_mut().enumerate() {
            let mut data = frame.data().to_vec();
            flip(&mut data, k + 1, rng);
            t.tried += 1;
            t.crc_ok += u64::from(e2e::p02_check(&list, &data));
            let mut rx = live.clone();
            let corrupted = frame.with_data(&data).expect("same length");
            t.rx_ok += u64::from(rx.check(&corrupted).is_ok());
        }
        live.check(&frame).expect("the valid frame in sequence");
        progress(&format!("(a) {} with 1-4 random flips", kind.spec().name), i, frames);
    }
    tally
}

/// Calls `f` with every set of `weight` distinct bit positions below `bits`.
fn for_each_pattern(bits: usize, weight: usize, f: &mut impl FnMut(&[usize])) {
    fn rec(start: usize, bits: usize, left: usize, pos: &mut Vec<usize>, f: &mut impl FnMut(&[usize])) {
        if left == 0 {
            f(pos);
            return;
        }
        for p in start..=bits - left {
            pos.push(p);
            rec(p + 1, bits, left - 1, pos, f);
            pos.pop();
        }
    }
    rec(0, bits, weight, &mut Vec::with_capacity(weight), f);
}

/// One frame's k-bit errors passing the CRC of alternatives at one counter.
#[derive(Default, Clone, Copy)]
struct Alternatives {
    /// Patterns of one frame.
    tried: u64,
    /// Profile 2 with a constant data ID (all 16 entries the list's base).
    constant: u64,
    /// Profile 2 with the naive list `base | counter`.
    naive: u64,
    /// The old profile: CRC-8 SAE J1850 over the 16-bit data ID and bytes 1..len.
    old: u64,
}

/// (a'): every k-bit error of one frame at every counter through profile 2 (the CRC alone, and
/// a receiver that saw the previous frame); and, for comparison, of the same frame at counter 3
/// under alternatives whose acceptance does not depend on the counter (constant data ID, naive
/// list, the old J1850 profile): the CRC alone.
fn exhaustive(message: &Message, old_data_id: u16) -> [(Tally, Alternatives); 4] {
    let ids = CanIds::default();
    let kind = message.kind();
    let list = kind.spec().e2e_data_id_list.expect("a protected message");
    let base = list[0];
    let constant: e2e::DataIdList = [base; 16];
    let naive: e2e::DataIdList = std::array::from_fn(|c| base | c as u8);
    let frames: Vec<CanFrame> = (0..16u8).map(|c| ehps_protocol::encode(message, c, &ids).expect("in range")).collect();
    let mut out = [(Tally::default(), Alternatives::default()); 4];
    for (k, (t, alt)) in out.iter_mut().enumerate() {
        let bits = frames[0].data().len() * 8;
        for (c, good) in frames.iter().enumerate() {
            let mut primed = E2eReceiver::new(ids.clone());
            primed.check(&frames[(c + 15) % 16]).expect("valid");
            for_each_pattern(bits, k + 1, &mut |pos| {
                let mut data = good.data().to_vec();
                for &p in pos {
                    data[p / 8] ^= 1 << (p % 8);
                }
                t.tried += 1;
                t.crc_ok += u64::from(e2e::p02_check(&list, &data));
                let mut rx = primed.clone();
                let corrupted = good.with_data(&data).expect("same length");
                t.rx_ok += u64::from(rx.check(&corrupted).is_ok());
            });
        }
        let reference = frames[3].data().to_vec();
        let protect = |crc: u8| {
            let mut d = reference.clone();
            d[0] = crc;
            d
        };
        let with_constant = protect(e2e::p02_crc(&constant, &reference));
        let with_naive = protect(e2e::p02_crc(&naive, &reference));
        let with_old = protect(old_crc(old_data_id, &reference));
        for_each_pattern(bits, k + 1, &mut |pos| {
            let flipped = |frame: &[u8]| {
                let mut d = frame.to_vec();
                for &p in pos {
                    d[p / 8] ^= 1 << (p % 8);
                }
                d
            };
            alt.tried += 1;
            alt.constant += u64::from(e2e::p02_check(&constant, &flipped(&with_constant)));
            alt.naive += u64::from(e2e::p02_check(&naive, &flipped(&with_naive)));
            let old = flipped(&with_old);
            alt.old += u64::from(old[0] == old_crc(old_data_id, &old));
        });
        eprintln!("(a') {} exhaustive, {}-bit errors: {} patterns", kind.spec().name, k + 1, t.tried);
    }
    out
}

/// (b): random frames through the receiver and `decode`.
fn random_frames(frames: u64, on_protected_ids: bool, rng: &mut Rng) -> ([u64; FrameClass::COUNT], u64) {
    let ids = CanIds::default();
    let protected = [MessageKind::Sensors, MessageKind::PumpCommand, MessageKind::RigCommand];
    let mut rx = E2eReceiver::new(ids.clone());
    let mut classes = [0u64; FrameClass::COUNT];
    let mut decoded = 0u64;
    for i in 1..=frames {
        let (id, len) = if on_protected_ids {
            let kind = protected[rng.below(3) as usize];
            (u32::from(kind.spec().default_id), usize::from(kind.spec().dlc))
        } else {
            (rng.below(0x800) as u32, rng.below(9) as usize)
        };
        let mut data = [0u8; 8];
        for b in &mut data[..len] {
            *b = rng.below(256) as u8;
        }
        let frame = CanFrame::new(id, &data[..len]).expect("11-bit, at most 8 bytes");
        decoded += u64::from(decode(&frame, &ids).is_ok());
        classes[FrameClass::of(&rx.check(&frame)).index()] += 1;
        let label = if on_protected_ids { "(b) random payloads on protected IDs" } else { "(b) random frames" };
        progress(label, i, frames);
    }
    (classes, decoded)
}

fn pct(n: u64, of: u64) -> String {
    format!("{:.4} %", 100.0 * n as f64 / of.max(1) as f64)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut frames = 1_000_000u64;
    let mut seed = 1u64;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let value = args.next().ok_or_else(|| format!("{arg} needs a value"))?;
        match arg.as_str() {
            "--frames" => frames = value.parse()?,
            "--seed" => seed = value.parse()?,
            _ => return Err(format!("unknown argument {arg} (--frames N, --seed S)").into()),
        }
    }
    let mut rng = Rng(seed);
    let sensors = random_flips(MessageKind::Sensors, frames, &mut rng);
    let command = random_flips(MessageKind::PumpCommand, frames, &mut rng);
    let fixed_sensors = Message::Sensors(Sensors { x_m: 0.25, p1_pa: 1.0e5, p2_pa: 2.04e5 });
    let fixed_command = Message::PumpCommand(PumpCommand { speed_rad_s: -123.456, enable: true });
    let ex_sensors = exhaustive(&fixed_sensors, 0x1101);
    let ex_command = exhaustive(&fixed_command, 0x1100);
    let (random_classes, random_decoded) = random_frames(frames, false, &mut rng);
    let (payload_classes, payload_decoded) = random_frames(frames, true, &mut rng);

    println!("E2E campaign, seed {seed}, {frames} frames per run (AUTOSAR profile 2, CRC-8H2F)\n");
    println!("(a) valid frames with k random distinct bit flips (whole frame, CRC byte included)\n");
    println!("| message | flips | corrupted frames | accepted by the receiver | passing the CRC alone |");
    println!("|---|---|---|---|---|");
    for (name, tally) in [("Sensors (8 bytes)", &sensors), ("PumpCommand (5 bytes)", &command)] {
        for (k, t) in tally.iter().enumerate() {
            println!(
                "| {name} | {} | {} | {} ({}) | {} ({}) |",
                k + 1,
                t.tried,
                t.rx_ok,
                pct(t.rx_ok, t.tried),
                t.crc_ok,
                pct(t.crc_ok, t.tried)
            );
        }
    }
    println!("\n(a') every k-bit error of one frame: profile 2 at each of the 16 counters; for comparison,");
    println!("at one counter (their acceptance does not depend on it), profile 2 with a constant data ID");
    println!("or the naive list base | counter, and the old CRC-8 SAE J1850 profile (data ID 0x1101/0x1100)\n");
    println!(
        "| message | flips | patterns × 16 counters | accepted by the receiver | passing the CRC alone | \
         patterns | constant data ID | naive list | old J1850 profile |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, ex) in [("Sensors", &ex_sensors), ("PumpCommand", &ex_command)] {
        for (k, (t, alt)) in ex.iter().enumerate() {
            println!(
                "| {name} | {} | {} | {} | {} ({}) | {} | {} ({}) | {} ({}) | {} ({}) |",
                k + 1,
                t.tried,
                t.rx_ok,
                t.crc_ok,
                pct(t.crc_ok, t.tried),
                alt.tried,
                alt.constant,
                pct(alt.constant, alt.tried),
                alt.naive,
                pct(alt.naive, alt.tried),
                alt.old,
                pct(alt.old, alt.tried)
            );
        }
    }
    println!("\n(b) random frames: identifier 0..0x7FF, length 0..=8, random bytes; no panic\n");
    println!("| class | random frames | random payloads on the protected IDs |");
    println!("|---|---|---|");
    for class in FrameClass::ALL {
        let (a, b) = (random_classes[class.index()], payload_classes[class.index()]);
        println!("| {} | {a} ({}) | {b} ({}) |", class.name(), pct(a, frames), pct(b, frames));
    }
    println!(
        "| decode accepts (no sequence check) | {random_decoded} ({}) | {payload_decoded} ({}) |",
        pct(random_decoded, frames),
        pct(payload_decoded, frames)
    );
    Ok(())
}
