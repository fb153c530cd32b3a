//! The paper's Figs. 4 and 5 as PNG and SVG: every algorithm run on one chart, axes with units.

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

/// One point of a tracking run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingPoint {
    /// Time, s.
    pub t_s: f64,
    /// Reference position x_d, m.
    pub x_ref_m: f64,
    /// Position x, m, as the caller chooses: the true plant position in the study (`controller
    /// simulate`), the measured one in the demo (`gateway demo`).
    pub x_m: f64,
}

impl TrackingPoint {
    /// Tracking error x_d − x, m (the paper's Fig. 5).
    pub fn error_m(&self) -> f64 {
        self.x_ref_m - self.x_m
    }
}

/// A decimated series of one algorithm.
pub struct Series {
    /// Algorithm name.
    pub name: &'static str,
    /// Points, in time order.
    pub points: Vec<TrackingPoint>,
}

/// Keeps about `target` evenly spaced points of a run of `total` steps: push every step, keep
/// every `decimate`-th.
#[derive(Debug)]
pub struct Decimator {
    every: usize,
    seen: usize,
    /// The points kept.
    pub points: Vec<TrackingPoint>,
}

impl Decimator {
    /// About `target` points out of `total`.
    pub fn new(total: usize, target: usize) -> Self {
        let every = (total / target.max(1)).max(1);
        Self { every, seen: 0, points: Vec::with_capacity(total / every + 1) }
    }

    /// Offers the next point.
    pub fn push(&mut self, point: TrackingPoint) {
        if self.seen % self.every == 0 {
            self.points.push(point);
        }
        self.seen += 1;
    }
}

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a TrueType font for the labels (plotters draws no text without one).
pub(crate) fn ensure_font() -> anyhow::Result<()> {
    static REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let bytes = FONT_PATHS
                .iter()
                .find_map(|p| std::fs::read(p).ok())
                .ok_or_else(|| format!("no DejaVuSans.ttf in {FONT_PATHS:?}: install fonts-dejavu-core"))?;
            plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
                .map_err(|_| "DejaVuSans.ttf is not a usable font".to_string())
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

pub(crate) fn colour(i: usize) -> RGBColor {
    [RGBColor(0, 150, 0), RGBColor(30, 90, 220), RGBColor(150, 50, 170), RGBColor(220, 30, 30)][i % 4]
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    y_label: &str,
    series: &[Series],
    reference: bool,
    value: impl Fn(&TrackingPoint) -> f64,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let t_max = series.iter().flat_map(|s| s.points.last()).map(|p| p.t_s).fold(0.0, f64::max).max(1e-3);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for p in &s.points {
            for v in [value(p), if reference { p.x_ref_m * 1e3 } else { value(p) }] {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() || !hi.is_finite() || hi - lo < 1e-9 {
        (lo, hi) = (-1e-3, 1e-3);
    }
    let pad = 0.05 * (hi - lo);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, (lo - pad)..(hi + pad))
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    if reference {
        if let Some(first) = series.first() {
            chart
                .draw_series(LineSeries::new(
                    first.points.iter().map(|p| (p.t_s, p.x_ref_m * 1e3)),
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| anyhow!("{e}"))?
                .label("reference")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        }
    }
    for (i, s) in series.iter().enumerate() {
        let c = colour(i);
        chart
            .draw_series(LineSeries::new(s.points.iter().map(|p| (p.t_s, value(p))), c.stroke_width(1)))
            .map_err(|e| anyhow!("{e}"))?
            .label(s.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Writes `<stem>.png` and `<stem>.svg` in `dir`.
fn both(
    dir: &Path,
    stem: &str,
    title: &str,
    y: &str,
    series: &[Series],
    reference: bool,
    value: impl Fn(&TrackingPoint) -> f64 + Copy,
) -> anyhow::Result<()> {
    let png = dir.join(format!("{stem}.png"));
    draw(BitMapBackend::new(&png, (1200, 600)).into_drawing_area(), title, y, series, reference, value)
        .with_context(|| format!("drawing {}", png.display()))?;
    let svg = dir.join(format!("{stem}.svg"));
    draw(SVGBackend::new(&svg, (1200, 600)).into_drawing_area(), title, y, series, reference, value)
        .with_context(|| format!("drawing {}", svg.display()))?;
    Ok(())
}

/// The files [`figures`] writes, for a caller to check before its run that none is a folder.
pub const FIGURE_FILES: [&str; 4] = ["tracking.png", "tracking.svg", "error.png", "error.svg"];

/// The tracking chart (Fig. 4: x_d in black and x, in mm) and the error chart (Fig. 5: x_d − x in mm).
pub fn figures(dir: &Path, series: &[Series]) -> anyhow::Result<()> {
    ensure_font()?;
    both(dir, "tracking", "Tracking performance (Fig. 4)", "position x [mm]", series, true, |p| p.x_m * 1e3)?;
    both(dir, "error", "Tracking error x_d - x (Fig. 5)", "error [mm]", series, false, |p| p.error_m() * 1e3)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// The list that callers check before a run ([`FIGURE_FILES`]) is what [`figures`] writes:
    /// a name added to one and not the other would go unchecked.
    #[test]
    fn figure_files_are_the_files_figures_writes() {
        let dir = std::env::temp_dir().join(format!("ehps-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let points = (0..10).map(|k| TrackingPoint { t_s: k as f64 * 0.1, x_ref_m: 0.25, x_m: 0.24 }).collect();
        figures(&dir, &[Series { name: "pid", points }]).unwrap();
        let mut written: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        written.sort();
        let mut listed: Vec<String> = FIGURE_FILES.iter().map(|f| f.to_string()).collect();
        listed.sort();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(written, listed);
    }
}
