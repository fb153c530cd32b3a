//! The open-loop run of `plant-emulator simulate`: the `t,u` input table parsed from text and the
//! run over it. Reading and writing files is the binary's business.

use std::ops::ControlFlow;

use crate::{Plant, PlantError, PlantState};

/// Parses the `t,u` CSV (s, V): header `t,u`, one row per step of `h_s`, t = 0, h, 2h, …
/// Returns the commands. Errors name the line and what is wrong with it.
pub fn parse_input_csv(text: &str, h_s: f64) -> Result<Vec<f64>, PlantError> {
    // a spreadsheet's UTF-8 export starts with a byte-order mark, which is not part of the header
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let bad = |line: usize, reason: String| PlantError::Csv { line: line + 1, reason };
    match lines.next() {
        Some((_, header)) if header.trim().replace(' ', "") == "t,u" => {}
        Some((i, header)) => return Err(bad(i, format!("header must be `t,u`, found `{}`", header.trim()))),
        None => return Err(bad(0, "empty file: expected a `t,u` header and rows".into())),
    }
    let mut commands = Vec::new();
    for (i, line) in lines {
        let mut fields = line.split(',').map(str::trim);
        let (t, u) = match (fields.next(), fields.next(), fields.next()) {
            (Some(t), Some(u), None) => (t, u),
            _ => return Err(bad(i, format!("expected two fields `t,u`, found `{line}`"))),
        };
        let t: f64 = t.parse().map_err(|_| bad(i, format!("t = `{t}` is not a number")))?;
        let u: f64 = u.parse().map_err(|_| bad(i, format!("u = `{u}` is not a number")))?;
        if !t.is_finite() || !u.is_finite() {
            return Err(bad(i, "t and u must be finite".into()));
        }
        let expected = commands.len() as f64 * h_s;
        if (t - expected).abs() > h_s * 1e-3 {
            return Err(bad(i, format!("t = {t} s, expected {expected} s (one row per {h_s} s step)")));
        }
        commands.push(u);
    }
    if commands.is_empty() {
        return Err(bad(0, "no data rows after the header".into()));
    }
    Ok(commands)
}

/// Runs the plant over `commands` (one per step, saturated by the plant) with a constant external
/// load. Calls `on_step(i, t, state)` for the initial state (i = 0) and after every step; stops
/// at the first state that is not finite ([`PlantError::Diverged`], not passed to `on_step`), or
/// with `Ok` where `on_step` breaks (the caller's own error, such as a file it cannot write: why
/// run the rest of the input for nothing).
pub fn run_open_loop(
    plant: &mut Plant,
    commands: &[f64],
    f_ext_n: f64,
    h_s: f64,
    mut on_step: impl FnMut(usize, f64, &PlantState) -> ControlFlow<()>,
) -> Result<(), PlantError> {
    if on_step(0, 0.0, &plant.state()).is_break() {
        return Ok(());
    }
    for (i, &u) in commands.iter().enumerate() {
        let state = plant.step(u, f_ext_n, h_s);
        let t_s = (i + 1) as f64 * h_s;
        if !state.is_finite() {
            return Err(PlantError::Diverged { t_s, state });
        }
        if on_step(i + 1, t_s, &state).is_break() {
            return Ok(());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects_with_line_numbers() {
        let u = parse_input_csv("t,u\n0,1.5\n0.0001,-2\n", 1e-4).unwrap();
        assert_eq!(u, vec![1.5, -2.0]);
        assert_eq!(parse_input_csv("\u{feff}t,u\r\n0,1.5\r\n", 1e-4).unwrap(), vec![1.5], "a BOM and CRLF");
        for (text, line) in [
            ("x,y\n0,1\n", 1),
            ("t,u\n0,1\n0.0002,1\n", 3),
            ("t,u\n0,abc\n", 2),
            ("t,u\n0,1,2\n", 2),
            ("t,u\n", 1),
            ("", 1),
            ("t,u\n0,NaN\n", 2),
        ] {
            match parse_input_csv(text, 1e-4) {
                Err(PlantError::Csv { line: l, .. }) => assert_eq!(l, line, "{text:?}"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
    }

    /// β_e typed in the wrong unit (1e15 for 5.34e8 Pa): the oil column's natural frequency,
    /// about 2.9·10⁵ rad/s, is past RK4's reach at 0.1 ms (ω·h ≈ 29 against 2.8).
    #[test]
    fn a_diverging_plant_stops_the_run_at_its_first_non_finite_state() {
        use crate::{Model, PlantParams};
        let model = Model::new(PlantParams { beta_e_pa: 1.0e15, ..PlantParams::default() }).unwrap();
        let mut plant = Plant::new(model);
        let mut seen = Vec::new();
        let e = run_open_loop(&mut plant, &[10.0; 2000], 0.0, 1e-4, |i, _, s| {
            seen.push((i, *s));
            ControlFlow::Continue(())
        })
        .unwrap_err();
        let PlantError::Diverged { t_s, state } = e.clone() else { panic!("{e:?}") };
        assert!(!state.is_finite() && seen.iter().all(|(_, s)| s.is_finite()), "{e}");
        assert!((t_s - seen.len() as f64 * 1e-4).abs() < 1e-9 && seen.len() < 2000, "{t_s} {}", seen.len());
        assert!(e.to_string().contains("beta_e in Pa"), "{e}");
        let mut nominal = Plant::new(Model::new(PlantParams::default()).unwrap());
        assert_eq!(run_open_loop(&mut nominal, &[10.0; 2000], 0.0, 1e-4, |_, _, _| ControlFlow::Continue(())), Ok(()));
    }

    /// A caller that breaks (its file cannot be written) ends the run at that step.
    #[test]
    fn a_step_callback_that_breaks_ends_the_run_there() {
        use crate::{Model, PlantParams};
        let mut plant = Plant::new(Model::new(PlantParams::default()).unwrap());
        let mut last = 0;
        let flow = |i: usize| if i == 7 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) };
        let run = run_open_loop(&mut plant, &[1.0; 2000], 0.0, 1e-4, |i, _, _| {
            last = i;
            flow(i)
        });
        assert_eq!((run, last), (Ok(()), 7));
        assert!((plant.time_s() - 7e-4).abs() < 1e-12, "{}", plant.time_s());
    }
}
