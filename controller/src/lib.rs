//! Control algorithms of ehps-hil (to come: PID, actor-critic PID, adaptive BSMC and the paper's
//! model-free BSM-RBF), as plain structs with no IO.
//!
//! Nothing is implemented yet; this crate exists so that the workspace has its final shape.
