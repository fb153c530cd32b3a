//! The plant against what the physics says it must do.
#![allow(clippy::unwrap_used)]

use ehps_plant_model::{Model, Plant, PlantParams, PlantState, DEFAULT_STEP_S};

fn plant() -> Plant {
    Plant::new(Model::new(PlantParams::default()).unwrap())
}

/// Mean velocity and mean of each pressure over `[t0, t1]` at constant `u`: the hydraulic mode is
/// lightly damped (b1 = 1 N·s/m), so "settled" is a statement about the averages.
fn averages(plant: &mut Plant, u: f64, t0: f64, t1: f64) -> (f64, f64, f64) {
    run(plant, u, t0);
    let x0 = plant.state().x_m;
    let n = ((t1 - t0) / DEFAULT_STEP_S).round() as usize;
    let (mut p1, mut p2) = (0.0, 0.0);
    for _ in 0..n {
        let s = plant.step(u, 0.0, DEFAULT_STEP_S);
        p1 += s.p1_pa / n as f64;
        p2 += s.p2_pa / n as f64;
    }
    ((plant.state().x_m - x0) / (t1 - t0), p1, p2)
}

fn run(plant: &mut Plant, u: f64, seconds: f64) -> PlantState {
    let n = (seconds / DEFAULT_STEP_S).round() as usize;
    for _ in 0..n {
        plant.step(u, 0.0, DEFAULT_STEP_S);
    }
    plant.state()
}

#[test]
fn extension_settles_at_pump_flow_over_bore_area() {
    let mut p = plant();
    let model = p.model().clone();
    let u = 2.0;
    let (v, _, p2) = averages(&mut p, u, 2.0, 4.0);
    let expected = model.pump_flow_m3_s(u) / model.a1_m2;
    assert!((v - expected).abs() < 0.005 * expected, "v = {v} m/s, expected {expected}");
    // the rod side is fed by its check valve: slightly below tank pressure
    assert!(p2 < model.params.p_t_pa && p2 > 0.5 * model.params.p_t_pa, "p2 = {p2}");
}

#[test]
fn retraction_settles_with_the_rod_side_at_relief_pressure() {
    let mut p = plant();
    let model = p.model().clone();
    let (v, p1, p2) = averages(&mut p, -2.0, 2.0, 4.0);
    let p_rv = model.params.p_rv_pa;
    assert!(p2 > p_rv && p2 < p_rv + 1.0e5, "p2 = {p2} Pa, relief at {p_rv}");
    // chamber 1 balance: Q_p − A1·v − Q_Li = 0; at 50 bar across the piston the leakage is 1.4 %
    let q_li = model.params.c_li_m3_per_s_pa * (p1 - p2);
    let expected = (model.pump_flow_m3_s(-2.0) - q_li) / model.a1_m2;
    assert!((v - expected).abs() < 0.005 * expected.abs(), "v = {v} m/s, expected {expected}");
}

/// Smooth input, both chambers away from the valves: the global error of RK4 is O(h^4).
fn final_state(h: f64, t_end: f64) -> PlantState {
    let mut p = Plant::with_state(
        Model::new(PlantParams::default()).unwrap(),
        PlantState { x_m: 0.25, v_m_s: 0.02, p1_pa: 30.0e5, p2_pa: 50.0e5 },
    );
    let n = (t_end / h).round() as usize;
    for _ in 0..n {
        // A time-varying u held over each step would make the error O(h); a constant u keeps
        // the test about RK4 itself.
        p.step(1.5, 0.0, h);
    }
    p.state()
}

#[test]
fn rk4_error_falls_about_sixteen_fold_when_h_halves() {
    let t_end = 0.05;
    let reference = final_state(1.0e-4 / 64.0, t_end);
    let err = |h: f64| {
        let s = final_state(h, t_end);
        // pressures dominate the state's scale; compare the position and p1 relative errors
        ((s.x_m - reference.x_m) / 1e-3).abs().max(((s.p1_pa - reference.p1_pa) / 1e5).abs())
    };
    // h = 4e-4 is still outside the asymptotic range (ratio about 22); from 2e-4 down it is 16-18.
    let e1 = err(2.0e-4);
    let e2 = err(1.0e-4);
    let e3 = err(0.5e-4);
    let r1 = e1 / e2;
    let r2 = e2 / e3;
    eprintln!("errors {e1:e} {e2:e} {e3:e}, ratios {r1:.2} {r2:.2}");
    assert!((13.0..=20.0).contains(&r1), "ratio {r1}");
    assert!((13.0..=20.0).contains(&r2), "ratio {r2}");
}

#[test]
fn full_stroke_with_both_end_stops_stays_finite_and_bounded() {
    let mut p = plant();
    let model = p.model().clone();
    let l = model.params.l_m;
    let p_max = model.params.p_rv_pa + 20.0e5;
    let mut hit_top = false;
    let mut hit_bottom = false;
    for (u, seconds) in [(10.0, 3.0), (-10.0, 6.0), (10.0, 1.0), (0.0, 0.5)] {
        for _ in 0..(seconds / DEFAULT_STEP_S) as usize {
            let s = p.step(u, 0.0, DEFAULT_STEP_S);
            assert!(s.x_m.is_finite() && s.v_m_s.is_finite() && s.p1_pa.is_finite() && s.p2_pa.is_finite(), "{s:?}");
            assert!((0.0..=l).contains(&s.x_m), "{s:?}");
            assert!(s.p1_pa > 0.0 && s.p1_pa < p_max && s.p2_pa > 0.0 && s.p2_pa < p_max, "{s:?}");
            assert!(s.v_m_s.abs() < 0.5, "{s:?}");
            hit_top |= s.x_m == l;
            hit_bottom |= s.x_m == 0.0;
        }
    }
    assert!(hit_top && hit_bottom);
}

#[test]
fn at_an_end_stop_the_pump_builds_relief_pressure() {
    let mut p = plant();
    let model = p.model().clone();
    let s = run(&mut p, 10.0, 3.0);
    assert_eq!(s.x_m, model.params.l_m);
    assert_eq!(s.v_m_s, 0.0);
    assert!(s.p1_pa > model.params.p_rv_pa && s.p1_pa < model.params.p_rv_pa + 10.0e5, "{s:?}");
}

#[test]
fn command_saturates_at_u_max() {
    let mut a = plant();
    let mut b = plant();
    for _ in 0..1000 {
        a.step(10.0, 0.0, DEFAULT_STEP_S);
        b.step(1.0e6, 0.0, DEFAULT_STEP_S);
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(plant().saturate(f64::NAN), 0.0);
}

#[test]
fn initial_state_balances_the_pressure_forces() {
    let p = plant();
    let s = p.state();
    assert!(s.load_force_n(p.model()).abs() < 1e-9);
    assert_eq!((s.x_m, s.v_m_s, s.p1_pa), (0.25, 0.0, 1.0e5));
}

/// The largest position error of the fixed 0.1 ms step against a step 100× finer, over 3 s: a
/// slow 0.3 V sine (the velocity through zero, where the friction is fastest), then 10 V from
/// t = 1 s into the top stop (a chamber small and its check valve open).
fn error_against_a_finer_step_m(params: &PlantParams) -> f64 {
    let mut coarse = Plant::new(Model::new(params.clone()).unwrap());
    let mut fine = Plant::new(Model::new(params.clone()).unwrap());
    let mut worst = 0.0f64;
    for i in 0..30_000 {
        let t = i as f64 * DEFAULT_STEP_S;
        let u = 0.3 * (2.0 * std::f64::consts::PI * t / 1.5).sin() + if t > 1.0 { 10.0 } else { 0.0 };
        let a = coarse.step(u, 0.0, DEFAULT_STEP_S);
        for _ in 0..100 {
            fine.step(u, 0.0, DEFAULT_STEP_S / 100.0);
        }
        worst = worst.max((a.x_m - fine.state().x_m).abs());
    }
    worst
}

/// `Model::check_fixed_step` marks where the step stops following the physics: for the
/// friction, its bound is m = 9.28 kg with the default b2 and v_s. Just inside it the step is
/// within 0.1 µm of a 100× finer one (the sensor's resolution is 1 µm); outside it, it is not.
#[test]
fn the_stiffness_bound_is_where_the_step_stops_following() {
    let at = |m_kg: f64| PlantParams { m_kg, ..PlantParams::default() };
    let check = |p: &PlantParams| Model::new(p.clone()).unwrap().check_fixed_step(DEFAULT_STEP_S);
    assert!(check(&at(9.5)).is_ok());
    let inside = error_against_a_finer_step_m(&at(9.5));
    assert!(inside < 1e-7, "m = 9.5 kg: {inside} m");
    for m_kg in [8.0, 5.0] {
        assert!(check(&at(m_kg)).is_err());
        let outside = error_against_a_finer_step_m(&at(m_kg));
        assert!(outside > 5e-7, "m = {m_kg} kg: {outside} m");
    }
    let defaults = error_against_a_finer_step_m(&PlantParams::default());
    assert!(defaults < 1e-6, "defaults: {defaults} m");
}
