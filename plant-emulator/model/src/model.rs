//! The EHPS dynamics as a derivative function (`shared/ehps-model.md`, "Equations"), separate from
//! the integrator.

use nalgebra::Vector4;

use crate::{PlantError, PlantParams};

/// The plant state in SI units, pressures absolute.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantState {
    /// Piston position, 0 (retracted) .. L.
    pub x_m: f64,
    /// Piston velocity.
    pub v_m_s: f64,
    /// Bore-side pressure.
    pub p1_pa: f64,
    /// Rod-side pressure.
    pub p2_pa: f64,
}

impl PlantState {
    /// Every component finite: false once an integration has diverged (NaN or ±∞), which no end
    /// stop or sensor saturation undoes.
    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.v_m_s.is_finite() && self.p1_pa.is_finite() && self.p2_pa.is_finite()
    }

    /// As the integrator's vector [x, v, p1, p2].
    pub fn to_vector(self) -> Vector4<f64> {
        Vector4::new(self.x_m, self.v_m_s, self.p1_pa, self.p2_pa)
    }

    /// From the integrator's vector [x, v, p1, p2].
    pub fn from_vector(y: &Vector4<f64>) -> Self {
        Self { x_m: y[0], v_m_s: y[1], p1_pa: y[2], p2_pa: y[3] }
    }

    /// The lower of the two chamber pressures, Pa, or `None` when it is not finite (a diverged
    /// state is reported as such, not as a pressure; `min` passes over one NaN). What the
    /// below-vacuum record and the emulator's live warning both read.
    pub fn lower_chamber_pressure_pa(&self) -> Option<f64> {
        Some(self.p1_pa.min(self.p2_pa)).filter(|p| p.is_finite())
    }

    /// The load force x3 = p1·A1 − p2·A2 (the paper's third state).
    pub fn load_force_n(&self, model: &Model) -> f64 {
        self.p1_pa * model.a1_m2 - self.p2_pa * model.a2_m2
    }
}

/// Per-chamber pieces of dx3/dt (see [`Model::chamber_terms`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamberTerms {
    /// β_e·A1/V1, N/m³.
    pub k1: f64,
    /// β_e·A2/V2, N/m³.
    pub k2: f64,
    /// Chamber 1 net inflow apart from the pump: −A1·v + Q_cv1 − Q_rv1 − Q_Li.
    pub q1_m3_s: f64,
    /// Chamber 2 net inflow apart from the pump: A2·v + Q_cv2 − Q_rv2 + Q_Li.
    pub q2_m3_s: f64,
    /// η·D·K_dr.
    pub pump_m3_s_per_v: f64,
}

/// Validated parameters with the derived constants the derivative needs on every call.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// The parameters this model was built from.
    pub params: PlantParams,
    /// Bore-side area A1.
    pub a1_m2: f64,
    /// Rod-side area A2.
    pub a2_m2: f64,
    /// C_d·sqrt(2/ρ): the orifice law's coefficient per unit area.
    orifice_k: f64,
    /// η·D·K_dr: pump flow per volt.
    pump_q_per_v: f64,
    dp_tr_sq: f64,
}

impl Model {
    /// Validates the parameters and precomputes the constants.
    pub fn new(params: PlantParams) -> Result<Self, PlantError> {
        params.validate()?;
        Ok(Self {
            a1_m2: params.a1_m2(),
            a2_m2: params.a2_m2(),
            orifice_k: params.c_d * (2.0 / params.rho_kg_m3).sqrt(),
            pump_q_per_v: params.eta * params.d_m3_per_rad * params.k_dr_rad_s_per_v,
            dp_tr_sq: params.dp_tr_pa * params.dp_tr_pa,
            params,
        })
    }

    /// The initial state of the specification: mid-stroke at rest, p1 = P_t and p2 = P_t·A1/A2 so
    /// that the pressure forces balance.
    pub fn initial_state(&self) -> PlantState {
        PlantState {
            x_m: 0.25_f64.min(self.params.l_m / 2.0),
            v_m_s: 0.0,
            p1_pa: self.params.p_t_pa,
            p2_pa: self.params.p_t_pa * self.a1_m2 / self.a2_m2,
        }
    }

    /// Pump flow Q_p = η·D·K_dr·u, positive from the rod side into the bore side.
    pub fn pump_flow_m3_s(&self, u_v: f64) -> f64 {
        self.pump_q_per_v * u_v
    }

    /// The regularised orifice law C_d·A·sqrt(2/ρ)·dp/(dp² + dp_tr²)^(1/4): the square-root law
    /// far from zero, linear (laminar) near it, so its slope stays finite and RK4 stays stable
    /// at h = 0.1 ms.
    #[inline(always)]
    fn orifice(&self, area_m2: f64, dp_pa: f64) -> f64 {
        if dp_pa <= 0.0 || area_m2 == 0.0 {
            return 0.0;
        }
        self.orifice_k * area_m2 * dp_pa / (dp_pa * dp_pa + self.dp_tr_sq).sqrt().sqrt()
    }

    /// The pieces of the load-force dynamics, per chamber: dx3/dt = k1·q1 − k2·q2 + (k1 + k2)·η·D·K_dr·u
    /// with k_i = β_e·A_i/V_i and q_i each chamber's net inflow apart from the pump (m³/s).
    pub fn chamber_terms(&self, x_m: f64, v_m_s: f64, p1_pa: f64, p2_pa: f64) -> ChamberTerms {
        let p = &self.params;
        let q_li = p.c_li_m3_per_s_pa * (p1_pa - p2_pa);
        let x = x_m.clamp(0.0, p.l_m);
        ChamberTerms {
            k1: p.beta_e_pa * self.a1_m2 / (p.v10_m3 + self.a1_m2 * x),
            k2: p.beta_e_pa * self.a2_m2 / (p.v20_m3 + self.a2_m2 * (p.l_m - x)),
            q1_m3_s: -self.a1_m2 * v_m_s + self.orifice(p.a_cv_m2, p.p_t_pa - p1_pa)
                - self.orifice(p.a_rv_m2, p1_pa - p.p_rv_pa)
                - q_li,
            q2_m3_s: self.a2_m2 * v_m_s + self.orifice(p.a_cv_m2, p.p_t_pa - p2_pa)
                - self.orifice(p.a_rv_m2, p2_pa - p.p_rv_pa)
                + q_li,
            pump_m3_s_per_v: self.pump_q_per_v,
        }
    }

    /// The load-force dynamics in the paper's form (eq. 12 with the model page's corrections):
    /// dx3/dt = f3 + g3·u for x3 = p1·A1 − p2·A2, evaluated at a state. Returns (f3 in N/s, g3 in
    /// N/(s·V)). The model-based controller calls this with its nominal parameters.
    pub fn load_force_dynamics(&self, x_m: f64, v_m_s: f64, p1_pa: f64, p2_pa: f64) -> (f64, f64) {
        let c = self.chamber_terms(x_m, v_m_s, p1_pa, p2_pa);
        (c.k1 * c.q1_m3_s - c.k2 * c.q2_m3_s, (c.k1 + c.k2) * c.pump_m3_s_per_v)
    }

    /// dy/dt for y = [x, v, p1, p2] at command `u_v` (already saturated) and external load
    /// `f_ext_n`. At an end stop a force pushing into the stop produces no motion.
    pub fn derivative(&self, y: &Vector4<f64>, u_v: f64, f_ext_n: f64) -> Vector4<f64> {
        let [dx, dv, dp1, dp2] = self.rates(&[y[0], y[1], y[2], y[3]], self.pump_flow_m3_s(u_v), f_ext_n);
        Vector4::new(dx, dv, dp1, dp2)
    }

    /// [`Self::derivative`] on an array, with the pump flow `q_p` computed once per step by the
    /// caller: what [`crate::Plant::step`] runs four times a step. The same operations in the same
    /// order, so both give the same bits.
    #[inline(always)]
    pub(crate) fn rates(&self, y: &[f64; 4], q_p: f64, f_ext_n: f64) -> [f64; 4] {
        let p = &self.params;
        let [x, v, p1, p2] = *y;
        let q_cv1 = self.orifice(p.a_cv_m2, p.p_t_pa - p1);
        let q_cv2 = self.orifice(p.a_cv_m2, p.p_t_pa - p2);
        let q_rv1 = self.orifice(p.a_rv_m2, p1 - p.p_rv_pa);
        let q_rv2 = self.orifice(p.a_rv_m2, p2 - p.p_rv_pa);
        let q_li = p.c_li_m3_per_s_pa * (p1 - p2);
        let v1 = p.v10_m3 + self.a1_m2 * x;
        let v2 = p.v20_m3 + self.a2_m2 * (p.l_m - x);
        let force =
            p1 * self.a1_m2 - p2 * self.a2_m2 - p.b1_n_s_per_m * v - p.b2_n * (v / p.v_s_m_per_s).tanh() - f_ext_n;
        let mut dx = v;
        let mut dv = force / p.m_kg;
        // End stops: held against the stop, the piston neither moves nor accelerates into it.
        let at_bottom = x <= 0.0 && v <= 0.0;
        let at_top = x >= p.l_m && v >= 0.0;
        if (at_bottom && dv < 0.0) || (at_top && dv > 0.0) {
            dv = 0.0;
        }
        if at_bottom || at_top {
            dx = 0.0;
        }
        let dp1 = p.beta_e_pa / v1 * (q_p - self.a1_m2 * dx + q_cv1 - q_rv1 - q_li);
        let dp2 = p.beta_e_pa / v2 * (-q_p + self.a2_m2 * dx + q_cv2 - q_rv2 + q_li);
        [dx, dv, dp1, dp2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn load_force_dynamics_agree_with_the_derivative() {
        let model = Model::new(PlantParams::default()).unwrap();
        for (x, v, p1, p2, u) in
            [(0.25, 0.05, 30.0e5, 40.0e5, 2.0), (0.1, -0.08, 0.9e5, 101.2e5, -6.0), (0.45, 0.0, 1.0e5, 0.95e5, 0.5)]
        {
            let d = model.derivative(&Vector4::new(x, v, p1, p2), u, 0.0);
            let x3_dot = d[2] * model.a1_m2 - d[3] * model.a2_m2;
            let (f3, g3) = model.load_force_dynamics(x, v, p1, p2);
            assert!((f3 + g3 * u - x3_dot).abs() <= 1e-9 * x3_dot.abs().max(1.0), "{x3_dot} vs {}", f3 + g3 * u);
        }
        // the scales quoted on the model page: g3 about 3e4 N/(s·V) at mid-stroke
        let (_, g3) = model.load_force_dynamics(0.25, 0.0, 1e5, 1e5);
        assert!((2.5e4..3.5e4).contains(&g3), "{g3}");
    }
}
