//! `plant-emulator simulate` as a user runs it: the bundled example, and bad input of every kind.
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::{assert_usage_error, repo_root, run, stopped_by_a_full_disk_at_s, write_file};

#[test]
fn simulates_the_bundled_example() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("states.csv");
    let input = repo_root().join("examples/open-loop-u.csv");
    let o = run("plant-emulator", &["simulate", "--input", input.to_str().unwrap(), "--output", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,x,v,p1,p2"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 40_001, "initial state plus one row per input step");
    assert_eq!(rows[0], vec![0.0, 0.25, 0.0, 1.0e5, 1.0e5 * 0.04f64.powi(2) / (0.04f64.powi(2) - 0.028f64.powi(2))]);
    // +4 V for 1.5 s extends by about 1.5 s · η·D·K_dr·4/A1 = 0.083 m
    let at_1_5 = &rows[15_000];
    assert!((at_1_5[0] - 1.5).abs() < 1e-9);
    assert!((at_1_5[1] - 0.25 - 0.083).abs() < 0.005, "x(1.5 s) = {}", at_1_5[1]);
    // every value finite and the position within the stroke
    assert!(rows.iter().all(|r| r.iter().all(|v| v.is_finite()) && (0.0..=0.5).contains(&r[1])));
    assert!(
        rows.iter().all(|r| r[3] > 0.0 && r[4] > 0.0) && !String::from_utf8_lossy(&o.stderr).contains("below 0 Pa")
    );
}

/// Full command out for 0.5 s, then full command back while the piston still moves: the pump
/// drains the chamber the piston is still expanding below 0 Pa absolute (the model has no
/// cavitation). The run completes, its rows show it, and the run warns from when.
#[test]
fn a_reversal_at_full_speed_below_vacuum_is_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let rows: String =
        (0..10_000).map(|i| format!("{},{}\n", i as f64 * 1e-4, if i < 5000 { 10 } else { -10 })).collect();
    let input = write_file(dir.path(), "u.csv", &format!("t,u\n{rows}"));
    let out = dir.path().join("s.csv");
    let o = run("plant-emulator", &["simulate", "--input", &input, "--output", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let first_below = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse::<f64>().unwrap()).collect::<Vec<_>>())
        .find(|r| r[3] < 0.0 || r[4] < 0.0)
        .expect("a row below vacuum");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let warning = stderr.lines().find(|l| l.contains("below 0 Pa absolute")).unwrap_or_else(|| panic!("{stderr}"));
    assert!(warning.contains(&format!("first at t = {:.4} s", first_below[0])), "{warning} vs {first_below:?}");
}

#[test]
fn parameter_overrides_change_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("plant.toml");
    std::fs::write(&params, "F_ext = 2000.0\n").unwrap();
    let input = dir.path().join("u.csv");
    std::fs::write(
        &input,
        "t,u\n".to_string() + &(0..5000).map(|i| format!("{},0\n", i as f64 * 1e-4)).collect::<String>(),
    )
    .unwrap();
    let out = dir.path().join("s.csv");
    let args = [
        "simulate",
        "--input",
        input.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
    ];
    let o = run("plant-emulator", &args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let last = std::fs::read_to_string(&out).unwrap().lines().last().unwrap().to_string();
    let x: f64 = last.split(',').nth(1).unwrap().parse().unwrap();
    // a 2 kN load pushes the idle piston back (the pump at rest holds only through compressibility)
    assert!(x < 0.25, "x = {x}");
}

#[test]
fn bad_input_exits_2_with_a_message_that_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| write_file(dir.path(), name, text);
    let good_csv = write("good.csv", "t,u\n0,1\n0.0001,1\n");
    let out = dir.path().join("out.csv").to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![write("a.csv", "t,v\n0,1\n")], "header"),
        (vec![write("b.csv", "t,u\n0,1\n0.0001,x\n")], "line 3"),
        (vec![write("c.csv", "t,u\n0,1\n0.01,1\n")], "expected 0.0001"),
        (vec!["/no/such/file.csv".into()], "cannot read"),
        (vec![good_csv.clone(), "--params".into(), write("p1.toml", "beta = 1.0\n")], "unknown field `beta`"),
        (vec![good_csv.clone(), "--params".into(), write("p2.toml", "m = 0.0\n")], "`m`"),
        (vec![good_csv.clone(), "--params".into(), write("p3.toml", "L = -0.5\n")], "`L`"),
        (vec![good_csv.clone(), "--params".into(), write("p4.toml", "beta_e = [1]\n")], "beta_e"),
        // physical values the fixed step cannot follow: refused before the first row, with the fix
        (
            vec![good_csv.clone(), "--params".into(), write("p5.toml", "m = 5.0\n")],
            "raise v_s to at least 0.001858 m/s",
        ),
        (vec![good_csv, "--params".into(), write("p6.toml", "beta_e = 1.6e9\n")], "raise dp_tr to at least 14480 Pa"),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["simulate".to_string(), "--output".into(), out.clone(), "--input".into()];
        args.extend(extra);
        assert_usage_error("plant-emulator", &args, needle);
    }
    // Defect: an --output naming the input (or the parameters) overwrote it with the run's rows
    let params = write("p8.toml", "m = 50.0\n");
    let inputs = dir.path().join("inputs");
    std::fs::create_dir(&inputs).unwrap();
    let csv = write_file(&inputs, "u.csv", "t,u\n0,1\n0.0001,1\n");
    let (hard, soft) = (inputs.join("hard.csv"), inputs.join("soft.csv"));
    std::fs::hard_link(&csv, &hard).unwrap();
    std::os::unix::fs::symlink(&csv, &soft).unwrap();
    for (output, needle) in [
        (csv.clone(), "is the --input file"),
        (format!("{}/../inputs/./u.csv", inputs.display()), "is the --input file"),
        (hard.display().to_string(), "is the --input file"),
        (soft.display().to_string(), "is the --input file"),
        (params.clone(), "is the --params file"),
    ] {
        let args: Vec<String> = ["simulate", "--input", &csv, "--params", &params, "--output", &output]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_usage_error("plant-emulator", &args, needle);
    }
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), "t,u\n0,1\n0.0001,1\n", "the input as it was");
    assert_eq!(std::fs::read_to_string(&params).unwrap(), "m = 50.0\n");
    // the emulator on a bus refuses the same parameters before it opens the bus
    let light = write("p7.toml", "m = 5.0\n");
    let args: Vec<String> = ["run", "--bus", "nosuchcan8", "--params", &light].iter().map(|s| s.to_string()).collect();
    assert_usage_error("plant-emulator", &args, "parameters too stiff");
}

/// An output that cannot be written (`/dev/full`) stops the run at the first rows that do not
/// fit, with exit 1 and the time, not after the whole input.
#[test]
fn a_full_disk_stops_the_run_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("u.csv");
    let rows: String = (0..100_000).map(|i| format!("{},1\n", i as f64 * 1e-4)).collect();
    std::fs::write(&input, "t,u\n".to_string() + &rows).unwrap();
    let o = run("plant-emulator", &["simulate", "--input", input.to_str().unwrap(), "--output", "/dev/full"]);
    let t_s = stopped_by_a_full_disk_at_s(&o, "/dev/full");
    assert!(t_s < 1.0, "stopped at t = {t_s} s of 10 s");
}
