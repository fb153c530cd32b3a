//! A real-time plant emulator on a host that stalls: its timer comes late (by 1 to 2.5 periods)
//! in one period of five, on a virtual clock driven here, deterministic. The late periods are
//! integrated and their `Sensors` frames lost as the E2E counter says (`catch_up_periods = 2`,
//! with the controller's watchdog at 100 periods as in the demo), so the controller's control
//! time (the sum of the intervals it measured) stays the plant's simulated time and the loop
//! tracks as on a host that does not stall; with fewer caught up the rest are skipped and the
//! plant's time falls behind by them.
#![allow(clippy::unwrap_used)]

use ehps_algorithms::node::{ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::{ControllerConfig, Internals};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams, SensorConfig};
use ehps_protocol::{AlgorithmId, CanFrame, Node, NodeEvent};
use rand::{Rng, SeedableRng};

/// Where a run ended.
#[derive(Debug)]
struct Outcome {
    /// The controller's control time: the sum of its steps' intervals, s.
    control_s: f64,
    /// The plant's simulated time, s.
    plant_s: f64,
    /// Largest |e| after 2 s, m.
    max_error_m: f64,
    caught_up: u64,
    skipped: u64,
    /// Largest change of the command after 2 s from one step to the next, V: at a step that
    /// covers lost frames or the one after it, and at the others.
    max_du_at_gaps_v: f64,
    max_du_elsewhere_v: f64,
}

fn run_with_a_stalling_plant(late_one_in: u32, catch_up_periods: u32) -> Outcome {
    let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
    let plant_config =
        PlantNodeConfig { catch_up_periods, sensors: SensorConfig::default(), ..PlantNodeConfig::default() };
    let mut plant = PlantNode::new(plant, plant_config).unwrap();
    // the watchdog of the demo: a stall here is up to 3.5 periods without a frame
    let config = ControllerNodeConfig { duration_s: Some(6.0), arm: true, watchdog_periods: 100, ..Default::default() };
    let mut ctrl = ControllerNode::new(
        AlgorithmId::Proposed,
        &ControllerConfig::default(),
        &PlantParams::default(),
        ReferenceSpec::default(),
        config,
        1,
    )
    .unwrap();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
    // commands reach the plant 50 µs after the frame they answer
    let mut to_plant: Vec<(u64, CanFrame)> = Vec::new();
    let (mut lateness_us, mut deadline_seen) = (0u64, None);
    let mut max_error_m = 0.0f64;
    let (mut before, mut max_du): (Option<(f64, f64)>, [f64; 2]) = (None, [0.0; 2]);
    let mut now_us = 0u64;
    while !ctrl.finished() {
        assert!(now_us < 8_000_000, "the controller's 6 s took more than 8 s of the clock");
        let deadline = plant.next_deadline_us().unwrap_or(0);
        if deadline_seen != Some(deadline) {
            deadline_seen = Some(deadline);
            lateness_us = if rng.gen_ratio(1, late_one_in) { rng.gen_range(1000..2500) } else { 0 };
        }
        let mut frames = Vec::new();
        if now_us >= deadline + lateness_us {
            plant.on_timer(now_us, &mut frames);
        }
        let mut answers = Vec::new();
        for f in &frames {
            ctrl.on_frame(now_us, f, &mut answers);
        }
        if ctrl.next_deadline_us().is_some_and(|d| now_us >= d) {
            ctrl.on_timer(now_us, &mut answers);
        }
        to_plant.extend(answers.into_iter().map(|f| (now_us + 50, f)));
        let (due, later): (Vec<_>, Vec<_>) = to_plant.drain(..).partition(|(t, _)| *t <= now_us);
        to_plant = later;
        for (_, f) in due {
            plant.on_frame(now_us, &f, &mut Vec::new());
        }
        while let Some(event) = ctrl.poll_event() {
            if let NodeEvent::Step(step) = event {
                let u = step.output.u_v();
                if step.t_s >= 2.0 {
                    max_error_m = max_error_m.max(step.output.error_m().abs());
                    let gap = |dt_s: f64| dt_s > 1.5e-3;
                    if let Some((u_before, dt_before)) = before {
                        let du = f64::abs(u - u_before);
                        let max = if gap(step.dt_s) || gap(dt_before) { &mut max_du[0] } else { &mut max_du[1] };
                        *max = max.max(du);
                    }
                }
                before = Some((u, step.dt_s));
            }
        }
        while plant.poll_event().is_some() {}
        now_us += 10;
    }
    let (s, c) = (plant.stats(), ctrl.stats());
    assert_eq!((c.timeouts, c.trips, s.safe_stops), (0, 0, 0), "{c:?} {s:?}");
    let plant_s = plant.plant().time_s();
    Outcome {
        control_s: ctrl.control_time_s(),
        plant_s,
        max_error_m,
        caught_up: s.caught_up,
        skipped: s.skipped,
        max_du_at_gaps_v: max_du[0],
        max_du_elsewhere_v: max_du[1],
    }
}

#[test]
fn a_stalling_plant_emulator_loses_frames_and_keeps_the_controllers_time() {
    let calm = run_with_a_stalling_plant(u32::MAX, 2);
    let caught_up = run_with_a_stalling_plant(5, 2);
    let default = run_with_a_stalling_plant(5, 1);
    let skipping = run_with_a_stalling_plant(5, 0);
    for (name, o) in [("calm", &calm), ("2 caught up", &caught_up), ("1 (default)", &default), ("0", &skipping)] {
        eprintln!(
            "{name}: control {:.4} s, plant {:.4} s, max|e| after 2 s {:.3} mm, {} caught up, {} skipped, \
             largest command step {:.2} V at gaps, {:.2} V elsewhere",
            o.control_s,
            o.plant_s,
            o.max_error_m * 1e3,
            o.caught_up,
            o.skipped,
            o.max_du_at_gaps_v,
            o.max_du_elsewhere_v
        );
    }
    assert_eq!((calm.caught_up, calm.skipped), (0, 0));
    // about 1200 of the 6000 periods were late (by 1 or 2 periods): caught up, the plant's time is
    // the controller's (9 ms apart, the calm run 8 ms the other way: the periods before arming);
    // had they been sent without their counter values spent, the controller would have counted
    // one period for two or three, and its time would be a second behind
    assert!(caught_up.caught_up > 1000 && caught_up.skipped == 0, "{caught_up:?}");
    assert!((caught_up.control_s - caught_up.plant_s).abs() < 0.05, "{caught_up:?}");
    // the default catches up one of each overrun's and skips the rest: behind by those
    assert!(default.caught_up > 900 && default.skipped > 100, "{default:?}");
    let behind_s = default.control_s - default.plant_s;
    assert!((default.skipped as f64 * 1e-3 - behind_s).abs() < 0.05, "{default:?}");
    // none caught up, as before 2026-12-21: the plant's time stands still in every late period
    assert!(skipping.caught_up == 0 && skipping.control_s - skipping.plant_s > 1.0, "{skipping:?}");
    // the offline 1 kHz bound of the nominal case, as without stalls, where the clocks agree
    for o in [&calm, &caught_up, &default] {
        assert!(o.max_error_m < 0.5e-3, "{o:?}");
    }
    // Lost frames do not kick the command: with the reference read at each sample's own time the
    // largest step from one command to the next is 1.3 V at a gap (0.6 V calm). Read a period
    // after the last sample, as before 2026-12-21, it lagged the piston by the lost periods'
    // motion, the shaper took that for a jump, and the command stepped by 5.3–5.9 V there.
    assert_eq!(calm.max_du_at_gaps_v, 0.0, "{calm:?}");
    for o in [&caught_up, &default] {
        assert!(o.max_du_at_gaps_v < 2.0 && o.max_du_elsewhere_v < 2.0, "{o:?}");
    }
}
