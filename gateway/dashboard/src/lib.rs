//! The live dashboard (being written).
