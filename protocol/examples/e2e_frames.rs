//! Prints what the Rust side sends of every E2E-protected message: `N` (default 300) consecutive
//! frames each of `Sensors`, `PumpCommand` and `RigCommand`, from one [`E2eSender`], with varied
//! values, as `candump -L` lines (deterministic: fixed values and timestamps).
//! `tests/python/test_e2e.py` runs it and checks every frame with PyPI's autosar-e2e.
//!
//!     cargo run --release -p ehps-protocol --example e2e_frames -- 300

use std::io::Write;

use ehps_protocol::{candump, CanIds, E2eSender, Message, PumpCommand, RigCommand, RigCommandKind, Sensors};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u32 = match std::env::args().nth(1) {
        Some(arg) => arg.parse().map_err(|e| format!("N must be a count of frames: {e}"))?,
        None => 300,
    };
    let mut tx = E2eSender::new(CanIds::default());
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for k in 0..n {
        let t = f64::from(k) * 1e-3;
        let phase = std::f64::consts::TAU * t / 0.3;
        let sensors = Message::Sensors(Sensors {
            x_m: 0.25 + 0.15 * phase.sin(),
            p1_pa: 20.0e5 + 15.0e5 * phase.cos(),
            p2_pa: 5.0e5 + f64::from(k % 97) * 1.0e4,
        });
        let command =
            Message::PumpCommand(PumpCommand { speed_rad_s: 300.0 * (1.7 * phase).sin(), enable: k % 50 != 49 });
        let rig = Message::RigCommand(RigCommand { command: RigCommandKind::ALL[(k % 3) as usize] });
        for (slot, message) in [sensors, command, rig].iter().enumerate() {
            let frame = tx.encode(message)?;
            let micros = k * 1000 + slot as u32 * 100;
            candump::write_line(
                &mut out,
                1_700_000_000 + u64::from(micros / 1_000_000),
                micros % 1_000_000,
                "vcan0",
                &frame,
            )?;
        }
    }
    out.flush()?;
    Ok(())
}
