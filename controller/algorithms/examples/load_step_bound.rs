//! How small the deviation of an unknown load step can be at all, from where the controller was
//! when the step came: the bound behind the README's load-step rows ("Holding off the nominal
//! case").
//!
//! For each named load-step case of `scenarios/robustness.toml` this runs the proposed controller,
//! replays its commands on the same plant up to the step (checked to reproduce the run's positions
//! bit for bit), and from `r` periods after the step on holds the pump at full command toward the
//! load instead, until the error has come back through zero. Full command is the largest force
//! rate the pump can give at every instant (ẋ3 = f3 + g3·u with g3 > 0). That no command within
//! the limit holds the piston closer is a comparison argument: it holds for the linearised
//! cylinder while the response of position to pump flow is still of one sign, about half a
//! hydraulic period, π·sqrt(m/k_h) ≈ 16 ms with k_h ≈ 2·10⁶ N/m, and only approximately through
//! the valves. So the example prints when the peak comes. Under that argument the peak |x_d − x| is
//! a lower bound for any controller in the same state at the step that starts reacting `r` periods
//! after it. `r = 0` knows the step the moment it happens; `r = 1` is the first command that can
//! have seen it (the sample at the step's own instant shows the piston not yet moved).
//!
//!     cargo run --release -p ehps-algorithms --example load_step_bound

use std::error::Error;
use std::path::{Path, PathBuf};

use ehps_algorithms::study::{run, PlantLeg, StudyRow, StudySetup};
use ehps_algorithms::sweep::spec::ResolvedCase;
use ehps_algorithms::sweep::{SweepOptions, SweepPlan};
use ehps_plant_model::DEFAULT_STEP_S;
use ehps_protocol::AlgorithmId;

const CASES: [&str; 2] = ["load-step+2kN", "load-step-2kN"];
/// How long after the step an episode may last before it counts as not recovered, s.
const EPISODE_S: f64 = 0.3;

fn main() -> Result<(), Box<dyn Error>> {
    let dir: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let spec = std::fs::read_to_string(dir.join("robustness.toml"))?;
    let options = SweepOptions { cases: true, algorithms: vec![AlgorithmId::Proposed], ..SweepOptions::default() };
    let mut load = |p: &Path| std::fs::read_to_string(dir.join(p)).map_err(|e| e.to_string());
    let plan = SweepPlan::new(&spec, &options, &mut load)?;
    println!("| case | proposed: max|e| after the step [mm] | bound, r = 0 | r = 1 | r = 2 | r = 3 | (peak, ms after the step) |");
    println!("|---|---|---|---|---|---|---|");
    for name in CASES {
        let case = plan.cases.iter().find(|c| c.name == name).ok_or(format!("no case {name}"))?;
        let line = bound_row(name, case)?;
        println!("{line}");
    }
    Ok(())
}

fn bound_row(name: &str, case: &ResolvedCase) -> Result<String, Box<dyn Error>> {
    let setup: &StudySetup = &case.setup;
    let mut rows: Vec<StudyRow> = Vec::new();
    run(AlgorithmId::Proposed, setup, |r| rows.push(*r), |_| {})?;
    let leg = PlantLeg::new(setup)?;
    let dt = leg.period_s();
    let per_period = leg.steps_per_period();
    let load_before = leg.load_n(0.0);
    // the first period in which the load differs from its initial value
    let k_step = (0..rows.len())
        .find(|&k| (0..per_period).any(|i| leg.load_n(k as f64 * dt + i as f64 * DEFAULT_STEP_S) != load_before))
        .ok_or(format!("{name}: no load step"))?;
    let window = (EPISODE_S / dt) as usize;
    let proposed = rows[k_step..(k_step + window).min(rows.len())].iter().map(|r| r.e_m.abs()).fold(0.0, f64::max);
    let u_max = setup.controllers.proposed.backstepping.gains.u_max;
    let mut cells = vec![format!("{:.2}", proposed * 1e3)];
    let mut peaks_ms = Vec::new();
    for react in 0..=3 {
        let mut best = (f64::INFINITY, f64::NAN);
        for u_hold in [u_max, -u_max] {
            let (peak, k_peak) = episode(setup, &rows, k_step, react, u_hold, window)?;
            if peak < best.0 {
                best = (peak, (k_peak - k_step) as f64 * dt * 1e3);
            }
        }
        cells.push(format!("{:.2}", best.0 * 1e3));
        peaks_ms.push(format!("{:.0}", best.1));
    }
    Ok(format!("| `{name}` | {} | {} |", cells.join(" | "), peaks_ms.join(", ")))
}

/// The peak |e| from the step until e has come back through zero, with the run's own commands
/// until `react` periods after the step and `u_hold` from then on (infinite if it never does),
/// and the period it came in.
fn episode(
    setup: &StudySetup,
    rows: &[StudyRow],
    k_step: usize,
    react: usize,
    u_hold: f64,
    window: usize,
) -> Result<(f64, usize), Box<dyn Error>> {
    let mut leg = PlantLeg::new(setup)?;
    let dt = leg.period_s();
    let (mut peak, mut k_peak): (f64, usize) = (0.0, k_step);
    let mut direction = 0.0;
    for (k, row) in rows.iter().enumerate().take(k_step + window) {
        let t = k as f64 * dt;
        let x = leg.state().x_m;
        if k <= k_step && x != row.x_m {
            return Err(format!("the replay left the run at period {k}: {x} m against {} m", row.x_m).into());
        }
        let e = setup.scenario.reference.at(t).x_m - x;
        if k >= k_step {
            if direction == 0.0 && e.abs() > 1e-6 + rows[k_step].e_m.abs() {
                direction = e.signum();
            }
            if k > k_step + react && direction != 0.0 && e * direction <= 0.0 {
                return Ok((peak, k_peak));
            }
            if e.abs() > peak {
                (peak, k_peak) = (e.abs(), k);
            }
        }
        leg.advance(t, if k < k_step + react { row.u_v } else { u_hold });
    }
    Ok((f64::INFINITY, k_peak))
}
