//! The backstepping sliding-mode design of the paper's section 3.3 (eqs. 17–25), shared by the
//! model-based adaptive BSMC and the proposed model-free BSM-RBF. They differ only in where f̂3 and
//! ĝ3 come from ([`Hydraulics`]): the nominal model, or the adaptive RBF networks.
//!
//! Per control step:
//! 1. Levant's differentiator (eq. 16) estimates ẋ from the measured position (both controllers:
//!    the bus carries no velocity).
//! 2. Errors e1 = x − x_d, e2 = x̂2 − ẋ_d and the sliding surface s = e2 + λ·e1 (eq. 17).
//! 3. The actor-critic networks schedule (K_s, η_s) on e1 and (K_3, η_3) on e3 (eq. 34).
//! 4. The virtual force x3d = (−f2 + ẍ_d − λ·e2 − K_s·s − η_s·tanh(s/δ))/g2 (eq. 20), with f2 and
//!    g2 = 1/m from the nominal mass and friction (the paper treats them as known), the Coulomb
//!    term as the model page's tanh(v/v_s).
//! 5. e3 = x3 − x3d with x3 = p1·A1 − p2·A2 from the measured pressures.
//! 6. ẋ3d (needed in eq. 25; the paper leaves it open): the difference of x3d over one control
//!    period through a first-order filter of time constant `x3d_dot_filter_s`. The analytic
//!    derivative would need the acceleration estimate and the derivative of tanh(s/δ), a spike of
//!    height 1/δ = 10⁵ that turns estimation noise into command noise.
//! 7. u = (−f̂3 + ẋ3d − g2·s − K_3·e3 − η_3·sign(e3))/ĝ3 (eq. 25), saturated at ±u_max.
//! 8. The hydraulics estimate adapts (eqs. 26–27 for the RBF networks; nothing for the model).
//!
//! One addition to the paper: an estimate of the external load. The paper's f2 contains F_ext as
//! known; an unknown constant load then leaves a steady position error that no other term removes
//! (a 1 kN load step costs the Table 2 design about 20 mm). With V = s²/2 + F̃²/(2·γ_F·m) the law
//! dF̂/dt = −γ_F·s cancels the load's term in dV/dt, and x3d uses f2 with F̂ in place of F_ext.
//! `gamma_load = 0` turns it off. The other additions (an observer of the mechanics, the friction
//! at the reference velocity, a reference shaper, and the RBF laws' learning limit) are listed in
//! the README's "Holding off the nominal case"; `ProposedConfig::paper()` turns them all off.

use ehps_plant_model::{Model, PlantParams};
use ehps_protocol::GainPair;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::acnn::{Acnn, AcnnConfig, AcnnStep};
use crate::levant::{Levant, LevantConfig};
use crate::observer::{DisturbanceObserver, ObserverConfig};
use crate::rbf::RbfApproximator;
use crate::shaper::{ReferenceShaper, ShaperConfig};
use crate::types::{clamp_command, ControlInput, Internals};

/// Backstepping gains (Table 2) and limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BsmcGains {
    /// λ, slope of the sliding manifold, 1/s.
    pub lambda: f64,
    /// K_s (nominal K_s,0 when scheduled), 1/s.
    #[serde(rename = "K_s")]
    pub k_s: f64,
    /// η_s, m/s².
    pub eta_s: f64,
    /// K_3, 1/s.
    #[serde(rename = "K_3")]
    pub k_3: f64,
    /// η_3, N/s.
    pub eta_3: f64,
    /// δ, boundary layer of tanh(s/δ), m/s.
    pub delta: f64,
    /// Command saturation, V.
    pub u_max: f64,
    /// Time constant of the ẋ3d filter, s.
    pub x3d_dot_filter_s: f64,
    /// Model-based only: ramp width next to the valve bands, Pa (see [`ModelHydraulics`]).
    pub valve_band_pa: f64,
    /// γ_F of the external-load estimate dF̂/dt = −γ_F·s, N/m (0 turns it off; not in the paper).
    pub gamma_load: f64,
    /// Largest |F̂_ext|, N.
    pub load_limit_n: f64,
}

impl Default for BsmcGains {
    fn default() -> Self {
        Self {
            lambda: 10.0,
            k_s: 50.0,
            eta_s: 0.05,
            k_3: 50.0,
            eta_3: 0.001,
            delta: 1.0e-5,
            u_max: 10.0,
            x3d_dot_filter_s: 1.0e-3,
            valve_band_pa: 0.5e5,
            gamma_load: 2.0e4,
            load_limit_n: 2.0e4,
        }
    }
}

/// Where f̂3 and ĝ3 come from.
pub trait Hydraulics {
    /// (f̂3 in N/s, ĝ3 in N/(s·V)) at the measured state and the velocity estimate.
    fn estimate(&mut self, x_m: f64, v_m_s: f64, p1_pa: f64, p2_pa: f64) -> (f64, f64);
    /// Learns from the force error e3 and the applied command over `dt_s`.
    fn adapt(&mut self, e3_n: f64, u_v: f64, dt_s: f64);
}

/// The model-based estimate: the plant model at its nominal parameters (it keeps them when the
/// real plant differs).
///
/// A chamber held by an open valve (a check valve feeding it below tank pressure, a relief valve
/// dumping above the cracking pressure) is quasi-static: its pressure barely moves, whatever the
/// pump does. The model still says so, but only through the stiff valve law evaluated at the
/// *measured* pressure, and a 0.01 bar quantisation step there is a flow error of 3e-6 m³/s, a
/// force-rate error of about 2000 N/s. So each chamber's terms are weighted by how far its pressure
/// is from the valve bands (1 well inside, 0 at or beyond the valve, a smooth ramp over
/// `valve_band_pa`): a held chamber contributes neither to f3 nor to g3, which is what it does in
/// the plant.
#[derive(Debug, Clone)]
pub struct ModelHydraulics {
    model: Model,
    valve_band_pa: f64,
}

impl ModelHydraulics {
    /// From the nominal model; `valve_band_pa` is the width of the ramp next to each valve band.
    pub fn new(model: Model, valve_band_pa: f64) -> Self {
        Self { model, valve_band_pa: valve_band_pa.max(1.0) }
    }

    fn free_weight(&self, p_pa: f64) -> f64 {
        let p = &self.model.params;
        let smooth = |r: f64| {
            let r = r.clamp(0.0, 1.0);
            r * r * (3.0 - 2.0 * r)
        };
        smooth((p_pa - p.p_t_pa) / self.valve_band_pa) * smooth((p.p_rv_pa - p_pa) / self.valve_band_pa)
    }
}

impl Hydraulics for ModelHydraulics {
    fn estimate(&mut self, x_m: f64, v_m_s: f64, p1_pa: f64, p2_pa: f64) -> (f64, f64) {
        let c = self.model.chamber_terms(x_m, v_m_s, p1_pa, p2_pa);
        let (w1, w2) = (self.free_weight(p1_pa), self.free_weight(p2_pa));
        let f3 = w1 * c.k1 * c.q1_m3_s - w2 * c.k2 * c.q2_m3_s;
        let g3 = (w1 * c.k1 + w2 * c.k2) * c.pump_m3_s_per_v;
        (f3, g3)
    }
    fn adapt(&mut self, _e3_n: f64, _u_v: f64, _dt_s: f64) {}
}

impl Hydraulics for RbfApproximator {
    fn estimate(&mut self, x_m: f64, v_m_s: f64, _p1_pa: f64, _p2_pa: f64) -> (f64, f64) {
        RbfApproximator::estimate(self, x_m, v_m_s)
    }
    fn adapt(&mut self, e3_n: f64, u_v: f64, dt_s: f64) {
        RbfApproximator::adapt(self, e3_n, u_v, dt_s)
    }
}

/// The mechanical side both controllers take as known (cylinder data sheet): mass, friction,
/// areas, and the external load they assume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mechanics {
    /// m.
    pub m_kg: f64,
    /// b1.
    pub b1_n_s_per_m: f64,
    /// b2.
    pub b2_n: f64,
    /// v_s.
    pub v_s_m_per_s: f64,
    /// F_ext the controller assumes (it does not measure the real one).
    pub f_ext_n: f64,
    /// A1.
    pub a1_m2: f64,
    /// A2.
    pub a2_m2: f64,
}

impl Mechanics {
    /// From nominal plant parameters.
    pub fn nominal(p: &PlantParams) -> Self {
        Self {
            m_kg: p.m_kg,
            b1_n_s_per_m: p.b1_n_s_per_m,
            b2_n: p.b2_n,
            v_s_m_per_s: p.v_s_m_per_s,
            f_ext_n: p.f_ext_n,
            a1_m2: p.a1_m2(),
            a2_m2: p.a2_m2(),
        }
    }

    /// f2 of eq. 12 with the smoothed Coulomb term.
    pub fn f2(&self, v_m_s: f64) -> f64 {
        -(self.b1_n_s_per_m * v_m_s + self.b2_n * (v_m_s / self.v_s_m_per_s).tanh() + self.f_ext_n) / self.m_kg
    }
}

/// Settings of a backstepping controller apart from its hydraulics estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BacksteppingConfig {
    /// Gains and limits.
    pub gains: BsmcGains,
    /// Velocity estimation.
    pub levant: LevantConfig,
    /// Schedule (K_s, η_s) and (K_3, η_3) by actor-critic networks.
    pub gain_scheduling: bool,
    /// Network scheduling (K_s, η_s) on e1.
    pub acnn_outer: AcnnConfig,
    /// Network scheduling (K_3, η_3) on e3.
    pub acnn_inner: AcnnConfig,
    /// The mechanics' extended-state observer (not in the paper; `bandwidth_rad_s = 0` is the
    /// paper's design): its estimate of the force the nominal mechanics miss enters f2.
    pub disturbance_observer: ObserverConfig,
    /// Take the velocity for e2 from the observer instead of Levant's differentiator (the
    /// observer's uses the measured force; Levant's only the position).
    pub velocity_from_observer: bool,
    /// Evaluate f2's nominal friction b1·v + b2·tanh(v/v_s) at the (shaped) reference velocity
    /// instead of the estimate (not in the paper; false is the paper's design). See
    /// [`Backstepping::step`] for why.
    pub friction_from_reference: bool,
    /// The reference shaper (not in the paper; `enabled = false` is the paper's design): a step
    /// becomes an approach the pump can follow.
    pub shaper: ShaperConfig,
}

impl Default for BacksteppingConfig {
    fn default() -> Self {
        Self::model_free()
    }
}

impl BacksteppingConfig {
    /// Defaults of the model-free BSM-RBF: Table 2, the differentiator at the paper's α's on the
    /// position in metres, the networks normalising e1 by 0.25 mm and e3 by 20 N.
    pub fn model_free() -> Self {
        Self {
            gains: BsmcGains::default(),
            levant: LevantConfig::default(),
            gain_scheduling: true,
            acnn_outer: AcnnConfig { input_scale: 2.5e-4, ..AcnnConfig::default() },
            acnn_inner: AcnnConfig { input_scale: 20.0, ..AcnnConfig::default() },
            disturbance_observer: ObserverConfig::default(),
            // Levant's, as the paper: the observer's own speed estimate tracks better on
            // friction and noise but with a command delay of two periods (what a bus adds) the
            // loop on it went unstable (157 mm, scenarios/robustness.toml, case delay-2)
            velocity_from_observer: false,
            friction_from_reference: true,
            shaper: ShaperConfig::default(),
        }
    }

    /// The backstepping side of the proposed design as the paper gives it: no load estimate, no
    /// observer, no shaper, friction at the estimate (the RBF side is [`crate::rbf::RbfConfig::paper`];
    /// both together: [`crate::ProposedConfig::paper`]).
    pub fn paper() -> Self {
        let mut c = Self::model_free();
        c.gains.gamma_load = 0.0;
        c.disturbance_observer = ObserverConfig::off();
        c.velocity_from_observer = false;
        c.friction_from_reference = false;
        c.shaper = ShaperConfig::off();
        c
    }

    /// Defaults of the model-based BSMC: Table 2's gains; its velocity estimate feeds the model's
    /// stiff f3 (k_h·v ≈ 2e6 N/m · v), so the differentiator runs 5× faster (the α's for a signal
    /// in units of 5 m), and the outer network normalises e1 by 0.1 mm.
    pub fn model_based() -> Self {
        Self {
            levant: LevantConfig { signal_scale_m: 5.0, ..LevantConfig::default() },
            acnn_outer: AcnnConfig { input_scale: 1.0e-4, ..AcnnConfig::default() },
            disturbance_observer: ObserverConfig::off(),
            velocity_from_observer: false,
            friction_from_reference: false,
            shaper: ShaperConfig::off(),
            ..Self::model_free()
        }
    }

    /// Checks gains and network settings before use; `block` is where they sit in a gains file
    /// (`bsmc` or `proposed.backstepping`), and every error names the key under it.
    pub fn validate(&self, block: ConfigBlock) -> Result<(), crate::ControlError> {
        let n = block.names();
        let g = &self.gains;
        let what = n.gains;
        crate::error::require_positive(
            what,
            &[
                ("lambda", g.lambda),
                ("K_s", g.k_s),
                ("K_3", g.k_3),
                ("delta", g.delta),
                ("u_max", g.u_max),
                ("x3d_dot_filter_s", g.x3d_dot_filter_s),
            ],
        )?;
        crate::error::require_non_negative(
            what,
            &[("eta_s", g.eta_s), ("eta_3", g.eta_3), ("gamma_load", g.gamma_load), ("load_limit_n", g.load_limit_n)],
        )?;
        let l = &self.levant;
        crate::error::require_positive(
            n.levant,
            &[("alpha1", l.alpha1), ("alpha2", l.alpha2), ("alpha3", l.alpha3), ("signal_scale_m", l.signal_scale_m)],
        )?;
        let o = &self.disturbance_observer;
        crate::error::require_non_negative(
            n.observer,
            &[("bandwidth_rad_s", o.bandwidth_rad_s), ("limit_n", o.limit_n)],
        )?;
        if let Some(wd) = o.disturbance_bandwidth_rad_s {
            crate::error::require_positive(n.observer, &[("disturbance_bandwidth_rad_s", wd)])?;
        }
        o.noise_schedule.validate(n.noise_schedule, o.bandwidth_rad_s)?;
        let sh = &self.shaper;
        if sh.enabled {
            // each bounds the approach (|ε̇| ≤ v_max, |ε̈| ≤ a_max) or sets its speed: a negative
            // one turns the approach around, a NaN stops every comparison
            crate::error::require_positive(
                n.shaper,
                &[
                    ("v_max_m_s", sh.v_max_m_s),
                    ("a_max_m_s2", sh.a_max_m_s2),
                    ("omega_rad_s", sh.omega_rad_s),
                    ("k_v_per_s", sh.k_v_per_s),
                ],
            )?;
        }
        self.acnn_outer.validate(n.acnn_outer)?;
        self.acnn_inner.validate(n.acnn_inner)
    }
}

/// Where a [`BacksteppingConfig`] sits in a gains file, for its errors' key names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigBlock {
    /// `[bsmc]`, the model-based controller.
    Bsmc,
    /// `[proposed.backstepping]`, the model-free one.
    Proposed,
}

/// The tables of a [`ConfigBlock`], spelled out (error keys are `&'static str`).
struct BlockNames {
    gains: &'static str,
    levant: &'static str,
    observer: &'static str,
    noise_schedule: &'static str,
    shaper: &'static str,
    acnn_outer: &'static str,
    acnn_inner: &'static str,
}

impl ConfigBlock {
    fn names(self) -> BlockNames {
        match self {
            ConfigBlock::Bsmc => BlockNames {
                gains: "bsmc.gains",
                levant: "bsmc.levant",
                observer: "bsmc.disturbance_observer",
                noise_schedule: "bsmc.disturbance_observer.noise_schedule",
                shaper: "bsmc.shaper",
                acnn_outer: "bsmc.acnn_outer",
                acnn_inner: "bsmc.acnn_inner",
            },
            ConfigBlock::Proposed => BlockNames {
                gains: "proposed.backstepping.gains",
                levant: "proposed.backstepping.levant",
                observer: "proposed.backstepping.disturbance_observer",
                noise_schedule: "proposed.backstepping.disturbance_observer.noise_schedule",
                shaper: "proposed.backstepping.shaper",
                acnn_outer: "proposed.backstepping.acnn_outer",
                acnn_inner: "proposed.backstepping.acnn_inner",
            },
        }
    }
}

/// One backstepping step's output, with every internal signal.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BsmcOutput {
    /// Saturated command.
    pub u_v: f64,
    /// Command before saturation.
    pub u_unsat_v: f64,
    /// x_d − x (the plotted tracking error; e1 = −this).
    pub e_m: f64,
    /// Velocity estimate x̂2.
    pub v_hat_m_s: f64,
    /// Acceleration estimate.
    pub a_hat_m_s2: f64,
    /// e2 = x̂2 − ẋ_d.
    pub e2_m_s: f64,
    /// s = e2 + λ·e1.
    pub s: f64,
    /// Measured load force x3.
    pub x3_n: f64,
    /// Virtual force x3d.
    pub x3d_n: f64,
    /// ẋ3d.
    pub x3d_dot_n_s: f64,
    /// e3 = x3 − x3d.
    pub e3_n: f64,
    /// f̂3.
    pub f3_hat_n_s: f64,
    /// ĝ3.
    pub g3_hat: f64,
    /// Active K_s, η_s, K_3, η_3.
    pub gains: [f64; 4],
    /// TD errors of the outer and inner networks.
    pub td_error: [f64; 2],
    /// Critic values of the outer and inner networks.
    pub value: [f64; 2],
    /// Estimate of the external load F̂_ext (the integral law).
    pub load_estimate_n: f64,
    /// The observer's estimate of the force the nominal mechanics miss, d̂ (0 when off).
    pub disturbance_n: f64,
    /// The observer's bandwidth ω in use, rad/s (0 when off).
    pub observer_bandwidth_rad_s: f64,
    /// σ̂, the position noise the observer's schedule measured, m (0 without the schedule).
    pub noise_sigma_m: f64,
}

impl Internals for BsmcOutput {
    fn u_v(&self) -> f64 {
        self.u_v
    }
    fn error_m(&self) -> f64 {
        self.e_m
    }
    fn sliding_surface(&self) -> f64 {
        self.s
    }
    fn outer_gains(&self) -> GainPair {
        GainPair { k: self.gains[0], eta: self.gains[1] }
    }
    fn inner_gains(&self) -> GainPair {
        GainPair { k: self.gains[2], eta: self.gains[3] }
    }
    fn column_names(&self) -> &'static [&'static str] {
        &[
            "u_unsat",
            "v_hat",
            "a_hat",
            "e2",
            "s",
            "x3",
            "x3d",
            "x3d_dot",
            "e3",
            "f3_hat",
            "g3_hat",
            "K_s",
            "eta_s",
            "K_3",
            "eta_3",
            "td_outer",
            "td_inner",
            "V_outer",
            "V_inner",
            "F_ext_hat",
            "d_hat",
            "observer_w",
            "sigma_x",
        ]
    }
    fn write_values(&self, out: &mut [f64]) {
        out.copy_from_slice(&[
            self.u_unsat_v,
            self.v_hat_m_s,
            self.a_hat_m_s2,
            self.e2_m_s,
            self.s,
            self.x3_n,
            self.x3d_n,
            self.x3d_dot_n_s,
            self.e3_n,
            self.f3_hat_n_s,
            self.g3_hat,
            self.gains[0],
            self.gains[1],
            self.gains[2],
            self.gains[3],
            self.td_error[0],
            self.td_error[1],
            self.value[0],
            self.value[1],
            self.load_estimate_n,
            self.disturbance_n,
            self.observer_bandwidth_rad_s,
            self.noise_sigma_m,
        ]);
    }
}

/// A backstepping sliding-mode controller over a hydraulics estimate `H`.
#[derive(Debug, Clone)]
pub struct Backstepping<H> {
    gains: BsmcGains,
    mechanics: Mechanics,
    hydraulics: H,
    levant: Levant,
    observer: Option<DisturbanceObserver>,
    velocity_from_observer: bool,
    friction_from_reference: bool,
    shaper: ReferenceShaper,
    schedulers: Option<(Acnn, Acnn)>,
    rng: Pcg64,
    x3d_prev: Option<f64>,
    x3d_dot: f64,
    e3_prev: f64,
    load_estimate_n: f64,
    saturated: bool,
}

/// The model-based adaptive BSMC.
pub type AdaptiveBsmc = Backstepping<ModelHydraulics>;
/// The proposed model-free BSM-RBF.
pub type BsmRbf = Backstepping<RbfApproximator>;

impl<H: Hydraulics> Backstepping<H> {
    /// A controller at rest; `seed` drives the networks' perturbations (eq. 34).
    pub fn new(config: &BacksteppingConfig, mechanics: Mechanics, hydraulics: H, seed: u64) -> Self {
        let g = &config.gains;
        let schedulers = config.gain_scheduling.then(|| {
            (
                Acnn::new(config.acnn_outer.clone(), [g.k_s, g.eta_s]),
                Acnn::new(config.acnn_inner.clone(), [g.k_3, g.eta_3]),
            )
        });
        Self {
            gains: g.clone(),
            mechanics,
            hydraulics,
            levant: Levant::new(config.levant.clone()),
            observer: config
                .disturbance_observer
                .enabled()
                .then(|| DisturbanceObserver::new(config.disturbance_observer.clone())),
            velocity_from_observer: config.velocity_from_observer,
            friction_from_reference: config.friction_from_reference,
            shaper: ReferenceShaper::new(config.shaper.clone()),
            schedulers,
            rng: Pcg64::seed_from_u64(seed),
            x3d_prev: None,
            x3d_dot: 0.0,
            e3_prev: 0.0,
            load_estimate_n: 0.0,
            saturated: false,
        }
    }

    /// One control step of `dt_s`.
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> BsmcOutput {
        let g = &self.gains;
        let r = &self.shaper.step(&input.reference, input.x_m, dt_s);
        let est = self.levant.step(input.x_m, dt_s);
        // With the observer, the mechanics both it and f2 use: the data sheet's mass and viscous
        // friction, and the Coulomb term only when configured (else it is part of d̂, which
        // then carries all of the force the mass and the viscous term do not explain).
        let m = match &self.observer {
            Some(o) if !o.config().coulomb_in_model => Mechanics { b2_n: 0.0, ..self.mechanics },
            _ => self.mechanics,
        };
        let x3 = input.p1_pa * m.a1_m2 - input.p2_pa * m.a2_m2;
        let observed = self.observer.as_mut().map(|o| o.step(input.x_m, x3, &m, dt_s));
        let v_hat = match observed {
            Some(o) if self.velocity_from_observer => o.v_m_s,
            _ => est.v_m_s,
        };
        let disturbance_n = observed.map_or(0.0, |o| o.d_n);
        let e1 = input.x_m - r.x_m;
        let e2 = v_hat - r.v_m_s;
        let s = e2 + g.lambda * e1;
        let (outer, inner) = match &mut self.schedulers {
            Some((o, i)) => (o.step(e1, dt_s, &mut self.rng), i.step(self.e3_prev, dt_s, &mut self.rng)),
            None => {
                let fixed = |k, eta| AcnnStep { gains: [k, eta], ..AcnnStep::default() };
                (fixed(g.k_s, g.eta_s), fixed(g.k_3, g.eta_3))
            }
        };
        let [k_s, eta_s] = outer.gains;
        let [k_3, eta_3] = inner.gains;
        let g2 = 1.0 / m.m_kg;
        // The nominal Coulomb term b2·tanh(v/v_s) has a slope of b2/v_s = 2.6e5 N·s/m at v = 0
        // (v_s = 1 mm/s), 85 times the sliding surface's own m·(λ + K_s). Evaluated at the
        // estimate it is a velocity feedback of that gain wherever the piston reverses, on a
        // differentiated, quantised position and through the command's delay: with two periods of
        // delay every reversal set off a 65 Hz burst at full command (2.95 mm, case delay-2).
        // At the reference velocity it is a feedforward of the friction the motion asked for,
        // smooth because the reference is; the observer's d̂ (which models friction at its own
        // v̂) and the sliding surface take what differs.
        let v_friction = if self.friction_from_reference { r.v_m_s } else { v_hat };
        let f2 = m.f2(v_friction) - (self.load_estimate_n + disturbance_n) / m.m_kg;
        let x3d = (-f2 + r.a_m_s2 - g.lambda * e2 - k_s * s - eta_s * (s / g.delta).tanh()) / g2;
        // Conditional integration, as in the PID: while the pump is saturated the error is not the
        // load's doing, and integrating it would wind the estimate up.
        if !self.saturated {
            self.load_estimate_n =
                (self.load_estimate_n - dt_s * g.gamma_load * s).clamp(-g.load_limit_n, g.load_limit_n);
        }
        let e3 = x3 - x3d;
        let raw = self.x3d_prev.map_or(0.0, |prev| (x3d - prev) / dt_s);
        self.x3d_prev = Some(x3d);
        self.x3d_dot += dt_s / (g.x3d_dot_filter_s + dt_s) * (raw - self.x3d_dot);
        let (f3_hat, g3_hat) = self.hydraulics.estimate(input.x_m, v_hat, input.p1_pa, input.p2_pa);
        // ĝ3 divides u: the RBF keeps it in its projection range; this guards a model given
        // nonsense parameters.
        let g3_div = g3_hat.max(1.0);
        let sign_e3 = if e3 == 0.0 { 0.0 } else { e3.signum() };
        let u_unsat = (-f3_hat + self.x3d_dot - g2 * s - k_3 * e3 - eta_3 * sign_e3) / g3_div;
        let u = clamp_command(u_unsat, g.u_max);
        self.saturated = u != u_unsat;
        self.hydraulics.adapt(e3, u, dt_s);
        self.e3_prev = e3;
        BsmcOutput {
            u_v: u,
            u_unsat_v: u_unsat,
            e_m: -e1,
            v_hat_m_s: v_hat,
            a_hat_m_s2: est.a_m_s2,
            e2_m_s: e2,
            s,
            x3_n: x3,
            x3d_n: x3d,
            x3d_dot_n_s: self.x3d_dot,
            e3_n: e3,
            f3_hat_n_s: f3_hat,
            g3_hat,
            gains: [k_s, eta_s, k_3, eta_3],
            td_error: [outer.td_error, inner.td_error],
            value: [outer.value, inner.value],
            load_estimate_n: self.load_estimate_n,
            disturbance_n,
            observer_bandwidth_rad_s: observed.map_or(0.0, |o| o.bandwidth_rad_s),
            noise_sigma_m: observed.map_or(0.0, |o| o.noise_sigma_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise_schedule::NoiseSchedule;
    use crate::rbf::RbfConfig;
    use crate::types::Reference;

    /// The spread of x3d over a second of a piston at rest on its reference, the position read
    /// toggling by one count (1 µm) each period, as a quantised sensor at rest does.
    fn x3d_spread_at_rest(friction_from_reference: bool, disturbance_observer: ObserverConfig) -> f64 {
        let config = BacksteppingConfig {
            friction_from_reference,
            gain_scheduling: false,
            disturbance_observer,
            ..BacksteppingConfig::model_free()
        };
        let mechanics = Mechanics::nominal(&PlantParams::default());
        let mut c = BsmRbf::new(&config, mechanics, RbfApproximator::new(RbfConfig::default()), 1);
        let reference = Reference { x_m: 0.25, ..Reference::default() };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..2000 {
            let x_m = 0.25 + 1e-6 * f64::from(k % 2);
            let out = c.step(&ControlInput { x_m, p1_pa: 20e5, p2_pa: 20e5, reference }, 1e-3);
            if k >= 1000 {
                lo = lo.min(out.x3d_n);
                hi = hi.max(out.x3d_n);
            }
        }
        hi - lo
    }

    #[test]
    fn friction_at_the_reference_keeps_a_one_count_jitter_out_of_the_force_demand() {
        // at the estimate, b2·tanh(v̂/v_s) turns the differentiated count (a few tenths of a mm/s, v_s
        // = 1 mm/s) into tens of newtons; at the reference (at rest) it adds nothing
        // (the friction term's own jitter: without the observer, whose d̂ follows the count too)
        let (at_reference, at_estimate) =
            (x3d_spread_at_rest(true, ObserverConfig::off()), x3d_spread_at_rest(false, ObserverConfig::off()));
        assert!(at_estimate > 20.0, "the estimate's friction term: {at_estimate:.1} N");
        assert!(at_reference < 0.5 * at_estimate, "{at_reference:.1} N against {at_estimate:.1} N");
    }

    #[test]
    fn a_one_count_jitter_moves_the_force_demand_by_tens_of_newtons_through_the_observer() {
        // A count toggling every period is a quiet sensor to the noise schedule (σ̂ ≈ 0.8 µm), so
        // the observer runs at its fast ω and its d̂ follows the toggle: 21 N of x3d measured, a
        // bound here so that a change of the schedule or of ω cannot quietly make it worse.
        let with_observer = x3d_spread_at_rest(true, ObserverConfig::default());
        assert!(with_observer < 25.0, "x3d spread {with_observer:.1} N");
        // the fixed ω of before the schedule (400 rad/s) passed less of it
        let fixed = ObserverConfig {
            bandwidth_rad_s: 400.0,
            noise_schedule: NoiseSchedule::off(),
            ..ObserverConfig::default()
        };
        assert!(x3d_spread_at_rest(true, fixed) < with_observer);
    }

    #[test]
    fn the_shipped_paper_design_gains_file_is_the_papers_design() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/proposed-paper-design.toml");
        let config = crate::ControllerConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
        assert_eq!(config.proposed, crate::ProposedConfig::paper());
        assert_ne!(crate::ProposedConfig::default(), crate::ProposedConfig::paper());
        // the model-based BSMC is the paper's too: friction at the estimate
        assert!(!config.bsmc.friction_from_reference);
    }

    #[test]
    fn a_bad_learning_limit_or_disturbance_pole_is_refused_by_name() {
        let refused = |text: &str| crate::ControllerConfig::from_toml(text).unwrap_err().to_string();
        let e = refused("[proposed.rbf]\nerror_limit_n = -1.0\n");
        assert!(e.contains("error_limit_n"), "{e}");
        let e = refused("[proposed.backstepping.disturbance_observer]\ndisturbance_bandwidth_rad_s = 0.0\n");
        assert!(e.contains("disturbance_bandwidth_rad_s") && e.contains("> 0"), "{e}");
        assert!(crate::ControllerConfig::from_toml("[proposed.rbf]\nerror_limit_n = 0.0\n").is_ok());
        let e = refused(
            "[proposed.backstepping.disturbance_observer]\nnoise_schedule = { quiet_sigma_m = 5e-6, noisy_sigma_m = 4e-6 }\n",
        );
        assert!(e.contains("noise_schedule.noisy_sigma_m") && e.contains("above quiet_sigma_m"), "{e}");
        let e = refused("[proposed.backstepping.disturbance_observer]\nnoise_schedule = { time_constant_s = 0.0 }\n");
        assert!(e.contains("time_constant_s"), "{e}");
        let e = refused("[proposed.backstepping.disturbance_observer]\nbandwidth_rad_s = 600.0\n");
        assert!(e.contains("quiet_bandwidth_rad_s") && e.contains("at least"), "{e}");
        // off, its other settings are not looked at
        let off = "[proposed.backstepping.disturbance_observer]\nnoise_schedule = { quiet_bandwidth_rad_s = 0.0, time_constant_s = 0.0 }\n";
        assert!(crate::ControllerConfig::from_toml(off).is_ok());
    }

    /// Values that used to pass and then panicked in a `clamp` mid-run (min > max, or NaN), or
    /// ran silently wrong (a NaN ĝ3 read as 1, the command at +10 V throughout).
    #[test]
    fn network_shaper_and_rbf_values_that_would_panic_or_mislead_are_refused_by_name() {
        let refused = |text: &str| crate::ControllerConfig::from_toml(text).unwrap_err().to_string();
        for (text, name) in [
            ("[acpid.acnn]\nmax_kernel_step = -0.01\n", "acpid.acnn.max_kernel_step"),
            ("[acpid.acnn]\nmax_kernel_step = nan\n", "acpid.acnn.max_kernel_step"),
            (
                "[proposed.backstepping.acnn_outer]\nsigma_min = 1.0\nsigma_max = 0.5\n",
                "proposed.backstepping.acnn_outer.sigma_min",
            ),
            ("[bsmc.acnn_inner]\nzeta_a = -0.5\n", "bsmc.acnn_inner.zeta_a"),
            ("[bsmc.acnn_inner]\nv_init = inf\n", "bsmc.acnn_inner.v_init"),
            ("[bsmc.shaper]\nenabled = true\nk_v_per_s = -1.0\n", "bsmc.shaper.k_v_per_s"),
            ("[proposed.backstepping.shaper]\na_max_m_s2 = -3.0\n", "proposed.backstepping.shaper.a_max_m_s2"),
            ("[proposed.backstepping.shaper]\nv_max_m_s = nan\n", "proposed.backstepping.shaper.v_max_m_s"),
            ("[proposed.rbf]\ng3_max = inf\ng3_scale = inf\n", "proposed.rbf.g3_scale"),
            ("[proposed.rbf]\ng3_initial = nan\n", "proposed.rbf.g3_initial"),
            ("[proposed.rbf]\nx_half_range_m = 0.0\n", "proposed.rbf.x_half_range_m"),
            ("[proposed.rbf]\ng3_max = 4.0e3\n", "proposed.rbf.g3_max"),
            ("[proposed.rbf]\ngamma_f = -0.5\n", "proposed.rbf.gamma_f"),
        ] {
            let e = refused(text);
            assert!(e.contains(name), "{text}: {e}");
        }
        // off, the shaper's settings are not looked at
        let off = "[proposed.backstepping.shaper]\nenabled = false\na_max_m_s2 = -3.0\n";
        assert!(crate::ControllerConfig::from_toml(off).is_ok());
        let paper = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/proposed-paper-design.toml");
        assert!(crate::ControllerConfig::from_toml(&std::fs::read_to_string(paper).unwrap()).is_ok());
    }
}
