//! The bounded soak as CI runs it: a short `gateway soak` reports every figure the README's long
//! run gives, measured (the figures themselves depend on the machine: they are reported, and only
//! what must hold anywhere is asserted).
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::run;

#[test]
fn a_short_soak_reports_periods_sequence_errors_trips_and_memory() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("soak");
    let o = run("gateway", &["soak", "--minutes", "0.15", "--rate", "1000", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("soak.json")).unwrap()).unwrap();
    eprintln!("{report:#}");
    let n = |k: &str| report[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {report}"));
    // 9 s of loop, then the nodes' wind-down: under a loaded CI machine that end took 3.6 s once
    // (12.6 s in all); the bound is there to catch a loop that does not stop
    assert!((8.5..20.0).contains(&n("wall_s")), "9 s of wall time and the wind-down");
    // how close the loop kept to its rate is the machine's figure, reported above, not asserted
    // (CI once ran it at 80 % with the machine loaded); what must hold is that it ran and counted
    assert!(n("periods") > 0.0 && n("periods") <= n("periods_expected") + 1.0, "periods counted");
    // a late period is integrated in its overrun's catch-up but has no Sensors frame of its own
    let sent = n("periods") - n("plant_caught_up");
    assert_eq!(n("missed_periods"), (n("periods_expected") - sent).max(0.0));
    assert!(n("steps") > 0.0 && n("steps") <= sent + 1.0, "one step a measurement at most (and the first)");
    for k in [
        "controller_timeouts",
        "controller_trips",
        "plant_overruns",
        "plant_skipped",
        "reaction_p50_us",
        "reaction_p99_us",
    ] {
        n(k);
    }
    assert!(n("rss_after_warmup_kib") > 0.0 && n("rss_end_kib") > 0.0 && n("rss_max_kib") >= n("rss_end_kib"));
    let classes = report["sensors_by_class"].as_object().unwrap();
    for k in ["ok", "lost_frames", "wrong_sequence", "repeated_counter", "bad_crc"] {
        assert!(classes.contains_key(k), "{k}");
    }
}
