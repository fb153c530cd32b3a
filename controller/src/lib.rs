//! The controller program's library: the paper's Figs. 4 and 5 drawn from a study's runs
//! ([`figures`]), shared by `controller simulate` and the one-command demo (`ehps-rig`), and the
//! robustness sweep's box plots and worst-run trajectories ([`sweep_figures`]).
//!
//! What it does not do: control. The algorithms, the controller's bus node and the closed loop on
//! a virtual clock are `ehps-algorithms`, which has no IO; this crate writes files.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod figures;
pub mod sweep_figures;
