//! Plant parameters with the names of `shared/ehps-model.md` (its Table 1 and the project's
//! defaults), overridable from TOML, validated before use.

use serde::{Deserialize, Serialize};

use crate::PlantError;

/// Every parameter of the EHPS model. Field names carry units; the serialised names are the model
/// page's (`beta_e`, `C_Li`, `F_ext`, …), so a `PLANT.toml` reads like the specification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Moving mass m.
    #[serde(rename = "m")]
    pub m_kg: f64,
    /// Viscous friction b1.
    #[serde(rename = "b1")]
    pub b1_n_s_per_m: f64,
    /// Coulomb friction b2.
    #[serde(rename = "b2")]
    pub b2_n: f64,
    /// Effective bulk modulus β_e.
    #[serde(rename = "beta_e")]
    pub beta_e_pa: f64,
    /// Bore diameter D1: A1 = π·D1²/4.
    #[serde(rename = "D1")]
    pub d1_m: f64,
    /// Rod diameter D2: A2 = π·(D1² − D2²)/4.
    #[serde(rename = "D2")]
    pub d2_m: f64,
    /// Chamber 1 dead volume V10.
    #[serde(rename = "V10")]
    pub v10_m3: f64,
    /// Chamber 2 dead volume V20.
    #[serde(rename = "V20")]
    pub v20_m3: f64,
    /// Stroke L.
    #[serde(rename = "L")]
    pub l_m: f64,
    /// Pump displacement D.
    #[serde(rename = "D")]
    pub d_m3_per_rad: f64,
    /// Driver gain K_dr: ω = K_dr·u.
    #[serde(rename = "K_dr")]
    pub k_dr_rad_s_per_v: f64,
    /// Pump volumetric efficiency η.
    #[serde(rename = "eta")]
    pub eta: f64,
    /// Command saturation |u| ≤ u_max.
    #[serde(rename = "u_max")]
    pub u_max_v: f64,
    /// Discharge coefficient C_d.
    #[serde(rename = "C_d")]
    pub c_d: f64,
    /// Oil density ρ.
    #[serde(rename = "rho")]
    pub rho_kg_m3: f64,
    /// Tank pressure P_t (absolute).
    #[serde(rename = "P_t")]
    pub p_t_pa: f64,
    /// Check-valve opening area A_cv.
    #[serde(rename = "A_cv")]
    pub a_cv_m2: f64,
    /// Relief-valve opening area A_rv.
    #[serde(rename = "A_rv")]
    pub a_rv_m2: f64,
    /// Relief-valve cracking pressure P_rv (absolute; the default is P_t + 1.0e7 for the default
    /// P_t, and it is not recomputed when only P_t is overridden).
    #[serde(rename = "P_rv")]
    pub p_rv_pa: f64,
    /// Laminar transition of the orifice law dp_tr: a regularisation for the fixed step, which a
    /// stiffer oil or larger valves may need raised ([`crate::Model::check_fixed_step`] says how far).
    #[serde(rename = "dp_tr")]
    pub dp_tr_pa: f64,
    /// Internal leakage coefficient C_Li, chamber 1 → 2.
    #[serde(rename = "C_Li")]
    pub c_li_m3_per_s_pa: f64,
    /// Coulomb friction smoothing v_s: tanh(v/v_s) for sign(v), which a lighter piston may need
    /// raised ([`crate::Model::check_fixed_step`] says how far).
    #[serde(rename = "v_s")]
    pub v_s_m_per_s: f64,
    /// Constant external load F_ext (scenarios may replace it with a profile).
    #[serde(rename = "F_ext")]
    pub f_ext_n: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        let p_t_pa = 1.0e5;
        Self {
            m_kg: 50.0,
            b1_n_s_per_m: 1.0,
            b2_n: 258.0,
            beta_e_pa: 5.34e8,
            d1_m: 0.04,
            d2_m: 0.028,
            v10_m3: 4.375e-4,
            v20_m3: 2.88e-4,
            l_m: 0.5,
            d_m3_per_rad: 5.83e-7,
            k_dr_rad_s_per_v: 10.0 * std::f64::consts::PI,
            eta: 0.95,
            u_max_v: 10.0,
            c_d: 0.62,
            rho_kg_m3: 850.0,
            p_t_pa,
            a_cv_m2: 2.0e-5,
            a_rv_m2: 1.0e-5,
            p_rv_pa: p_t_pa + 1.0e7,
            dp_tr_pa: 1.0e4,
            c_li_m3_per_s_pa: 1.0e-13,
            v_s_m_per_s: 1.0e-3,
            f_ext_n: 0.0,
        }
    }
}

impl PlantParams {
    /// Parses a TOML table of overrides on top of the defaults. Unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, PlantError> {
        let params: Self = toml::from_str(text).map_err(|e| PlantError::Config(e.to_string()))?;
        params.validate()?;
        Ok(params)
    }

    /// Bore-side area A1 = π·D1²/4.
    pub fn a1_m2(&self) -> f64 {
        std::f64::consts::PI * self.d1_m * self.d1_m / 4.0
    }

    /// Rod-side (annulus) area A2 = π·(D1² − D2²)/4.
    pub fn a2_m2(&self) -> f64 {
        std::f64::consts::PI * (self.d1_m * self.d1_m - self.d2_m * self.d2_m) / 4.0
    }

    /// Checks that every value is finite and physical; the error names the parameter.
    pub fn validate(&self) -> Result<(), PlantError> {
        let check = |name: &'static str, value: f64, ok: bool, rule: &'static str| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(PlantError::InvalidParameter { name, value, rule })
            }
        };
        check("m", self.m_kg, self.m_kg > 0.0, "must be > 0")?;
        check("b1", self.b1_n_s_per_m, self.b1_n_s_per_m >= 0.0, "must be >= 0")?;
        check("b2", self.b2_n, self.b2_n >= 0.0, "must be >= 0")?;
        check("beta_e", self.beta_e_pa, self.beta_e_pa > 0.0, "must be > 0")?;
        check("D1", self.d1_m, self.d1_m > 0.0, "must be > 0")?;
        check("D2", self.d2_m, self.d2_m >= 0.0 && self.d2_m < self.d1_m, "must be >= 0 and < D1")?;
        check("V10", self.v10_m3, self.v10_m3 > 0.0, "must be > 0")?;
        check("V20", self.v20_m3, self.v20_m3 > 0.0, "must be > 0")?;
        check("L", self.l_m, self.l_m > 0.0, "must be > 0")?;
        check("D", self.d_m3_per_rad, self.d_m3_per_rad > 0.0, "must be > 0")?;
        check("K_dr", self.k_dr_rad_s_per_v, self.k_dr_rad_s_per_v > 0.0, "must be > 0")?;
        check("eta", self.eta, self.eta > 0.0 && self.eta <= 1.0, "must be in (0, 1]")?;
        check("u_max", self.u_max_v, self.u_max_v > 0.0, "must be > 0")?;
        check("C_d", self.c_d, self.c_d > 0.0, "must be > 0")?;
        check("rho", self.rho_kg_m3, self.rho_kg_m3 > 0.0, "must be > 0")?;
        check("P_t", self.p_t_pa, self.p_t_pa > 0.0, "must be > 0 (absolute pressure)")?;
        check("A_cv", self.a_cv_m2, self.a_cv_m2 >= 0.0, "must be >= 0")?;
        check("A_rv", self.a_rv_m2, self.a_rv_m2 >= 0.0, "must be >= 0")?;
        check("P_rv", self.p_rv_pa, self.p_rv_pa > self.p_t_pa, "must be > P_t")?;
        check("dp_tr", self.dp_tr_pa, self.dp_tr_pa > 0.0, "must be > 0")?;
        check("C_Li", self.c_li_m3_per_s_pa, self.c_li_m3_per_s_pa >= 0.0, "must be >= 0")?;
        check("v_s", self.v_s_m_per_s, self.v_s_m_per_s > 0.0, "must be > 0")?;
        check("F_ext", self.f_ext_n, true, "must be finite")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_by_model_page_names() {
        let p = PlantParams::from_toml("beta_e = 3.7e8\nC_Li = 1e-12\nF_ext = 500.0\n").unwrap();
        assert_eq!((p.beta_e_pa, p.c_li_m3_per_s_pa, p.f_ext_n), (3.7e8, 1e-12, 500.0));
        assert_eq!(p.m_kg, 50.0);
        assert!((p.a1_m2() - 1.2566e-3).abs() < 1e-7 && (p.a2_m2() - 6.409e-4).abs() < 1e-7);
    }

    #[test]
    fn unknown_keys_and_non_physical_values_are_named() {
        let e = PlantParams::from_toml("beta = 1.0").unwrap_err().to_string();
        assert!(e.contains("beta"), "{e}");
        let e = PlantParams::from_toml("m = 0.0").unwrap_err();
        assert!(matches!(e, PlantError::InvalidParameter { name: "m", .. }));
        let e = PlantParams::from_toml("D2 = 0.05").unwrap_err();
        assert!(matches!(e, PlantError::InvalidParameter { name: "D2", .. }));
        assert!(PlantParams::from_toml("L = -1.0").is_err());
        assert!(PlantParams::from_toml("m = \"heavy\"").is_err());
    }
}
