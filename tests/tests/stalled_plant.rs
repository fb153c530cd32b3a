//! A real-time plant emulator on a host that stalls: its timer comes late (by 1 to 2.5 periods)
//! in one period of five, on a virtual clock driven here, deterministic. The late periods are
//! integrated and their `Sensors` frames lost as the E2E counter says (`catch_up_periods = 2`,
//! with the controller's watchdog at 100 periods as in the demo), so the controller's control
//! time (the sum of the intervals it measured) stays the plant's simulated time and the loop
//! tracks as on a host that does not stall.
#![allow(clippy::unwrap_used)]

use ehps_algorithms::node::{ControllerNode, ControllerNodeConfig};
use ehps_algorithms::scenario::ReferenceSpec;
use ehps_algorithms::{ControllerConfig, Internals};
use ehps_plant_model::node::{PlantNode, PlantNodeConfig};
use ehps_plant_model::{Model, Plant, PlantParams, SensorConfig};
use ehps_protocol::{AlgorithmId, CanFrame, Node, NodeEvent};
use rand::{Rng, SeedableRng};

/// Where the run ended: (control time, plant time, largest |e| after 2 s, periods caught up).
fn run_with_a_stalling_plant(late_one_in: u32) -> (f64, f64, f64, u64) {
    let plant = Plant::new(Model::new(PlantParams::default()).unwrap());
    let plant_config =
        PlantNodeConfig { catch_up_periods: 2, sensors: SensorConfig::default(), ..PlantNodeConfig::default() };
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
    let (mut control_time_s, mut max_error_m) = (0.0f64, 0.0f64);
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
                control_time_s = step.t_s + step.dt_s;
                if step.t_s >= 2.0 {
                    max_error_m = max_error_m.max(step.output.error_m().abs());
                }
            }
        }
        while plant.poll_event().is_some() {}
        now_us += 10;
    }
    let (s, c) = (plant.stats(), ctrl.stats());
    assert_eq!((c.timeouts, c.trips, s.safe_stops, s.skipped), (0, 0, 0, 0), "{c:?} {s:?}");
    // the plant integrated each period once and sent (or lost) one frame for it; its time is a
    // period ahead of the last frame the controller took (a period is integrated at its start)
    (control_time_s, plant.plant().time_s(), max_error_m, s.caught_up)
}

#[test]
fn a_stalling_plant_emulator_loses_frames_and_keeps_the_controllers_time() {
    let (calm_control_s, calm_plant_s, calm_error_m, calm_caught_up) = run_with_a_stalling_plant(u32::MAX);
    assert_eq!(calm_caught_up, 0);
    let (control_s, plant_s, error_m, caught_up) = run_with_a_stalling_plant(5);
    eprintln!(
        "calm: control {calm_control_s:.4} s, plant {calm_plant_s:.4} s, max|e| {:.3} mm; \
         late 1 in 5: control {control_s:.4} s, plant {plant_s:.4} s, max|e| {:.3} mm, {caught_up} periods caught up",
        calm_error_m * 1e3,
        error_m * 1e3
    );
    // about 1200 of the 6000 periods were late: had they been skipped (the plant's time standing
    // still) or sent without their counter values spent (the controller counting one period for
    // two or three), one clock would be a second behind the other
    // (9 ms apart here, the calm run 8 ms the other way: the periods before arming)
    assert!(caught_up > 1000, "{caught_up}");
    assert!((control_s - plant_s).abs() < 0.05, "control time {control_s} s, plant time {plant_s} s");
    // the offline 1 kHz bound of the nominal case, as without stalls
    assert!(error_m < 0.5e-3 && calm_error_m < 0.5e-3, "max |e| after 2 s {error_m} m (calm {calm_error_m} m)");
}
