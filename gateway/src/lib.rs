//! The telemetry gateway of ehps-hil (to come): reads the CAN bus and republishes it over Zenoh.
//!
//! Nothing is implemented yet; this crate exists so that the workspace has its final shape.
