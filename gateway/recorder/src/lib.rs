//! The MCAP recorder (being written).
