//! The distributions of the Monte Carlo draws and the generator of each draw.
//!
//! What it does: `{ dist = "uniform", lo, hi }`, `{ dist = "normal", mean, sd }` (either
//! optionally `clip = [lo, hi]`) and `{ dist = "choice", values = [...] }` from TOML, checked
//! before any draw; and [`draw_rng`], the generator of draw `d` of a sweep of seed `s`, a
//! function of `(s, d)` alone.
//!
//! What it does not do: know what is drawn (plant parameters, loads, …: [`super::montecarlo`]).

use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// One distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dist", rename_all = "snake_case", deny_unknown_fields)]
pub enum Dist {
    /// Uniform on [lo, hi].
    Uniform {
        /// Lower end.
        lo: f64,
        /// Upper end (≥ lo; equal gives a constant).
        hi: f64,
        /// Clamp the draw to [a, b].
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clip: Option<[f64; 2]>,
    },
    /// Normal of mean and standard deviation.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation (≥ 0).
        sd: f64,
        /// Clamp the draw to [a, b] (a normal reaches any value: clip what must stay physical).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clip: Option<[f64; 2]>,
    },
    /// One of the values, each as likely.
    Choice {
        /// The values (at least one).
        values: Vec<f64>,
    },
}

impl Dist {
    /// Checks the parameters; the error text starts with the distribution's key, `key`.
    pub fn validate(&self, key: &str) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{key}: {name} = {} must be finite", ehps_protocol::number::Readable(v)))
            }
        };
        let clip_ok = |clip: &Option<[f64; 2]>| match clip {
            Some([a, b]) if !(a.is_finite() && b.is_finite() && a <= b) => {
                Err(format!("{key}: clip = [{a}, {b}] must be finite with lo <= hi"))
            }
            _ => Ok(()),
        };
        match self {
            Dist::Uniform { lo, hi, clip } => {
                finite("lo", *lo)?;
                finite("hi", *hi)?;
                if lo > hi {
                    return Err(format!("{key}: uniform needs lo <= hi (lo = {lo}, hi = {hi})"));
                }
                clip_ok(clip)
            }
            Dist::Normal { mean, sd, clip } => {
                finite("mean", *mean)?;
                finite("sd", *sd)?;
                if *sd < 0.0 {
                    return Err(format!("{key}: normal needs sd >= 0 (sd = {sd})"));
                }
                clip_ok(clip)
            }
            Dist::Choice { values } => {
                if values.is_empty() {
                    return Err(format!("{key}: choice needs at least one value"));
                }
                values.iter().try_for_each(|v| finite("a value", *v))
            }
        }
    }

    /// One draw. Each kind takes a fixed amount of the generator but the normal's (a ziggurat
    /// sometimes retries): only the generator's seed, not its position, is reproducible across
    /// specifications.
    pub fn sample(&self, rng: &mut Pcg64) -> f64 {
        let clamp = |v: f64, clip: &Option<[f64; 2]>| clip.map_or(v, |[a, b]| v.clamp(a, b));
        match self {
            Dist::Uniform { lo, hi, clip } => clamp(lo + (hi - lo) * rng.gen::<f64>(), clip),
            Dist::Normal { mean, sd, clip } => {
                let z: f64 = rng.sample(StandardNormal);
                clamp(mean + sd * z, clip)
            }
            Dist::Choice { values } => {
                let i = rng.gen_range(0..values.len().max(1));
                values.get(i).copied().unwrap_or(0.0)
            }
        }
    }
}

/// SplitMix64's finaliser: a bijection of u64 that scatters nearby inputs.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The generator of draw `draw` of a sweep seeded `seed`: PCG-64 whose 128-bit state holds both,
/// each scattered by SplitMix64 (a bijection, so no two (seed, draw) pairs share a state), on a
/// fixed stream.
pub fn draw_rng(seed: u64, draw: u64) -> Pcg64 {
    let state = (u128::from(splitmix64(seed)) << 64) | u128::from(splitmix64(draw ^ 0x5eed_0fd4_a7a7_0001));
    Pcg64::new(state, 0xa02b_dbf7_bb3c_0a7a_c28f_a16a_64ab_f96f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Dist, toml::de::Error> {
        #[derive(Deserialize)]
        struct W {
            d: Dist,
        }
        toml::from_str::<W>(&format!("d = {text}")).map(|w| w.d)
    }

    #[test]
    fn parses_the_three_kinds_and_rejects_bad_ones() {
        assert_eq!(
            parse("{ dist = \"uniform\", lo = 40, hi = 60.0 }").unwrap(),
            Dist::Uniform { lo: 40.0, hi: 60.0, clip: None }
        );
        let n = parse("{ dist = \"normal\", mean = 5.34e8, sd = 5e7, clip = [1e8, 1e9] }").unwrap();
        assert!(n.validate("beta_e").is_ok());
        assert!(parse("{ dist = \"choice\", values = [0, 1, 2] }").unwrap().validate("d").is_ok());
        assert!(parse("{ dist = \"uniform\", lo = 1.0, hi = 2.0, mean = 3.0 }")
            .unwrap_err()
            .to_string()
            .contains("mean"));
        assert!(parse("{ dist = \"gamma\", k = 1.0 }").is_err());
        let e = parse("{ dist = \"uniform\", lo = 2.0, hi = 1.0 }").unwrap().validate("plant.m").unwrap_err();
        assert!(e.contains("plant.m") && e.contains("lo <= hi"), "{e}");
        assert!(parse("{ dist = \"normal\", mean = 1.0, sd = -1.0 }").unwrap().validate("x").is_err());
        assert!(parse("{ dist = \"choice\", values = [] }").unwrap().validate("x").is_err());
        let e = parse("{ dist = \"normal\", mean = 1.0, sd = 1.0, clip = [2.0, 1.0] }").unwrap().validate("x");
        assert!(e.unwrap_err().contains("clip"));
    }

    #[test]
    fn draws_stay_in_range_and_have_the_right_moments() {
        let mut rng = draw_rng(1, 0);
        let u = Dist::Uniform { lo: 2.0, hi: 3.0, clip: None };
        let n = Dist::Normal { mean: 10.0, sd: 2.0, clip: Some([5.0, 15.0]) };
        let c = Dist::Choice { values: vec![0.0, 1.0, 2.0] };
        let us: Vec<f64> = (0..20_000).map(|_| u.sample(&mut rng)).collect();
        let ns: Vec<f64> = (0..20_000).map(|_| n.sample(&mut rng)).collect();
        let cs: Vec<f64> = (0..3000).map(|_| c.sample(&mut rng)).collect();
        assert!(us.iter().all(|v| (2.0..=3.0).contains(v)));
        assert!((us.iter().sum::<f64>() / 20_000.0 - 2.5).abs() < 0.01);
        assert!(ns.iter().all(|v| (5.0..=15.0).contains(v)));
        let mean = ns.iter().sum::<f64>() / 20_000.0;
        let sd = (ns.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 20_000.0).sqrt();
        assert!((mean - 10.0).abs() < 0.05 && (sd - 2.0).abs() < 0.1, "{mean} {sd}");
        for v in [0.0, 1.0, 2.0] {
            let k = cs.iter().filter(|&&x| x == v).count();
            assert!((900..1100).contains(&k), "{v}: {k}");
        }
    }

    #[test]
    fn each_draw_has_its_own_reproducible_generator() {
        let first = |seed, draw| draw_rng(seed, draw).gen::<u64>();
        assert_eq!(first(1, 5), first(1, 5));
        let mut seen: Vec<u64> = (0..1000).map(|d| first(1, d)).chain((0..1000).map(|d| first(2, d))).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 2000, "no two (seed, draw) pairs start alike");
    }
}
