//! Regression tests of the offline study: the paper's ranking and the bars, on a virtual
//! clock with seeded randomness. Each bound is the requirement; the `REGRESSION` factor also holds
//! the figures near what this implementation measured (README table), so a silent degradation fails.
#![allow(clippy::unwrap_used)]

use ehps_algorithms::study::{run, Metrics, StudySetup};
use ehps_plant_model::PlantParams;
use ehps_protocol::AlgorithmId;

const MM: f64 = 1e-3;

fn metrics(algorithm: AlgorithmId, setup: &StudySetup) -> Metrics {
    run(algorithm, setup, |_| {}, |_| {}).unwrap()
}

fn at_1khz_quantised() -> StudySetup {
    let mut s = StudySetup::paper();
    s.scenario.rate_hz = 1000.0;
    s.scenario.sensors.quantize = true;
    s
}

fn mismatched(mut s: StudySetup) -> StudySetup {
    s.plant = PlantParams { beta_e_pa: 0.7 * 5.34e8, c_li_m3_per_s_pa: 10.0 * 1.0e-13, ..PlantParams::default() };
    s
}

/// The bars for the BSMC and the proposed controller.
fn assert_bars(name: &str, m: &Metrics) {
    assert!(m.max_abs_error_m <= 3.0 * MM, "{name}: max|e| = {:.3} mm > 3 mm", m.max_abs_error_m / MM);
    assert!(
        m.max_abs_error_steady_m <= 0.5 * MM,
        "{name}: max|e| after 2 s = {:.3} mm > 0.5 mm",
        m.max_abs_error_steady_m / MM
    );
    assert!(m.rms_error_m <= 0.5 * MM, "{name}: RMS = {:.3} mm > 0.5 mm", m.rms_error_m / MM);
    assert!(m.max_abs_u_v <= 10.0 + 1e-12, "{name}: |u| beyond saturation");
}

/// Regression bounds: within 30 % of the figures measured when this test was written.
fn assert_near(name: &str, m: &Metrics, max_mm: f64, steady_mm: f64, rms_mm: f64) {
    let k = 1.3;
    assert!(m.max_abs_error_m <= k * max_mm * MM, "{name}: max|e| regressed to {:.3} mm", m.max_abs_error_m / MM);
    assert!(
        m.max_abs_error_steady_m <= k * steady_mm * MM,
        "{name}: steady max regressed to {:.3} mm",
        m.max_abs_error_steady_m / MM
    );
    assert!(m.rms_error_m <= k * rms_mm * MM, "{name}: RMS regressed to {:.3} mm", m.rms_error_m / MM);
}

#[test]
fn papers_scenario_at_10_khz_ranking_and_bars() {
    let s = StudySetup::paper();
    let pid = metrics(AlgorithmId::Pid, &s);
    let acpid = metrics(AlgorithmId::Acpid, &s);
    let bsmc = metrics(AlgorithmId::Bsmc, &s);
    let proposed = metrics(AlgorithmId::Proposed, &s);
    assert_eq!(pid.steps, 200_000);
    // the paper's ranking of max|e|: PID > ACPID > proposed
    assert!(
        pid.max_abs_error_m > acpid.max_abs_error_m,
        "PID {} vs ACPID {}",
        pid.max_abs_error_m,
        acpid.max_abs_error_m
    );
    assert!(acpid.max_abs_error_m > proposed.max_abs_error_m);
    assert!(pid.rms_error_m > acpid.rms_error_m);
    assert_bars("bsmc", &bsmc);
    assert_bars("proposed", &proposed);
    assert_near("bsmc", &bsmc, 1.93, 0.052, 0.120);
    assert_near("proposed", &proposed, 1.48, 0.188, 0.093);
}

#[test]
fn at_the_bus_rate_with_quantised_sensors_the_bars_hold() {
    let s = at_1khz_quantised();
    let bsmc = metrics(AlgorithmId::Bsmc, &s);
    let proposed = metrics(AlgorithmId::Proposed, &s);
    assert_eq!(bsmc.steps, 20_000);
    assert_bars("bsmc@1kHz", &bsmc);
    assert_bars("proposed@1kHz", &proposed);
    assert_near("bsmc@1kHz", &bsmc, 2.00, 0.157, 0.123);
    assert_near("proposed@1kHz", &proposed, 1.53, 0.192, 0.096);
    let pid = metrics(AlgorithmId::Pid, &s);
    assert!(pid.max_abs_error_m > proposed.max_abs_error_m);
}

#[test]
fn mismatched_hydraulics_the_proposed_stays_within_twice_its_nominal_figures() {
    for nominal in [StudySetup::paper(), at_1khz_quantised()] {
        let rate = nominal.scenario.rate_hz;
        let base = metrics(AlgorithmId::Proposed, &nominal);
        let bad = mismatched(nominal);
        let m = metrics(AlgorithmId::Proposed, &bad);
        let pid = metrics(AlgorithmId::Pid, &bad);
        assert!(m.max_abs_error_m <= 2.0 * base.max_abs_error_m, "{rate} Hz: {:?} vs {:?}", m, base);
        assert!(m.max_abs_error_steady_m <= 2.0 * base.max_abs_error_steady_m, "{rate} Hz: {:?} vs {:?}", m, base);
        assert!(m.rms_error_m <= 2.0 * base.rms_error_m, "{rate} Hz: {:?} vs {:?}", m, base);
        assert!(m.max_abs_error_m < pid.max_abs_error_m && m.rms_error_m < pid.rms_error_m);
    }
}

#[test]
fn runs_are_deterministic_for_a_seed() {
    let mut s = StudySetup::paper();
    s.scenario.duration_s = 2.0;
    s.scenario.sensors.noise_x_m = 1e-6;
    for a in [AlgorithmId::Acpid, AlgorithmId::Proposed] {
        let first = metrics(a, &s);
        assert_eq!(first, metrics(a, &s), "{a:?}");
        let mut other = s.clone();
        other.scenario.seed = 2;
        assert_ne!(first, metrics(a, &other), "{a:?}: the seed must matter");
    }
}

#[test]
fn the_model_based_bsmc_keeps_its_nominal_model_and_loses_to_the_proposed_when_mismatched() {
    let nominal = StudySetup::paper();
    let bad = mismatched(nominal.clone());
    let bsmc = metrics(AlgorithmId::Bsmc, &bad);
    let proposed = metrics(AlgorithmId::Proposed, &bad);
    // its wrong model shows after the start-up: several times its nominal steady error, and worse
    // than the model-free controller's
    let bsmc_nominal = metrics(AlgorithmId::Bsmc, &nominal);
    assert!(bsmc.max_abs_error_steady_m > 4.0 * bsmc_nominal.max_abs_error_steady_m, "{bsmc:?} vs {bsmc_nominal:?}");
    assert!(bsmc.max_abs_error_steady_m > 1.5 * proposed.max_abs_error_steady_m, "bsmc {bsmc:?} proposed {proposed:?}");
}

#[test]
fn an_unknown_load_step_is_rejected_by_the_load_estimate() {
    use ehps_algorithms::scenario::{LoadProfile, TimedValue};
    let mut s = StudySetup::paper();
    s.scenario.duration_s = 12.0;
    s.scenario.load = LoadProfile::Steps { initial_n: 0.0, steps: vec![TimedValue { t_s: 5.0, value: 1000.0 }] };
    let mut late = 0.0f64;
    for a in [AlgorithmId::Bsmc, AlgorithmId::Proposed] {
        run(
            a,
            &s,
            |r| {
                if r.t_s > 8.0 {
                    late = late.max(r.e_m.abs())
                }
            },
            |_| {},
        )
        .unwrap();
        assert!(late < 1.0 * MM, "{a:?}: {late} m three seconds after a 1 kN step");
        // without the estimates (the paper's design: none of the README's additions) the same
        // load leaves millimetres
        let mut paper = s.clone();
        paper.controllers.bsmc.gains.gamma_load = 0.0;
        paper.controllers.proposed = ehps_algorithms::ProposedConfig::paper();
        let mut late_paper = 0.0f64;
        run(
            a,
            &paper,
            |r| {
                if r.t_s > 8.0 {
                    late_paper = late_paper.max(r.e_m.abs())
                }
            },
            |_| {},
        )
        .unwrap();
        assert!(late_paper > 2.0 * late, "{a:?}: {late_paper} vs {late}");
        late = 0.0;
    }
}
