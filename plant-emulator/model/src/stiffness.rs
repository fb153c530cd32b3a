//! Whether the fixed RK4 step can follow a model at all, checked before a run.
//!
//! RK4 is stable on dy/dt = λ·y while h·λ stays inside its stability region: down to
//! h·λ ≈ −2.785 on the real axis, and |h·ω| ≤ 2·√2 for an undamped oscillation. Past it the step
//! does not slow the dynamics down, it makes them up: a piston of 5 kg with the default Coulomb
//! smoothing integrates without a NaN, but its velocity near zero is off by 1.6 mm/s and its
//! position by 22 µm against a step 100× finer (README, "The plant"), and further out the state
//! leaves the finite numbers. So a run checks, from the parameters alone, the model's fastest
//! rates at their worst over the stroke (each linearised where it is fastest) and refuses one that
//! the step cannot follow, naming the parameter to change. The run-time check for a non-finite
//! state stays for what this linear check cannot see.
//!
//! The modes are checked one by one first, so that the error can name the parameter to change,
//! and then as the coupled (v, p1, p2) linearisation at both ends of the stroke: a set with every
//! mode just inside its bound and two of them close in rate can leave the region together (a
//! review found one: m = 0.215 kg, v_s = 0.0454 m/s, dp_tr = 1.91e6 Pa).

use nalgebra::{Complex, Matrix3, Schur};

use crate::{Model, PlantError};

/// The largest h·λ of a real decaying mode RK4 integrates stably (the region reaches 2.785).
pub const RK4_REAL_AXIS_LIMIT: f64 = 2.78;
/// The largest h·ω of an undamped oscillation RK4 integrates stably (2·√2 = 2.828).
pub const RK4_IMAGINARY_AXIS_LIMIT: f64 = 2.82;
/// An advised value aims this far inside the limit, so that it passes once rounded and printed.
const ADVICE_MARGIN: f64 = 0.999;

/// The orifice law's largest slope dQ/dΔp per unit of C_d·A·sqrt(2/ρ): at Δp = 0, where
/// Δp/(Δp² + dp_tr²)^(1/4) has the slope 1/sqrt(dp_tr), the laminar end of the regularised law.
fn orifice_slope_per_k_area(dp_tr_pa: f64) -> f64 {
    1.0 / dp_tr_pa.sqrt()
}

impl Model {
    /// A model of `params` that the fixed step `h_s` can follow: [`Model::new`], then
    /// [`Model::check_fixed_step`]. What every caller that integrates the user's parameters builds.
    pub fn for_fixed_step(params: crate::PlantParams, h_s: f64) -> Result<Self, PlantError> {
        let model = Model::new(params)?;
        model.check_fixed_step(h_s)?;
        Ok(model)
    }

    /// The two ends of the stroke, where the pressure and oscillation rates are fastest.
    fn stroke_ends(&self) -> [f64; 2] {
        [0.0, self.params.l_m]
    }

    /// Chamber volumes V1 and V2 with the piston at `x_m`, m³.
    fn chamber_volumes_m3(&self, x_m: f64) -> (f64, f64) {
        let p = &self.params;
        (p.v10_m3 + self.a1_m2 * x_m, p.v20_m3 + self.a2_m2 * (p.l_m - x_m))
    }

    /// The flow per pascal of a valve at the laminar end of its law with the transition at
    /// `dp_tr_pa` (the larger of A_cv and A_rv: at most one of a chamber's is open), m³/(s·Pa).
    fn laminar_valve_m3_s_pa(&self, dp_tr_pa: f64) -> f64 {
        let p = &self.params;
        p.c_d * (2.0 / p.rho_kg_m3).sqrt() * p.a_cv_m2.max(p.a_rv_m2) * orifice_slope_per_k_area(dp_tr_pa)
    }

    /// The smoothed Coulomb and viscous friction's rate at v = 0, (b1 + b2/v_s)/m, 1/s.
    fn friction_rate_per_s(&self) -> f64 {
        let p = &self.params;
        (p.b1_n_s_per_m + p.b2_n / p.v_s_m_per_s) / p.m_kg
    }

    /// The fastest decay of the chamber pressures at piston position `x_m`: the 2×2 block of
    /// the Jacobian in (p1, p2), with a valve open at its laminar slope on each chamber and the
    /// leakage between them, 1/s.
    fn pressure_rate_per_s(&self, x_m: f64, dp_tr_pa: f64) -> f64 {
        let p = &self.params;
        let (v1, v2) = self.chamber_volumes_m3(x_m);
        let valve = self.laminar_valve_m3_s_pa(dp_tr_pa);
        let (a1, a2) = (p.beta_e_pa * valve / v1, p.beta_e_pa * valve / v2);
        let (c1, c2) = (p.beta_e_pa * p.c_li_m3_per_s_pa / v1, p.beta_e_pa * p.c_li_m3_per_s_pa / v2);
        // eigenvalues of −[[a1 + c1, −c1], [−c2, a2 + c2]]: real (c1·c2 ≥ 0), the larger
        // magnitude taken; written without trace² − 4·det, which cancels to NaN once it overflows
        let (d1, d2) = (a1 + c1, a2 + c2);
        let rate = (d1 + d2) / 2.0 + (((d1 - d2) / 2.0).powi(2) + c1 * c2).sqrt();
        if rate.is_nan() {
            f64::INFINITY
        } else {
            rate
        }
    }

    /// The oil columns' natural frequency with the piston at `x_m`,
    /// sqrt(β_e/m · (A1²/V1 + A2²/V2)), rad/s.
    fn hydraulic_frequency_rad_s(&self, x_m: f64) -> f64 {
        let p = &self.params;
        let (v1, v2) = self.chamber_volumes_m3(x_m);
        (p.beta_e_pa / p.m_kg * (self.a1_m2 * self.a1_m2 / v1 + self.a2_m2 * self.a2_m2 / v2)).sqrt()
    }

    /// Refuses a model the fixed step `h_s` cannot follow: the smoothed Coulomb friction near
    /// v = 0, the chamber pressures' relaxation through the valves and the leakage, and the oil
    /// columns' oscillation, each at its fastest over the stroke (the pressure and oscillation
    /// terms are convex in x, so at an end). The error names the mode and what to change.
    pub fn check_fixed_step(&self, h_s: f64) -> Result<(), PlantError> {
        let p = &self.params;
        let ends = self.stroke_ends();
        let friction = self.friction_rate_per_s();
        if h_s * friction > RK4_REAL_AXIS_LIMIT {
            // the v_s at which the friction's rate is just inside the limit (the margin keeps the
            // printed value inside too), if the viscous part leaves room
            let room = p.m_kg * RK4_REAL_AXIS_LIMIT * ADVICE_MARGIN / h_s - p.b1_n_s_per_m;
            let advice = if room > 0.0 && (p.b2_n / room).is_finite() {
                format!(
                    "raise v_s to at least {} m/s (the smoothing of sign(v), not a property of the rig), or check \
                     m (kg) and b2 (N)",
                    round_up(p.b2_n / room)
                )
            } else {
                "check m (kg) and b1 (N·s/m): the viscous friction alone is too fast".to_string()
            };
            return Err(too_stiff("the smoothed Coulomb friction near v = 0, (b1 + b2/v_s)/m", friction, h_s, advice));
        }
        let (x_worst, pressure) = ends
            .iter()
            .map(|&x| (x, self.pressure_rate_per_s(x, p.dp_tr_pa)))
            .fold((0.0, 0.0), |worst, this| if this.1 > worst.1 { this } else { worst });
        if h_s * pressure > RK4_REAL_AXIS_LIMIT {
            let advice = match self.dp_tr_to_follow(h_s) {
                Some(dp_tr) => format!(
                    "raise dp_tr to at least {} Pa (the orifice law's laminar regularisation, not a property of \
                     the rig), or check beta_e (Pa), A_cv and A_rv (m²)",
                    round_up(dp_tr)
                ),
                None => "check C_Li (m³/(s·Pa)) and beta_e (Pa): the leakage alone is too fast".to_string(),
            };
            let mode = format!(
                "the chamber pressures' relaxation at x = {x_worst} m (the valves' laminar flow near Δp = 0 and the \
                 leakage C_Li)"
            );
            return Err(too_stiff(&mode, pressure, h_s, advice));
        }
        let omega = ends.iter().map(|&x| self.hydraulic_frequency_rad_s(x)).fold(0.0, f64::max);
        if h_s * omega > RK4_IMAGINARY_AXIS_LIMIT {
            return Err(PlantError::TooStiff {
                mode: "the oil columns' natural frequency, sqrt(beta_e/m·(A1²/V1 + A2²/V2))".into(),
                rate: omega,
                unit: "rad/s",
                h_s,
                h_rate: h_s * omega,
                limit: RK4_IMAGINARY_AXIS_LIMIT,
                advice: "check beta_e (Pa), m (kg), V10 and V20 (m³)".into(),
            });
        }
        // each mode within its bound, the three together: two modes close in rate can still leave
        // the region as a pair
        for x in ends {
            let Some((lambda, radius)) = self.coupled_mode_outside(x, h_s) else { continue };
            return Err(PlantError::TooStiff {
                mode: format!(
                    "the friction, the oil column and the chamber pressures coupled at x = {x} m (each within its own \
                     bound; the fastest mode {:.3e}{:+.3e}i 1/s)",
                    lambda.re, lambda.im
                ),
                rate: lambda.norm(),
                unit: "1/s",
                h_s,
                h_rate: h_s * lambda.norm(),
                limit: (radius * 100.0).floor() / 100.0,
                advice: "raise v_s or dp_tr (the two regularisations), or check m (kg) and beta_e (Pa)".into(),
            });
        }
        Ok(())
    }

    /// The linearisation in (v, p1, p2) at v = 0 with the piston at `x_m`, a valve at its
    /// laminar slope on each chamber: an eigenvalue λ whose RK4 gain over `h_s` exceeds 1, with
    /// the |h·λ| at which RK4's region ends in λ's direction. `None` when every mode is inside.
    fn coupled_mode_outside(&self, x_m: f64, h_s: f64) -> Option<(Complex<f64>, f64)> {
        let p = &self.params;
        let (v1, v2) = self.chamber_volumes_m3(x_m);
        let valve = self.laminar_valve_m3_s_pa(p.dp_tr_pa);
        let (beta, c_li, m) = (p.beta_e_pa, p.c_li_m3_per_s_pa, p.m_kg);
        // pressures in units of sqrt(β·m/V1) Pa, so that the velocity–pressure couplings
        // (A/m against β·A/V) are of one size for the eigenvalue solver; the eigenvalues do not move
        let s = (beta * m / v1).sqrt();
        let jacobian = Matrix3::new(
            -self.friction_rate_per_s(),
            self.a1_m2 / m * s,
            -self.a2_m2 / m * s,
            -beta * self.a1_m2 / v1 / s,
            -beta / v1 * (valve + c_li),
            beta * c_li / v1,
            beta * self.a2_m2 / v2 / s,
            beta * c_li / v2,
            -beta / v2 * (valve + c_li),
        );
        if !jacobian.iter().all(|j| j.is_finite()) {
            // only reached past the modes' own bounds, which the caller has refused already
            return None;
        }
        // a bounded number of QR sweeps (nalgebra's own `complex_eigenvalues` has none); a 3×3
        // this well scaled converges in a handful, and one that did not leaves the checks above
        let schur = Schur::try_new(jacobian, f64::EPSILON, 1000)?;
        schur
            .complex_eigenvalues()
            .iter()
            .map(|&lambda| (lambda, rk4_gain(lambda * h_s)))
            .filter(|&(_, gain)| gain > 1.0 + 1e-12)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(lambda, _)| (lambda, region_radius(lambda.arg())))
    }

    /// The smallest dp_tr at which the pressures at both ends of the stroke are within the
    /// limit, or `None` when the leakage alone is beyond it (the rate falls as dp_tr grows,
    /// towards the leakage's; which end is worst can change on the way).
    fn dp_tr_to_follow(&self, h_s: f64) -> Option<f64> {
        let limit = RK4_REAL_AXIS_LIMIT * ADVICE_MARGIN;
        let within = |dp_tr: f64| self.stroke_ends().iter().all(|&x| h_s * self.pressure_rate_per_s(x, dp_tr) <= limit);
        let mut hi = self.params.dp_tr_pa;
        for _ in 0..200 {
            if within(hi) || !hi.is_finite() {
                break;
            }
            hi *= 2.0;
        }
        if !(hi.is_finite() && within(hi)) {
            return None;
        }
        let mut lo = self.params.dp_tr_pa;
        for _ in 0..100 {
            let mid = (lo + hi) / 2.0;
            if within(mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(hi)
    }
}

/// RK4's gain over one step on dy/dt = λ·y, |1 + z + z²/2 + z³/6 + z⁴/24| for z = h·λ: a mode
/// grows, whatever its physics, where it exceeds 1.
fn rk4_gain(z: Complex<f64>) -> f64 {
    (Complex::new(1.0, 0.0) + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))).norm()
}

/// How far RK4's stability region reaches from 0 in the direction `angle` (rad): 2.785 along
/// the negative real axis, 2.828 along the imaginary one.
fn region_radius(angle: f64) -> f64 {
    let direction = Complex::from_polar(1.0, angle);
    let (mut inside, mut outside) = (0.0, 4.0);
    for _ in 0..60 {
        let r = (inside + outside) / 2.0;
        if rk4_gain(direction * r) <= 1.0 {
            inside = r;
        } else {
            outside = r;
        }
    }
    inside
}

fn too_stiff(mode: &str, rate: f64, h_s: f64, advice: String) -> PlantError {
    PlantError::TooStiff {
        mode: mode.into(),
        rate,
        unit: "1/s",
        h_s,
        h_rate: h_s * rate,
        limit: RK4_REAL_AXIS_LIMIT,
        advice,
    }
}

/// `x` (positive and finite: the callers check) rounded up to four significant digits and written
/// out, so that an advised value passes as printed: 0.001262, 14480.
fn round_up(x: f64) -> String {
    let exponent = x.log10().floor();
    let unit = 10f64.powf(exponent - 3.0);
    let rounded = (x / unit).ceil() * unit;
    if (-5.0..6.0).contains(&exponent) {
        format!("{:.*}", (3.0 - exponent).max(0.0) as usize, rounded)
    } else {
        format!("{rounded:.3e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PlantParams, DEFAULT_STEP_S};

    fn check(params: PlantParams) -> Result<(), PlantError> {
        Model::new(params).unwrap().check_fixed_step(DEFAULT_STEP_S)
    }

    fn advice(e: PlantError) -> String {
        match e {
            PlantError::TooStiff { advice, .. } => advice,
            other => panic!("{other:?}"),
        }
    }

    /// The number after "at least" in an advice.
    fn advised(advice: &str) -> f64 {
        advice.split("at least ").nth(1).and_then(|s| s.split(' ').next()).unwrap().parse().unwrap()
    }

    #[test]
    fn advised_values_are_rounded_up_and_written_out() {
        assert_eq!(round_up(0.00126199), "0.001262");
        assert_eq!(round_up(14471.3), "14480");
        assert_eq!(round_up(2.5), "2.500");
        assert_eq!(round_up(123456.0), "123500");
        assert_eq!(round_up(1.23456e9), "1.235e9");
        assert_eq!(round_up(1.23456e-7), "1.235e-7");
    }

    /// Cases a review found where the advice, copied as printed, was refused again: a v_s solved
    /// exactly at the limit, and a dp_tr that cleared one end of the stroke but not the other.
    #[test]
    fn advice_copied_as_printed_passes_at_the_edges() {
        let d = PlantParams::default;
        let light = PlantParams { m_kg: 100.0, b1_n_s_per_m: 0.0, b2_n: 139.0, v_s_m_per_s: 1.0e-5, ..d() };
        let v_s = advised(&advice(check(light.clone()).unwrap_err()));
        assert_eq!(check(PlantParams { v_s_m_per_s: v_s, ..light }), Ok(()));
        let small_chambers =
            PlantParams { beta_e_pa: 4.09e9, c_li_m3_per_s_pa: 5.39e-11, v10_m3: 3.66e-5, v20_m3: 3.66e-5, ..d() };
        let dp_tr = advised(&advice(check(small_chambers.clone()).unwrap_err()));
        assert_eq!(check(PlantParams { dp_tr_pa: dp_tr, ..small_chambers }), Ok(()));
        // values at the edge of what validation lets through are refused, their advice a number
        let edges =
            [PlantParams { b2_n: 1.0e300, ..d() }, PlantParams { beta_e_pa: 1.0e300, dp_tr_pa: 1.0e300, ..d() }];
        for p in edges {
            let text = advice(check(p).unwrap_err());
            assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
        }
    }

    #[test]
    fn the_defaults_and_the_named_robustness_cases_pass() {
        let d = PlantParams::default;
        for p in [
            d(),
            PlantParams { b2_n: 516.0, ..d() },
            PlantParams { b1_n_s_per_m: 100.0, ..d() },
            PlantParams { beta_e_pa: 5.34e8 * 0.7, ..d() },
            PlantParams { beta_e_pa: 5.34e8 * 1.3, ..d() },
            PlantParams { c_li_m3_per_s_pa: 1.0e-12, ..d() },
            PlantParams { m_kg: 100.0, ..d() },
            // the Monte Carlo's lightest mass with its largest Coulomb friction
            PlantParams { m_kg: 40.0, b2_n: 516.0, ..d() },
        ] {
            assert_eq!(check(p.clone()), Ok(()), "{p:?}");
        }
    }

    /// The friction's rate 258/(m·0.001) meets 2.78/0.1 ms at m = 9.28 kg; measured against a
    /// step 100× finer, m = 9.5 kg follows (13 nm) and m = 9 kg does not (57 nm, 1.25 µm at 8 kg).
    #[test]
    fn a_light_piston_is_refused_and_the_advised_v_s_passes() {
        assert_eq!(check(PlantParams { m_kg: 9.5, ..PlantParams::default() }), Ok(()));
        let e = check(PlantParams { m_kg: 9.0, ..PlantParams::default() }).unwrap_err();
        assert!(e.to_string().contains("Coulomb friction"), "{e}");
        let v_s = advised(&advice(e));
        assert!(v_s > 1.0e-3 && v_s < 1.1e-3, "{v_s}");
        assert_eq!(check(PlantParams { m_kg: 9.0, v_s_m_per_s: v_s, ..PlantParams::default() }), Ok(()));
        assert!(check(PlantParams { m_kg: 9.0, v_s_m_per_s: v_s * 0.99, ..PlantParams::default() }).is_err());
        // just over the bound, h·rate is not printed as the limit itself
        let e = check(PlantParams { m_kg: 9.279, ..PlantParams::default() }).unwrap_err().to_string();
        assert!(e.contains("h·rate = 2.7805 where RK4 follows up to 2.78"), "{e}");
        // viscous friction alone beyond the step: no v_s helps
        let e = check(PlantParams { m_kg: 1.0, b1_n_s_per_m: 1.0e5, ..PlantParams::default() }).unwrap_err();
        assert!(advice(e).contains("viscous"));
    }

    #[test]
    fn a_stiff_oil_is_refused_and_the_advised_dp_tr_passes() {
        let stiff = PlantParams { beta_e_pa: 2.0e9, ..PlantParams::default() };
        let e = check(stiff.clone()).unwrap_err();
        assert!(e.to_string().contains("x = 0.5 m"), "{e}");
        let dp_tr = advised(&advice(e));
        assert!(dp_tr > 1.0e4 && dp_tr < 4.0e4, "{dp_tr}");
        assert_eq!(check(PlantParams { dp_tr_pa: dp_tr, ..stiff.clone() }), Ok(()));
        assert!(check(PlantParams { dp_tr_pa: dp_tr * 0.98, ..stiff }).is_err());
    }

    /// C_Li typed in the wrong unit: measured, 1.5e-8 is where the state runs away (1e300 m/s)
    /// at the end stop, 1.2e-8 still follows; the valves at their laminar slope make the bound a
    /// little tighter, and no dp_tr helps.
    #[test]
    fn a_leakage_beyond_the_step_is_refused_whatever_dp_tr() {
        assert_eq!(check(PlantParams { c_li_m3_per_s_pa: 1.0e-9, ..PlantParams::default() }), Ok(()));
        for c_li in [1.5e-8, 1.0] {
            let e = check(PlantParams { c_li_m3_per_s_pa: c_li, ..PlantParams::default() }).unwrap_err();
            assert!(advice(e).contains("leakage alone"), "{c_li}");
        }
    }

    #[test]
    fn rk4s_region_reaches_its_textbook_bounds() {
        assert!((region_radius(std::f64::consts::PI) - 2.785).abs() < 1e-3);
        assert!((region_radius(std::f64::consts::FRAC_PI_2) - 2.828).abs() < 1e-3);
        assert!(RK4_REAL_AXIS_LIMIT < region_radius(std::f64::consts::PI));
        assert!(RK4_IMAGINARY_AXIS_LIMIT < region_radius(std::f64::consts::FRAC_PI_2));
    }

    /// A review's set whose modes each pass their own bound but leave RK4's region together.
    #[test]
    fn modes_that_pass_one_by_one_are_refused_together() {
        let coupled = PlantParams {
            m_kg: 0.215,
            v_s_m_per_s: 0.0454,
            dp_tr_pa: 1.91e6,
            a_cv_m2: 1.25e-7,
            beta_e_pa: 2.09e9,
            c_li_m3_per_s_pa: 1e-10,
            v10_m3: 3.2e-5,
            v20_m3: 4.9e-4,
            ..PlantParams::default()
        };
        // one by one: h·λ of 2.64 (friction), 2.08 (pressures) and 2.20 (oil column), each inside;
        // the error is the coupled check's, which comes after them
        let e = check(coupled.clone()).unwrap_err();
        assert!(e.to_string().contains("coupled at x = 0 m"), "{e}");
        assert!(advice(e).contains("raise v_s or dp_tr"));
        // raising v_s as advised brings it inside
        assert_eq!(check(PlantParams { v_s_m_per_s: 0.2, ..coupled }), Ok(()));
    }

    /// Without valves and leakage the oil columns' oscillation is what the step meets first.
    #[test]
    fn an_oil_column_too_fast_for_the_step_is_refused() {
        let no_valves = PlantParams { a_cv_m2: 0.0, a_rv_m2: 0.0, c_li_m3_per_s_pa: 0.0, ..PlantParams::default() };
        assert_eq!(check(PlantParams { beta_e_pa: 1.0e12, ..no_valves.clone() }), Ok(()));
        let e = check(PlantParams { beta_e_pa: 1.0e15, ..no_valves }).unwrap_err();
        assert!(e.to_string().contains("natural frequency"), "{e}");
    }
}
