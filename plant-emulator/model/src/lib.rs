//! The EHPS plant of `shared/ehps-model.md`, sans IO: a pump-controlled single-rod cylinder with
//! check and relief valves, internal leakage and smoothed Coulomb friction.
//!
//! What it does: holds the parameters under the model page's names ([`PlantParams`], overridable
//! from TOML and validated), the dynamics as a derivative function ([`Model::derivative`]), a fixed
//! step RK4 integrator with end stops ([`Plant`]) and the check that a parameter set is within its
//! reach ([`Model::check_fixed_step`]), the sensor model that the emulator puts on the
//! bus ([`SensorModel`]), the open-loop run of `plant-emulator simulate` ([`open_loop`]) and the
//! emulator's bus node, a state machine handed frames and times ([`node`]).
//!
//! What it does not do: read clocks, files or sockets, or parse command lines. Time is the step
//! count times the step the caller passes in; the `plant-emulator` program (`ehps-plant`) does
//! the IO. This crate compiles no IO crate (`tests/tests/dependencies.rs`).
//!
//! Departures from the model page: none in the equations. `P_rv` is an absolute value whose default
//! is P_t + 1.0e7 for the default P_t; overriding `P_t` alone does not move it.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod canopen_rig;
mod error;
mod integrator;
mod model;
pub mod node;
pub mod open_loop;
mod params;
mod sensor;
mod stiffness;

pub use error::PlantError;
pub use integrator::{rk4_step, saturate, steps_per_period, BelowVacuum, Plant, DEFAULT_STEP_S, MIN_RATE_HZ};
pub use model::{ChamberTerms, Model, PlantState};
pub use params::PlantParams;
pub use sensor::{SensorConfig, SensorModel};
pub use stiffness::{RK4_IMAGINARY_AXIS_LIMIT, RK4_REAL_AXIS_LIMIT};
