//! Joining shards: each shard's manifest (`sweep.json`) says which sweep and which slice it ran;
//! the merge checks the shards are of one sweep, each slice once and none missing, and gives the
//! rows of the whole sweep in order, as the unsharded sweep would have written them.
//!
//! What it does not do: read the shards' folders (the caller hands in their manifests and rows).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::plan::{Shard, SweepIdentity};
use super::summary::ShardTiming;
use super::{sweep_error, RunRow};
use crate::ControlError;
use ehps_protocol::AlgorithmId;

/// What a sweep's output folder says about itself (`sweep.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The sweep it belongs to.
    pub identity: SweepIdentity,
    /// Its slice (1/1 for a whole or merged sweep).
    pub shard: Shard,
    /// Its share of the work, or for a merged folder every shard's.
    pub timing: Vec<ShardTiming>,
    /// The index of each algorithm's worst run in these rows ([`super::summary::worst_runs`]),
    /// whose trajectory the folder holds.
    pub worst: BTreeMap<String, u64>,
}

/// One shard as read back.
#[derive(Debug, Clone)]
pub struct ShardRows {
    /// Where it came from, for messages (its folder).
    pub source: String,
    /// Its `sweep.json`.
    pub manifest: Manifest,
    /// Its `runs.json`.
    pub rows: Vec<RunRow>,
}

/// Lists numbers compactly for a message: the first five of `count`, `1, 3, 5, 7, 9 … (250 in all)`.
/// The caller finds only those five: a count read from a file (a manifest's runs, its `--shard
/// 1/1000000000000`) would otherwise be a list of that many.
fn some(first: impl Iterator<Item = u64>, count: u64) -> String {
    let shown: Vec<String> = first.take(5).map(|i| i.to_string()).collect();
    if count > 5 {
        format!("{} … ({count} in all)", shown.join(", "))
    } else {
        shown.join(", ")
    }
}

/// What differs between two sweeps' identities, only that, in the words of the command line.
fn identity_difference(a: &SweepIdentity, b: &SweepIdentity) -> String {
    if a.fingerprint != b.fingerprint {
        return "the spec, the files it names or the gains differ".to_string();
    }
    let list = |v: &[String]| if v.is_empty() { "none".to_string() } else { v.join(", ") };
    let duration = |d: Option<f64>| d.map_or("the scenarios' own".to_string(), |d| format!("{d} s"));
    let mut differences = Vec::new();
    if a.seed != b.seed {
        differences.push(format!("seed {} vs {}", a.seed, b.seed));
    }
    if a.monte_carlo_runs != b.monte_carlo_runs {
        differences.push(format!("Monte Carlo draws {} vs {}", a.monte_carlo_runs, b.monte_carlo_runs));
    }
    if a.algorithms != b.algorithms {
        differences.push(format!("algorithms {} vs {}", list(&a.algorithms), list(&b.algorithms)));
    }
    if a.cases != b.cases {
        differences.push(format!("cases {} vs {}", list(&a.cases), list(&b.cases)));
    }
    if a.duration_s != b.duration_s {
        differences.push(format!("--duration {} vs {}", duration(a.duration_s), duration(b.duration_s)));
    }
    if differences.is_empty() {
        // only an edited manifest gets here with nothing else different (the run count follows
        // from the rest: `check_manifest`), so it is not told beside a real difference
        differences.push(format!("{} vs {} runs in all (an edited sweep.json?)", a.total_runs, b.total_runs));
    }
    differences.join("; ")
}

/// A manifest no sweep writes (a hand-edited or damaged `sweep.json`): a slice outside 1..=n, an
/// algorithm that is none, a duration no sweep takes, or a run count that is not cases and draws
/// times algorithms. Why: such a manifest had merged, and its nonsense went on into the merged
/// `sweep.json`; a shard 0 would also have wrapped in `Shard::has_unit`.
fn check_manifest(s: &ShardRows) -> Result<(), ControlError> {
    let bad = |what: String| Err(sweep_error(format!("{}/sweep.json: {what} (an edited sweep.json?)", s.source)));
    let (shard, id) = (s.manifest.shard, &s.manifest.identity);
    if shard.k == 0 || shard.k > shard.n {
        return bad(format!("shard {shard} is not a slice: K/N needs 1 <= K <= N"));
    }
    if let Some(a) = id.algorithms.iter().find(|a| !AlgorithmId::ALL.iter().any(|known| known.name() == *a)) {
        return bad(format!("`{a}` is not an algorithm"));
    }
    if id.algorithms.is_empty() {
        return bad("no algorithm".to_string());
    }
    if let Some(d) = id.duration_s.filter(|&d| !crate::scenario::is_valid_duration(d)) {
        return bad(format!("duration_s = {} is no sweep's --duration", ehps_protocol::number::Readable(d)));
    }
    let units = (id.cases.len() as u64).checked_add(id.monte_carlo_runs);
    if units.and_then(|u| u.checked_mul(id.algorithms.len() as u64)) != Some(id.total_runs) {
        return bad(format!(
            "total_runs = {} is not ({} cases + {} draws) × {} algorithms",
            id.total_runs,
            id.cases.len(),
            id.monte_carlo_runs,
            id.algorithms.len()
        ));
    }
    Ok(())
}

/// The rows of all `shards` by index, after checking they are one sweep's (same identity, same
/// shard count), each shard given once, every run present exactly once and in the shard that
/// runs it.
pub fn merge(shards: &[ShardRows]) -> Result<(SweepIdentity, Vec<RunRow>), ControlError> {
    let first = shards.first().ok_or_else(|| sweep_error("no shard folder given"))?;
    for s in shards {
        check_manifest(s)?;
    }
    let identity = &first.manifest.identity;
    let n = first.manifest.shard.n;
    let mut seen_shards: BTreeMap<u64, &str> = BTreeMap::new();
    for s in shards {
        if s.manifest.identity != *identity {
            let (a, b) = (identity, &s.manifest.identity);
            let what = identity_difference(a, b);
            return Err(sweep_error(format!(
                "{} and {} are not shards of the same sweep ({what})",
                first.source, s.source
            )));
        }
        if s.manifest.shard.n != n {
            return Err(sweep_error(format!(
                "{} is shard {} but {} is shard {}: all shards must split the sweep the same way",
                s.source, s.manifest.shard, first.source, first.manifest.shard
            )));
        }
        if let Some(other) = seen_shards.insert(s.manifest.shard.k, &s.source) {
            return Err(sweep_error(format!("shard {} is given twice ({other} and {})", s.manifest.shard, s.source)));
        }
    }
    // (the shards given are distinct and within 1..=n: `check_manifest`, the test above)
    let missing_shards = n - seen_shards.len() as u64;
    let mut by_index: BTreeMap<u64, RunRow> = BTreeMap::new();
    for s in shards {
        for r in &s.rows {
            if r.index >= identity.total_runs {
                return Err(sweep_error(format!(
                    "{} has run {}, beyond the sweep's {} runs",
                    s.source, r.index, identity.total_runs
                )));
            }
            let (unit, algorithm) = identity.unit_and_algorithm(r.index);
            if !s.manifest.shard.has_unit(unit) {
                return Err(sweep_error(format!(
                    "{} has run {}, which is not shard {}'s (a runs.json moved between shards?)",
                    s.source, r.index, s.manifest.shard
                )));
            }
            // the worst runs and their files are keyed by the row's algorithm
            if r.algorithm != algorithm {
                return Err(sweep_error(format!(
                    "{} has run {} as `{}`, which is `{algorithm}`'s in this sweep (an edited runs.json?)",
                    s.source, r.index, r.algorithm
                )));
            }
            if by_index.insert(r.index, r.clone()).is_some() {
                return Err(sweep_error(format!("run {} appears twice (again in {})", r.index, s.source)));
            }
        }
    }
    // The rows are unique and below total_runs, so their count says whether any is missing;
    // only then are the first few missing ones looked for (a manifest's total_runs is read from
    // a file: 10¹² would have been a list of 10¹² indices).
    let missing_count = identity.total_runs - by_index.len() as u64;
    if missing_count > 0 {
        let listed = some((0..identity.total_runs).filter(|i| !by_index.contains_key(i)), missing_count);
        let hint = if missing_shards == 0 {
            "a shard's runs.json is incomplete".to_string()
        } else {
            let first = (1..=n).filter(|k| !seen_shards.contains_key(k));
            format!("shard(s) {} of {n} not given", some(first, missing_shards))
        };
        let (runs, are) = if missing_count == 1 { ("run", "is") } else { ("runs", "are") };
        return Err(sweep_error(format!("{runs} {listed} {are} missing: {hint}")));
    }
    Ok((identity.clone(), by_index.into_values().collect()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::plan::tests::plan;
    use crate::sweep::{CaseKind, SweepOptions};

    fn shard(k: u64, n: u64, identity: &SweepIdentity, indices: &[u64]) -> ShardRows {
        let rows = indices
            .iter()
            .map(|&index| RunRow {
                index,
                case: "c".into(),
                kind: CaseKind::Tracking,
                draw: None,
                algorithm: identity.unit_and_algorithm(index).1.to_string(),
                seed: 1,
                params: BTreeMap::new(),
                metrics: None,
                error: Some("x".into()),
                wall_time_s: 0.0,
            })
            .collect();
        let manifest =
            Manifest { identity: identity.clone(), shard: Shard { k, n }, timing: vec![], worst: BTreeMap::new() };
        ShardRows { source: format!("shard{k}"), manifest, rows }
    }

    #[test]
    fn merges_complete_shards_and_refuses_duplicates_gaps_and_strangers() {
        let p = plan(&SweepOptions::default()).unwrap();
        let id = &p.identity;
        let runs = |k| p.shard_runs(Shard { k, n: 2 });
        let (a, b) = (shard(1, 2, id, &runs(1)), shard(2, 2, id, &runs(2)));
        let (_, rows) = merge(&[b.clone(), a.clone()]).unwrap();
        assert_eq!(rows.iter().map(|r| r.index).collect::<Vec<_>>(), (0..p.total_runs()).collect::<Vec<_>>());
        let e = merge(std::slice::from_ref(&a)).unwrap_err().to_string();
        assert!(e.contains("missing") && e.contains("shard(s) 2 of 2"), "{e}");
        let e = merge(&[a.clone(), a.clone(), b.clone()]).unwrap_err().to_string();
        assert!(e.contains("given twice"), "{e}");
        let mut other = a.clone();
        other.manifest.identity.seed = 99;
        let e = merge(&[other, b.clone()]).unwrap_err().to_string();
        assert!(
            e.ends_with(&format!("not shards of the same sweep (seed 99 vs {})", id.seed)),
            "only what differs: {e}"
        );
        let mut shorter = a.clone();
        shorter.manifest.identity.duration_s = Some(0.5);
        let e = merge(&[shorter, b.clone()]).unwrap_err().to_string();
        assert!(e.ends_with("(--duration 0.5 s vs the scenarios' own)"), "{e}");
        let mut edited = a.clone();
        edited.manifest.identity.total_runs += 1;
        let e = merge(&[edited, b.clone()]).unwrap_err().to_string();
        assert!(e.contains("total_runs") && e.ends_with("(an edited sweep.json?)"), "{e}");
        let three = shard(3, 3, id, &[]);
        assert!(merge(&[a.clone(), three]).unwrap_err().to_string().contains("the same way"));
        let mut dup = a.clone();
        dup.rows.push(a.rows[0].clone());
        assert!(merge(&[dup, b.clone()]).unwrap_err().to_string().contains("appears twice"));
        assert!(merge(&[]).is_err());
        // Defect: a row in another shard's runs.json merged as if it were that shard's
        let (mut rest, mut moved) = (a.clone(), b.clone());
        moved.rows.push(rest.rows.remove(0));
        let e = merge(&[rest, moved]).unwrap_err().to_string();
        assert!(e.contains("which is not shard 2/2's"), "{e}");
        let mut renamed = a.clone();
        renamed.rows[0].algorithm = "proposed".into();
        let e = merge(&[renamed, b.clone()]).unwrap_err().to_string();
        assert!(e.contains("has run 0 as `proposed`, which is `pid`'s"), "{e}");
        // Defect: a slice of 10¹² shards (a sweep writes one for `--shard 1/1000000000000`) made a
        // list of every missing shard and ran out of memory
        let n = 1_000_000_000_000;
        let thin = shard(1, n, id, &p.shard_runs(Shard { k: 1, n }));
        let e = merge(&[thin]).unwrap_err().to_string();
        assert!(e.contains("shard(s) 2, 3, 4, 5, 6 … (999999999999 in all) of 1000000000000 not given"), "{e}");
    }

    /// Defect: manifests no sweep writes merged, and their values went on into the merged
    /// `sweep.json` (or, for shard 0, would have wrapped in `Shard::has_unit`).
    #[test]
    fn a_manifest_no_sweep_writes_is_refused_naming_what() {
        let p = plan(&SweepOptions::default()).unwrap();
        let whole = shard(1, 1, &p.identity, &p.shard_runs(Shard::ALL));
        assert!(merge(std::slice::from_ref(&whole)).is_ok());
        type Edit = fn(&mut Manifest);
        let edits: [(Edit, &str); 6] = [
            (|m| m.shard = Shard { k: 0, n: 1 }, "shard 0/1 is not a slice"),
            (|m| m.shard = Shard { k: 7, n: 3 }, "shard 7/3 is not a slice"),
            (|m| m.identity.algorithms[0] = "nonsense".into(), "`nonsense` is not an algorithm"),
            (|m| m.identity.algorithms.clear(), "no algorithm"),
            (|m| m.identity.duration_s = Some(-1.0), "duration_s = -1"),
            (|m| m.identity.monte_carlo_runs += 1, "total_runs"),
        ];
        for (edit, needle) in edits {
            let mut s = whole.clone();
            edit(&mut s.manifest);
            let e = merge(&[s]).unwrap_err().to_string();
            assert!(e.contains("shard1/sweep.json: ") && e.contains(needle), "{needle}: {e}");
        }
    }
}
