//! The actor-critic PID (ACPID): the PID with K_P and K_I scheduled by the actor-critic network of
//! section 3.4 on the position error (K_D stays fixed, as in Table 2).

use ehps_protocol::GainPair;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::acnn::{Acnn, AcnnConfig};
use crate::pid::{Pid, PidGains, PidOutput};
use crate::types::{ControlInput, Internals};

/// ACPID settings: Table 2's K_P,0 = 500, K_I,0 = 200, K_D = 1 and the network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcpidConfig {
    /// Nominal PID gains (K_P,0, K_I,0) and K_D.
    pub pid: PidGains,
    /// The network scheduling (K_P, K_I).
    pub acnn: AcnnConfig,
}

impl Default for AcpidConfig {
    fn default() -> Self {
        // A 2.5 mm error normalises to 1: Table 2's node at |z| = 2 fires from about 5 mm on.
        Self { pid: PidGains::default(), acnn: AcnnConfig { input_scale: 2.5e-3, ..AcnnConfig::default() } }
    }
}

/// The CSV columns: the PID's, then the critic's value and TD error.
const COLUMNS: [&str; PidOutput::COLUMNS.len() + 2] = {
    let mut c = [""; PidOutput::COLUMNS.len() + 2];
    let mut i = 0;
    while i < PidOutput::COLUMNS.len() {
        c[i] = PidOutput::COLUMNS[i];
        i += 1;
    }
    c[i] = "V";
    c[i + 1] = "td_error";
    c
};

/// The ACPID state.
#[derive(Debug, Clone)]
pub struct Acpid {
    pid: Pid,
    acnn: Acnn,
    rng: Pcg64,
}

/// One ACPID step: the PID's output plus the network's.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AcpidOutput {
    /// The PID with the scheduled gains.
    pub pid: PidOutput,
    /// Critic value V.
    pub value: f64,
    /// TD error.
    pub td_error: f64,
}

impl Acpid {
    /// An ACPID at rest; `seed` drives eq. 34's perturbation.
    pub fn new(config: &AcpidConfig, seed: u64) -> Self {
        let g = &config.pid;
        Self {
            pid: Pid::new(g.clone()),
            acnn: Acnn::new(config.acnn.clone(), [g.k_p, g.k_i]),
            rng: Pcg64::seed_from_u64(seed),
        }
    }

    /// One control step.
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> AcpidOutput {
        let net = self.acnn.step(input.tracking_error_m(), dt_s, &mut self.rng);
        // The PID keeps its integral as Σ K_I·e·dt, so the network's K_I updates do not step u.
        let pid = self.pid.step_with_gains(input, net.gains[0], net.gains[1], dt_s);
        AcpidOutput { pid, value: net.value, td_error: net.td_error }
    }
}

impl Internals for AcpidOutput {
    fn u_v(&self) -> f64 {
        self.pid.u_v
    }
    fn error_m(&self) -> f64 {
        self.pid.e_m
    }
    fn sliding_surface(&self) -> f64 {
        0.0
    }
    fn outer_gains(&self) -> GainPair {
        self.pid.outer_gains()
    }
    fn inner_gains(&self) -> GainPair {
        self.pid.inner_gains()
    }
    fn column_names(&self) -> &'static [&'static str] {
        &COLUMNS
    }
    fn write_values(&self, out: &mut [f64]) {
        let n = PidOutput::COLUMNS.len();
        self.pid.write_values(&mut out[..n]);
        out[n] = self.value;
        out[n + 1] = self.td_error;
    }
}
