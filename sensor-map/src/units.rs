//! The DBC unit strings this crate converts to SI, per kind of role.

/// Pascal per psi (pound-force per square inch): 0.45359237 kg · 9.80665 m/s² / (0.0254 m)².
pub const PA_PER_PSI: f64 = 6_894.757_293_168_361;

/// The length units [`length_factor`] knows, for error messages.
pub const LENGTH_UNITS: &str = "m, mm, um (µm)";

/// The pressure units [`pressure_factor`] knows, for error messages.
pub const PRESSURE_UNITS: &str = "Pa, kPa, MPa, bar, mbar, psi";

/// Metres per `unit` (trimmed, case-sensitive: `m` and `M` differ); `None` for any other.
/// `um`, `µm` (U+00B5, as a cp1252 DBC has it) and `μm` (U+03BC) are all micrometres.
pub fn length_factor(unit: &str) -> Option<f64> {
    match unit.trim() {
        "m" => Some(1.0),
        "mm" => Some(1.0e-3),
        "um" | "\u{00B5}m" | "\u{03BC}m" => Some(1.0e-6),
        _ => None,
    }
}

/// Pascal per `unit` (trimmed; `Pa`/`kPa` also lower-case, `psi` also upper-case; `MPa` and
/// `mbar` only as written, for `m` is milli); `None` for any other. These are whatever the sensor
/// measures: a gauge sensor reads 0 at ambient, and the controller wants absolute pressures, so
/// such a role needs `offset = 1.01325e5`.
pub fn pressure_factor(unit: &str) -> Option<f64> {
    match unit.trim() {
        "Pa" | "pa" => Some(1.0),
        "kPa" | "kpa" => Some(1.0e3),
        "MPa" => Some(1.0e6),
        "bar" => Some(1.0e5),
        "mbar" => Some(1.0e2),
        "psi" | "PSI" => Some(PA_PER_PSI),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_listed_unit_converts() {
        assert_eq!(length_factor(" mm "), Some(1e-3));
        assert_eq!(length_factor("µm"), Some(1e-6));
        assert_eq!(length_factor("μm"), Some(1e-6));
        assert_eq!(length_factor("M"), None);
        assert_eq!(length_factor("bar"), None);
        assert_eq!(pressure_factor("mbar"), Some(100.0));
        assert_eq!(pressure_factor("m"), None);
        assert!((PA_PER_PSI - 0.453_592_37 * 9.806_65 / (0.0254f64 * 0.0254)).abs() < 1e-9);
    }
}
