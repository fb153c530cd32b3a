//! How much the scenario seed (eq. 34's perturbations) moves the study's figures: the paper's
//! scenario at 10 kHz and at 1 kHz with quantised sensors, seeds 1..=8, best..worst per algorithm.
//! The sensors have no noise here (the noise would have its own seed, `[sensors] seed`).
//!
//!     cargo run --release -p ehps-control --example seed_sweep [-- [GAINS.toml] [PLANT.toml]]

use ehps_algorithms::study::{run, StudySetup};
use ehps_algorithms::ControllerConfig;
use ehps_plant_model::PlantParams;
use ehps_protocol::AlgorithmId;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut setup = StudySetup::paper();
    if let Some(path) = args.first().filter(|p| !p.is_empty()) {
        setup.controllers = ControllerConfig::from_toml(&std::fs::read_to_string(path)?)?;
    }
    if let Some(path) = args.get(1) {
        setup.plant = PlantParams::from_toml(&std::fs::read_to_string(path)?)?;
    }
    println!("rate [Hz] algorithm  max|e| [mm]      max|e| t>=2s [mm]  RMS e [mm]");
    for (rate, quantize) in [(10_000.0, false), (1_000.0, true)] {
        setup.scenario.rate_hz = rate;
        setup.scenario.sensors.quantize = quantize;
        for algorithm in AlgorithmId::ALL {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [0.0f64; 3]);
            for seed in 1..=8 {
                setup.scenario.seed = seed;
                let m = run(algorithm, &setup, |_| {}, |_| {})?;
                for (i, v) in [m.max_abs_error_m, m.max_abs_error_steady_m, m.rms_error_m].into_iter().enumerate() {
                    lo[i] = lo[i].min(v * 1e3);
                    hi[i] = hi[i].max(v * 1e3);
                }
            }
            println!(
                "{rate:>9} {:<9} {:6.3}..{:6.3}   {:6.3}..{:6.3}     {:6.3}..{:6.3}",
                algorithm.name(),
                lo[0],
                hi[0],
                lo[1],
                hi[1],
                lo[2],
                hi[2]
            );
        }
    }
    Ok(())
}
