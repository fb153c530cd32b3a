//! Numbers in messages: Rust's `{}` writes every digit of a float, so a value typed as `1e300`
//! comes back as 301 digits, and a diverged state as a line of zeros. [`Readable`] keeps `{}`
//! where it is short and switches to `{:e}` where it is not.

/// A float as a message should show it: as `{}` between 10⁻⁴ and 10⁹ in magnitude (and for 0, NaN
/// and ±∞), else in exponent form (`1e300`, `-8.212931651593722e300`, `2.5e-7`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readable(pub f64);

impl std::fmt::Display for Readable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        let magnitude = v.abs();
        if v == 0.0 || !v.is_finite() || (1e-4..1e9).contains(&magnitude) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

/// The rule a value breaks, as an error states it: `rule` for a finite value, and that it must
/// be a finite number for NaN or ±∞ (`K_P = inf: must be >= 0` reads as if inf were refused for
/// its sign).
pub fn finite_rule(value: f64, rule: &str) -> &str {
    if value.is_finite() {
        rule
    } else {
        "must be a finite number"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_that_is_not_finite_is_told_so_whatever_the_rule() {
        assert_eq!(finite_rule(-1.0, "must be >= 0"), "must be >= 0");
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(finite_rule(v, "must be >= 0"), "must be a finite number");
        }
    }

    #[test]
    fn short_numbers_stay_as_they_are_and_long_ones_take_an_exponent() {
        let cases = [
            (0.0, "0"),
            (0.5, "0.5"),
            (-2000.0, "-2000"),
            (86400.0, "86400"),
            (1e-4, "0.0001"),
            (5.34e8, "534000000"),
            (1e9, "1e9"),
            (1e300, "1e300"),
            (-8.212931651593722e300, "-8.212931651593722e300"),
            (2.5e-7, "2.5e-7"),
            (f64::NAN, "NaN"),
            (f64::NEG_INFINITY, "-inf"),
        ];
        for (v, text) in cases {
            assert_eq!(Readable(v).to_string(), text);
        }
    }
}
