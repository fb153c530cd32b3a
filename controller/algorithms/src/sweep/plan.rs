//! The sweep as a list of runs: which cases and draws, which algorithms, and how shards split them.
//!
//! Runs are numbered in units: the selected named cases first (in the file's order), then the
//! Monte Carlo draws 0..N; each unit runs every selected algorithm in turn, so run `i` is unit
//! `i / A`, algorithm `i % A` (A algorithms), and every algorithm of a draw meets the same plant.
//!
//! What it does not do: run them ([`crate::study::run`] does, on the caller's threads).

use std::collections::BTreeMap;
use std::path::Path;

use ehps_protocol::number::Readable;
use ehps_protocol::AlgorithmId;
use serde::{Deserialize, Serialize};

use super::montecarlo::MonteCarlo;
use super::spec::{plant_defaults, scenario_from, CaseKind, Files, ResolvedCase, SweepSpec};
use super::{fingerprint, sweep_error, MONTE_CARLO};
use crate::algorithms::ControllerConfig;
use crate::scenario::{is_valid_duration, MAX_DURATION_S};
use crate::study::StudySetup;
use crate::ControlError;

/// What the command line chose.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// Run the named cases.
    pub cases: bool,
    /// Run this many Monte Carlo draws. With neither this nor `cases`, the sweep runs the cases
    /// and the section's own number of draws.
    pub monte_carlo: Option<u64>,
    /// Overrides the spec's seed.
    pub seed: Option<u64>,
    /// Overrides every run's duration, s.
    pub duration_s: Option<f64>,
    /// The algorithms, in order.
    pub algorithms: Vec<AlgorithmId>,
    /// Every algorithm's settings (`--gains`).
    pub controllers: ControllerConfig,
}

impl Default for SweepOptions {
    fn default() -> Self {
        Self {
            cases: false,
            monte_carlo: None,
            seed: None,
            duration_s: None,
            algorithms: AlgorithmId::ALL.to_vec(),
            controllers: ControllerConfig::default(),
        }
    }
}

/// What makes two sweeps the same sweep: shards merge only if theirs are equal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepIdentity {
    /// [`super::fingerprint`] of the spec, every file it names and the controllers' settings.
    pub fingerprint: String,
    /// The Monte Carlo seed.
    pub seed: u64,
    /// The named cases run.
    pub cases: Vec<String>,
    /// The Monte Carlo draws run.
    pub monte_carlo_runs: u64,
    /// The algorithms, in order.
    pub algorithms: Vec<String>,
    /// The duration override, if any.
    pub duration_s: Option<f64>,
    /// Runs in the whole sweep.
    pub total_runs: u64,
}

impl SweepIdentity {
    /// Run `index`'s unit (case or draw) and algorithm, as [`SweepPlan::run`] numbers them: the
    /// algorithms of a unit are consecutive runs.
    pub fn unit_and_algorithm(&self, index: u64) -> (u64, &str) {
        let (unit, j) = split_index(index, self.algorithms.len());
        (unit, &self.algorithms[j])
    }
}

/// Run `index` as (unit, algorithm's position) for `algorithms` algorithms (at least one).
fn split_index(index: u64, algorithms: usize) -> (u64, usize) {
    let a = algorithms.max(1) as u64;
    (index / a, (index % a) as usize)
}

/// Most Monte Carlo draws in one sweep: 4·10⁶ runs of the four algorithms, about 55 core-hours
/// of 20 s runs at 1 kHz, checked in about 5 s before the first one, and a `runs.json` of some
/// gigabytes.
pub const MAX_DRAWS: u64 = 1_000_000;

/// One slice of a sweep: shard `k` of `n` runs the units `u` with `u % n == k − 1` (every
/// algorithm of a unit in the same shard, so each shard has the same mix of controllers and
/// about the same work).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Shard {
    /// 1..=n.
    pub k: u64,
    /// Shards in all.
    pub n: u64,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { k: 1, n: 1 };

    /// Whether unit `u` is this shard's.
    pub fn has_unit(self, u: u64) -> bool {
        u % self.n == self.k - 1
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

impl std::str::FromStr for Shard {
    type Err = ControlError;

    /// `K/N` with 1 ≤ K ≤ N.
    fn from_str(s: &str) -> Result<Self, ControlError> {
        let bad = || sweep_error(format!("shard `{s}`: expected K/N with 1 <= K <= N, e.g. 2/8"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (u64, u64) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if k == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }
}

/// A [`ControlError::SweepOption`]: an option's error, which the caller reports without the spec's name.
fn option_error(message: impl Into<String>) -> ControlError {
    ControlError::SweepOption(message.into())
}

/// One run, ready for [`crate::study::run`].
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Position in the sweep.
    pub index: u64,
    /// The named case, or [`MONTE_CARLO`].
    pub case: String,
    /// Which figures judge it.
    pub kind: CaseKind,
    /// The Monte Carlo draw.
    pub draw: Option<u64>,
    /// The algorithm.
    pub algorithm: AlgorithmId,
    /// The run's seed.
    pub seed: u64,
    /// Drawn values or overrides.
    pub params: BTreeMap<String, f64>,
    /// Plant, nominal plant, controllers and scenario.
    pub setup: StudySetup,
}

/// The resolved sweep.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The named cases run (all of the file's, or none).
    pub cases: Vec<ResolvedCase>,
    monte_carlo: Option<MonteCarlo>,
    /// Draws run.
    pub monte_carlo_runs: u64,
    /// The algorithms, in order.
    pub algorithms: Vec<AlgorithmId>,
    /// What shards compare.
    pub identity: SweepIdentity,
}

impl SweepPlan {
    /// Parses and checks the whole specification (every case and, for each draw to run, the
    /// draw: a sweep fails before its first run, not in its thousandth), reading the files it
    /// names through `load` (paths as written in the spec; the caller resolves them).
    pub fn new(
        spec_text: &str,
        options: &SweepOptions,
        load: &mut dyn FnMut(&Path) -> Result<String, String>,
    ) -> Result<Self, ControlError> {
        let spec = SweepSpec::from_toml(spec_text)?;
        if options.algorithms.is_empty() {
            return Err(sweep_error("no algorithm to run"));
        }
        if let Some(d) = options.duration_s {
            // the option's message, as `controller simulate` words it (a run's duration has the
            // scenario's bound, a day)
            if !is_valid_duration(d) {
                return Err(option_error(format!(
                    "--duration {} must be a number of seconds in (0, {}]",
                    Readable(d),
                    Readable(MAX_DURATION_S)
                )));
            }
        }
        options.controllers.validate()?;
        let mut files = Files::new(load);
        let defaults = plant_defaults().map_err(sweep_error)?;
        let base = StudySetup { controllers: options.controllers.clone(), ..StudySetup::paper() };
        let mut cases = Vec::with_capacity(spec.cases.len());
        for case in &spec.cases {
            if cases.iter().any(|c: &ResolvedCase| c.name == case.name) {
                return Err(sweep_error(format!("case `{}` is named twice", case.name)));
            }
            cases.push(case.resolve(&mut files, &defaults, &base, options.duration_s).map_err(sweep_error)?);
        }
        let seed = options.seed.unwrap_or(spec.seed);
        let monte_carlo = match &spec.monte_carlo {
            Some(mc) => {
                let table = files.scenario_table(&mc.base).map_err(|e| sweep_error(format!("monte_carlo: {e}")))?;
                let scenario = scenario_from(&table, &mc.scenario, options.duration_s, &mut files)
                    .map_err(|e| sweep_error(format!("monte_carlo: {e}")))?;
                let mc_base = StudySetup { scenario, ..base.clone() };
                Some(MonteCarlo::new(mc, seed, mc_base, defaults.clone()).map_err(sweep_error)?)
            }
            None => None,
        };
        let (run_cases, draws) = match (options.cases, options.monte_carlo) {
            (false, None) => (true, monte_carlo.as_ref().map_or(0, MonteCarlo::default_runs)),
            (c, n) => (c, n.unwrap_or(0)),
        };
        if draws > 0 && monte_carlo.is_none() {
            return Err(option_error(format!("--monte-carlo {draws}: the spec has no [monte_carlo] section")));
        }
        if options.monte_carlo == Some(0) {
            return Err(option_error("--monte-carlo 0: give at least one draw"));
        }
        if draws > MAX_DRAWS {
            let why = "every draw is checked before the first run, and its rows would fill gigabytes";
            let message = format!(
                "at most {MAX_DRAWS} Monte Carlo draws in one sweep ({why}); run more as sweeps of other seeds"
            );
            return Err(match options.monte_carlo {
                Some(n) => option_error(format!("--monte-carlo {n}: {message}")),
                None => sweep_error(format!("[monte_carlo] runs = {draws}: {message}")),
            });
        }
        if !run_cases {
            cases.clear();
        }
        if cases.is_empty() && draws == 0 {
            return Err(sweep_error(
                "nothing to run: the spec has no [[case]] and no Monte Carlo draws were asked for",
            ));
        }
        if let Some(mc) = &monte_carlo {
            for d in 0..draws {
                mc.draw(d).map_err(sweep_error)?;
            }
        }
        let controllers = toml::to_string(&options.controllers).map_err(|e| sweep_error(e.to_string()))?;
        let texts = std::iter::once(spec_text).chain(files.texts.iter().map(String::as_str));
        let identity = SweepIdentity {
            fingerprint: fingerprint(texts.chain([controllers.as_str()])),
            seed,
            cases: cases.iter().map(|c| c.name.clone()).collect(),
            monte_carlo_runs: draws,
            algorithms: options.algorithms.iter().map(|a| a.name().to_string()).collect(),
            duration_s: options.duration_s,
            total_runs: (cases.len() as u64 + draws) * options.algorithms.len() as u64,
        };
        Ok(Self { cases, monte_carlo, monte_carlo_runs: draws, algorithms: options.algorithms.clone(), identity })
    }

    /// Cases plus draws.
    pub fn units(&self) -> u64 {
        self.cases.len() as u64 + self.monte_carlo_runs
    }

    /// Runs in the whole sweep.
    pub fn total_runs(&self) -> u64 {
        self.identity.total_runs
    }

    /// The indices of `shard`'s runs, in order.
    pub fn shard_runs(&self, shard: Shard) -> Vec<u64> {
        let a = self.algorithms.len() as u64;
        (0..self.units()).filter(|&u| shard.has_unit(u)).flat_map(|u| (0..a).map(move |j| u * a + j)).collect()
    }

    /// Run `index`.
    pub fn run(&self, index: u64) -> Result<RunSpec, ControlError> {
        if index >= self.total_runs() {
            return Err(sweep_error(format!("run {index} is beyond the sweep's {} runs", self.total_runs())));
        }
        let (unit, j) = split_index(index, self.algorithms.len());
        let algorithm = self.algorithms[j];
        if let Some(case) = self.cases.get(unit as usize) {
            return Ok(RunSpec {
                index,
                case: case.name.clone(),
                kind: case.kind,
                draw: None,
                algorithm,
                seed: case.setup.scenario.seed,
                params: case.params.clone(),
                setup: case.setup.clone(),
            });
        }
        let d = unit - self.cases.len() as u64;
        let mc = self.monte_carlo.as_ref().ok_or_else(|| sweep_error("no Monte Carlo section"))?;
        let draw = mc.draw(d).map_err(sweep_error)?;
        Ok(RunSpec {
            index,
            case: MONTE_CARLO.to_string(),
            kind: CaseKind::Tracking,
            draw: Some(d),
            algorithm,
            seed: draw.seed,
            params: draw.params,
            setup: draw.setup,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) const BASE: &str = "duration_s = 1.0\nrate_hz = 1000.0\n[sensors]\nquantize = true\n";

    pub(crate) fn spec() -> String {
        "seed = 3\n[[case]]\nname = \"nominal\"\nbase = \"b.toml\"\nkind = \"tracking\"\n\
         [[case]]\nname = \"heavy\"\nbase = \"b.toml\"\nkind = \"tracking\"\nplant = { m = 100.0 }\n\
         [monte_carlo]\nbase = \"b.toml\"\nruns = 5\nplant.b2 = { dist = \"uniform\", lo = 200.0, hi = 300.0 }\n"
            .to_string()
    }

    pub(crate) fn plan(options: &SweepOptions) -> Result<SweepPlan, ControlError> {
        let mut load =
            |p: &Path| if p == Path::new("b.toml") { Ok(BASE.to_string()) } else { Err(format!("no {}", p.display())) };
        SweepPlan::new(&spec(), options, &mut load)
    }

    /// `runs = 0` is no draws by default: the named cases alone with neither option, draws when
    /// `--monte-carlo N` asks; with no case either, nothing to run. (It was refused, even with
    /// `--cases`, where the section's default does not enter.)
    #[test]
    fn a_default_of_no_draws_runs_the_cases_alone() {
        let spec = spec().replace("runs = 5", "runs = 0");
        let mut load =
            |p: &Path| if p == Path::new("b.toml") { Ok(BASE.to_string()) } else { Err(format!("no {}", p.display())) };
        let p = SweepPlan::new(&spec, &SweepOptions::default(), &mut load).unwrap();
        assert_eq!((p.cases.len(), p.monte_carlo_runs), (2, 0));
        let asked = SweepOptions { monte_carlo: Some(3), ..SweepOptions::default() };
        assert_eq!(SweepPlan::new(&spec, &asked, &mut load).unwrap().monte_carlo_runs, 3);
        let no_cases = format!("seed = 3\n{}", &spec[spec.find("[monte_carlo]").unwrap()..]);
        let e = SweepPlan::new(&no_cases, &SweepOptions::default(), &mut load).unwrap_err().to_string();
        assert!(e.contains("nothing to run"), "{e}");
    }

    #[test]
    fn shards_cover_every_run_exactly_once() {
        let p = plan(&SweepOptions::default()).unwrap();
        assert_eq!((p.units(), p.total_runs()), (7, 28));
        let all = p.shard_runs(Shard::ALL);
        assert_eq!(all, (0..28).collect::<Vec<_>>());
        for n in 1..=9 {
            let mut seen: Vec<u64> = (1..=n).flat_map(|k| p.shard_runs(Shard { k, n })).collect();
            seen.sort_unstable();
            assert_eq!(seen, all, "{n} shards");
        }
        // a unit's algorithms stay together
        assert_eq!(p.shard_runs(Shard { k: 2, n: 3 }), vec![4, 5, 6, 7, 16, 17, 18, 19]);
    }

    #[test]
    fn runs_are_cases_then_draws_each_with_every_algorithm() {
        let p = plan(&SweepOptions::default()).unwrap();
        let r = p.run(5).unwrap();
        assert_eq!((r.case.as_str(), r.algorithm, r.draw), ("heavy", AlgorithmId::Acpid, None));
        assert_eq!(r.setup.plant.m_kg, 100.0);
        let (a, b) = (p.run(8).unwrap(), p.run(11).unwrap());
        assert_eq!(
            (a.draw, b.draw, a.algorithm, b.algorithm),
            (Some(0), Some(0), AlgorithmId::Pid, AlgorithmId::Proposed)
        );
        assert_eq!(a.params, b.params, "every algorithm of a draw meets the same plant");
        assert_eq!(a.seed, b.seed);
        assert!(p.run(28).is_err());
        assert_eq!(p.identity.seed, 3);
    }

    #[test]
    fn options_select_and_override() {
        let only_mc = plan(&SweepOptions { monte_carlo: Some(3), ..SweepOptions::default() }).unwrap();
        assert_eq!((only_mc.cases.len(), only_mc.total_runs()), (0, 12));
        let only_cases = plan(&SweepOptions { cases: true, ..SweepOptions::default() }).unwrap();
        assert_eq!(only_cases.total_runs(), 8);
        let one = plan(&SweepOptions { algorithms: vec![AlgorithmId::Bsmc], seed: Some(9), ..SweepOptions::default() })
            .unwrap();
        assert_eq!((one.total_runs(), one.identity.seed), (7, 9));
        assert_ne!(one.run(2).unwrap().params, only_mc.run(0).unwrap().params, "another seed, other draws");
        let short = plan(&SweepOptions { duration_s: Some(0.5), ..SweepOptions::default() }).unwrap();
        assert_eq!(short.run(0).unwrap().setup.scenario.duration_s, 0.5);
        assert_ne!(short.identity, plan(&SweepOptions::default()).unwrap().identity);
        // an option's errors are its own variant, which the command reports without the spec's name
        let option_error = |options: SweepOptions, starts: &str| match plan(&options) {
            Err(ControlError::SweepOption(m)) => assert!(m.starts_with(starts), "{m}"),
            other => panic!("{options:?}: {other:?}"),
        };
        option_error(SweepOptions { monte_carlo: Some(0), ..SweepOptions::default() }, "--monte-carlo 0:");
        option_error(SweepOptions { duration_s: Some(-1.0), ..SweepOptions::default() }, "--duration -1 ");
        // refused before a single draw is checked (10¹² of them would have taken days of silence)
        let huge = SweepOptions { monte_carlo: Some(1_000_000_000_000), ..SweepOptions::default() };
        option_error(huge, "--monte-carlo 1000000000000: at most 1000000 ");
        // the same bound from the spec's own key is the spec's error
        let mut load = |_: &Path| Ok(BASE.to_string());
        let many = SweepPlan::new(&spec().replace("runs = 5", "runs = 2000000"), &SweepOptions::default(), &mut load);
        assert!(
            matches!(&many, Err(ControlError::Sweep(m)) if m.starts_with("[monte_carlo] runs = 2000000: at most 1000000 ")),
            "{many:?}"
        );
    }

    #[test]
    fn shard_syntax() {
        assert_eq!("2/8".parse::<Shard>().unwrap(), Shard { k: 2, n: 8 });
        for bad in ["0/2", "3/2", "2", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().unwrap_err().to_string().contains("K/N"), "{bad}");
        }
    }
}
