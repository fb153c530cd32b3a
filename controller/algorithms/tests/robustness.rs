//! Each named case of `scenarios/robustness.toml` holds its bound (issue 12), so that a later
//! change cannot quietly lose one: the proposed controller at or under PID in max|e| and in max|e|
//! once settled (and, on the steps, in overshoot and settling time), and its settled error within
//! 1 mm. It also holds which of PID's and the proposed controller's runs go below 0 Pa absolute,
//! where the model (no cavitation) is not physical, as the README's table under "Holding off the
//! nominal case" lists them (its other rows, of the other algorithms, are the sweep's).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ehps_algorithms::study::{run, Metrics};
use ehps_algorithms::sweep::{CaseKind, SweepOptions, SweepPlan};
use ehps_protocol::AlgorithmId;

const MM: f64 = 1e-3;

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

#[test]
fn every_named_case_holds_its_bound() {
    let dir = scenarios();
    let spec = std::fs::read_to_string(dir.join("robustness.toml")).unwrap();
    let options = SweepOptions {
        cases: true,
        algorithms: vec![AlgorithmId::Pid, AlgorithmId::Proposed],
        ..SweepOptions::default()
    };
    let mut load = |p: &Path| std::fs::read_to_string(dir.join(p)).map_err(|e| e.to_string());
    let plan = SweepPlan::new(&spec, &options, &mut load).unwrap();
    assert!(plan.cases.len() >= 16, "the issue's cases: {}", plan.cases.len());
    let mut failures = Vec::new();
    let mut below_vacuum = Vec::new();
    for case in &plan.cases {
        let m = |a| -> Metrics { run(a, &case.setup, |_| {}, |_| {}).unwrap() };
        let (pid, proposed) = (m(AlgorithmId::Pid), m(AlgorithmId::Proposed));
        let name = case.name.as_str();
        for (algorithm, metrics) in [("pid", &pid), ("proposed", &proposed)] {
            assert!(metrics.pressure_known(), "{name}: {algorithm}'s lowest pressure not recorded");
            if let Some(b) = metrics.below_vacuum() {
                // the start-up transient of a load from t = 0, over within 150 ms
                if b.until_t_s >= 0.15 {
                    failures.push(format!("{name}: {algorithm} below 0 Pa until {:.3} s", b.until_t_s));
                }
                below_vacuum.push(format!("{name} {algorithm}"));
            }
        }
        let mut check = |ok: bool, what: String| {
            if !ok {
                failures.push(format!("{name}: {what}"));
            }
        };
        let mm = |v: f64| v / MM;
        check(
            proposed.max_abs_error_m <= pid.max_abs_error_m,
            format!("max|e| {:.2} mm > PID's {:.2}", mm(proposed.max_abs_error_m), mm(pid.max_abs_error_m)),
        );
        check(
            proposed.max_abs_error_settled_m <= pid.max_abs_error_settled_m,
            format!(
                "settled {:.2} mm > PID's {:.2}",
                mm(proposed.max_abs_error_settled_m),
                mm(pid.max_abs_error_settled_m)
            ),
        );
        if case.kind == CaseKind::Step {
            check(
                proposed.overshoot_m <= pid.overshoot_m,
                format!("overshoot {:.2} mm > PID's {:.2}", mm(proposed.overshoot_m), mm(pid.overshoot_m)),
            );
            check(
                proposed.settling_time_s <= pid.settling_time_s,
                format!("settling {:.3} s > PID's {:.3}", proposed.settling_time_s, pid.settling_time_s),
            );
        }
        check(
            proposed.max_abs_error_settled_m <= MM,
            format!("settled {:.2} mm > 1 mm", mm(proposed.max_abs_error_settled_m)),
        );
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert_eq!(below_vacuum, ["load+2kN proposed", "load-2kN pid", "load-2kN proposed"], "the README's table");
}
