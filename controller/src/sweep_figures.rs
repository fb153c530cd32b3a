//! The robustness sweep's figures: a box plot per figure of merit (one box per algorithm, on a
//! log axis, since the four controllers' errors lie decades apart) and the worst run of each
//! algorithm over time (position, error, command), as PNG and SVG.
//!
//! Boxes span the quartiles with the median across; whiskers reach the most extreme runs within
//! 1.5 interquartile ranges of the box (Tukey's); runs beyond are dots. Quartiles interpolate as
//! the summary's percentiles do.

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::figures::{colour, ensure_font};

/// One algorithm's values of one figure.
#[derive(Debug, Clone)]
pub struct BoxData {
    /// Algorithm name.
    pub name: String,
    /// The values, in the figure's display unit, any order.
    pub values: Vec<f64>,
}

/// One sample of a worst run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// Time, s.
    pub t_s: f64,
    /// Reference, m.
    pub x_d_m: f64,
    /// True position, m.
    pub x_m: f64,
    /// x_d − x, m.
    pub e_m: f64,
    /// Command, V.
    pub u_v: f64,
}

/// An algorithm's worst run.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Algorithm name.
    pub algorithm: String,
    /// Which run (`mc draw 17`, `case load-plus-2kN`) and why it is the worst.
    pub label: String,
    /// Every control step.
    pub points: Vec<TrajectoryPoint>,
}

/// The study's colour of an algorithm (Figs. 4 and 5), so a controller looks the same in every
/// figure; others take the next ones.
fn algorithm_colour(name: &str, fallback: usize) -> RGBColor {
    colour(["pid", "acpid", "bsmc", "proposed"].iter().position(|a| *a == name).unwrap_or(fallback))
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{e}")
}

/// Type-7 quantile of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let last = sorted.len().saturating_sub(1);
    let h = last as f64 * q;
    let i = (h.floor() as usize).min(last);
    let j = (i + 1).min(last);
    sorted.get(i).map_or(f64::NAN, |&a| a + (h - i as f64) * (sorted.get(j).copied().unwrap_or(a) - a))
}

fn draw_boxes<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    unit: &str,
    data: &[BoxData],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    // values beyond PLOTTED_MAX are off the axis (an axis up to 1e308·2 overflows, and plotters
    // then searches its key points forever)
    let positive: Vec<f64> = data
        .iter()
        .flat_map(|d| d.values.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0 && *v <= PLOTTED_MAX)
        .collect();
    let hi = positive.iter().copied().fold(f64::MIN_POSITIVE, f64::max);
    let lo = positive.iter().copied().fold(hi, f64::min);
    // a log axis shows no zero: zeros sit at the floor
    let floor = (lo / 2.0).max(hi * 1e-6);
    let (y_lo, y_hi) = (floor, hi * 2.0);
    let n = data.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), (y_lo..y_hi).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc(format!("{unit} (log scale)"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    for (i, d) in data.iter().enumerate() {
        let c = algorithm_colour(&d.name, i);
        let x = i as f64;
        let mut v: Vec<f64> = d.values.iter().copied().filter(|v| v.is_finite()).map(|v| v.max(floor)).collect();
        v.sort_by(f64::total_cmp);
        let (px, py) = chart.backend_coord(&(x, y_lo));
        let label = format!("{} ({} runs)", d.name, v.len());
        root.draw(&Text::new(label, (px - 40, py + 12), ("sans-serif", 15).into_font())).map_err(err)?;
        if v.is_empty() {
            continue;
        }
        let (q1, med, q3) = (quantile(&v, 0.25), quantile(&v, 0.5), quantile(&v, 0.75));
        let iqr = q3 - q1;
        let low = v.iter().copied().find(|&y| y >= q1 - 1.5 * iqr).unwrap_or(q1);
        let high = v.iter().rev().copied().find(|&y| y <= q3 + 1.5 * iqr).unwrap_or(q3);
        let w = 0.3;
        chart.draw_series([Rectangle::new([(x - w, q1), (x + w, q3)], c.mix(0.25).filled())]).map_err(err)?;
        chart.draw_series([Rectangle::new([(x - w, q1), (x + w, q3)], c.stroke_width(2))]).map_err(err)?;
        let line = |points: Vec<(f64, f64)>, width| PathElement::new(points, c.stroke_width(width));
        chart
            .draw_series([
                line(vec![(x - w, med), (x + w, med)], 3),
                line(vec![(x, q3), (x, high)], 1),
                line(vec![(x, q1), (x, low)], 1),
                line(vec![(x - w / 2.0, high), (x + w / 2.0, high)], 1),
                line(vec![(x - w / 2.0, low), (x + w / 2.0, low)], 1),
            ])
            .map_err(err)?;
        let outliers = v.iter().copied().filter(|&y| y < low || y > high).map(|y| Circle::new((x, y), 3, c.filled()));
        chart.draw_series(outliers).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes `<stem>.png` and `<stem>.svg`: one box per algorithm.
pub fn box_plot(dir: &Path, stem: &str, title: &str, unit: &str, data: &[BoxData]) -> anyhow::Result<()> {
    ensure_font()?;
    let png = dir.join(format!("{stem}.png"));
    draw_boxes(BitMapBackend::new(&png, (1000, 600)).into_drawing_area(), title, unit, data)
        .with_context(|| format!("drawing {}", png.display()))?;
    let svg = dir.join(format!("{stem}.svg"));
    draw_boxes(SVGBackend::new(&svg, (1000, 600)).into_drawing_area(), title, unit, data)
        .with_context(|| format!("drawing {}", svg.display()))
}

/// Keeps, of each run of `bucket` consecutive points, the ones with the least and the largest
/// value, in time order: a few thousand points that still show every spike.
fn envelope(points: &[TrajectoryPoint], value: impl Fn(&TrajectoryPoint) -> f64, target: usize) -> Vec<(f64, f64)> {
    let bucket = (points.len() / target.max(1)).max(1);
    let mut out = Vec::with_capacity(2 * points.len() / bucket + 2);
    for chunk in points.chunks(bucket) {
        let by = |a: &&TrajectoryPoint, b: &&TrajectoryPoint| value(a).total_cmp(&value(b));
        let (Some(lo), Some(hi)) = (chunk.iter().min_by(by), chunk.iter().max_by(by)) else { continue };
        let (first, second) = if lo.t_s <= hi.t_s { (lo, hi) } else { (hi, lo) };
        out.push((first.t_s, value(first)));
        if second.t_s != first.t_s {
            out.push((second.t_s, value(second)));
        }
    }
    out
}

type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// Largest magnitude an axis is sized for; what lies beyond is drawn off the chart.
const PLOTTED_MAX: f64 = 1.0e100;

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y: &str,
    series: &[Series<'_>],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let t_max = series
        .iter()
        .flat_map(|s| s.2.last())
        .map(|p| p.0)
        .filter(|t| t.is_finite() && *t <= PLOTTED_MAX)
        .fold(1e-3, f64::max);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, points) in series {
        for p in points.iter().filter(|p| p.1.abs() <= PLOTTED_MAX) {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) || hi - lo < 1e-9 {
        (lo, hi) = (lo.min(0.0) - 1e-3, hi.max(0.0) + 1e-3);
    }
    let pad = 0.05 * (hi - lo);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, (lo - pad)..(hi + pad))
        .map_err(err)?;
    chart.configure_mesh().x_desc("t [s]").y_desc(y).label_style(("sans-serif", 12)).draw().map_err(err)?;
    for (name, c, points) in series {
        let c = *c;
        chart
            .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(1)))
            .map_err(err)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    if series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

fn draw_worst<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, runs: &[Trajectory]) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled("Worst run of each algorithm", ("sans-serif", 22)).map_err(err)?;
    let cells = root.split_evenly((runs.len().max(1), 3));
    for (row, run) in runs.iter().enumerate() {
        let c = algorithm_colour(&run.algorithm, row);
        let mm = |f: fn(&TrajectoryPoint) -> f64| move |p: &TrajectoryPoint| f(p) * 1e3;
        let position = [
            ("x_d", BLACK, envelope(&run.points, mm(|p| p.x_d_m), 700)),
            ("x", c, envelope(&run.points, mm(|p| p.x_m), 700)),
        ];
        let title = |what: &str| format!("{}: {what} ({})", run.algorithm, run.label);
        panel(&cells[3 * row], &title("position"), "x [mm]", &position)?;
        panel(
            &cells[3 * row + 1],
            &title("error"),
            "x_d - x [mm]",
            &[("e", c, envelope(&run.points, mm(|p| p.e_m), 700))],
        )?;
        panel(&cells[3 * row + 2], &title("command"), "u [V]", &[("u", c, envelope(&run.points, |p| p.u_v, 700))])?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes `worst.png` and `worst.svg`: for each algorithm's worst run, x_d and x, the error and
/// the command over time.
pub fn worst_figure(dir: &Path, runs: &[Trajectory]) -> anyhow::Result<()> {
    ensure_font()?;
    let height = 40 + 300 * runs.len().max(1) as u32;
    let png = dir.join("worst.png");
    draw_worst(BitMapBackend::new(&png, (1800, height)).into_drawing_area(), runs)
        .with_context(|| format!("drawing {}", png.display()))?;
    let svg = dir.join("worst.svg");
    draw_worst(SVGBackend::new(&svg, (1800, height)).into_drawing_area(), runs)
        .with_context(|| format!("drawing {}", svg.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_keeps_every_spike() {
        let points: Vec<TrajectoryPoint> = (0..10_000)
            .map(|k| TrajectoryPoint {
                t_s: k as f64 * 1e-3,
                x_d_m: 0.0,
                x_m: 0.0,
                e_m: if k == 4321 { 5.0 } else { (k as f64 * 0.01).sin() },
                u_v: 0.0,
            })
            .collect();
        let e = envelope(&points, |p| p.e_m, 500);
        assert!(e.len() <= 1002);
        assert!(e.iter().any(|p| p.1 == 5.0));
        assert!(e.windows(2).all(|w| w[0].0 < w[1].0), "in time order");
    }

    /// Values read back by `sweep-merge` from edited or damaged files: an `inf` in a trajectory
    /// or a metric of 1e308 sized an axis to infinity, and plotters then searched its key points
    /// without end. They are now left off the axis, and the figures are drawn.
    #[test]
    fn infinite_and_huge_values_are_drawn_off_the_axis() {
        let dir = std::env::temp_dir().join(format!("ehps-sweep-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let values = vec![1.0, 2.0, 1.0e308, f64::INFINITY, f64::NAN];
        box_plot(&dir, "box_huge", "huge", "mm", &[BoxData { name: "pid".into(), values }]).unwrap();
        let points: Vec<TrajectoryPoint> = (0..100)
            .map(|k| {
                let v = if k == 50 {
                    f64::INFINITY
                } else if k == 51 {
                    -1.0e308
                } else {
                    k as f64 * 1e-3
                };
                // the last time too: it sizes the time axis
                let t_s = if k == 99 { f64::INFINITY } else { k as f64 * 1e-3 };
                TrajectoryPoint { t_s, x_d_m: 0.25, x_m: v, e_m: v, u_v: v }
            })
            .collect();
        worst_figure(&dir, &[Trajectory { algorithm: "pid".into(), label: "run 0".into(), points }]).unwrap();
        for f in ["box_huge.png", "box_huge.svg", "worst.png", "worst.svg"] {
            assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 0, "{f}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
