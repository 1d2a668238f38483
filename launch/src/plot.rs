//! Small SVG plotting helpers for the estimation and latency analyses.
//!
//! Every function renders one self-contained SVG file with plotters' SVG
//! backend. Text is written as SVG `<text>` elements (font family
//! `sans-serif`) and is laid out by plotters' built-in size estimate, so no
//! system fonts are needed to produce the files; the viewer picks the font.
//!
//! Input data are plain slices. Non-finite values (NaN, ±inf) are skipped,
//! paired `x`/`y` slices of different lengths are truncated to the shorter
//! one, and long series are reduced to at most [`MAX_LINE_POINTS`] points with
//! a min/max-preserving decimation so that spikes stay visible.

use std::ops::Range;
use std::path::Path;

use anyhow::{Context, bail};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, DefaultFormatting, KeyPointHint, ValueFormatter};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Upper bound on the number of points drawn per line.
pub const MAX_LINE_POINTS: usize = 2000;

/// Font family used for every text element.
const FONT: &str = "sans-serif";

/// Line colours (the "tab10" palette).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One subplot of [`envelope_grid`]: an estimate error and its 3-sigma bound.
#[derive(Debug, Clone, Copy)]
pub struct EnvelopePanel<'a> {
    /// State name shown above the panel, e.g. `"bias gyro0 x"`.
    pub name: &'a str,
    /// Unit of `error` and `sigma3`, e.g. `"rad/s"`; may be empty.
    pub unit: &'a str,
    /// Estimate error (estimate minus truth), one value per time sample.
    pub error: &'a [f64],
    /// Three times the filter's standard deviation, one value per time sample.
    pub sigma3: &'a [f64],
}

/// One named line of [`lines`].
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend entry.
    pub name: &'a str,
    /// Abscissae, expected in increasing order.
    pub x: &'a [f64],
    /// Ordinates, paired with `x`.
    pub y: &'a [f64],
}

/// Writes a grid of compact subplots (three columns), one per panel, each
/// showing the estimate error over `time_s` inside a shaded ±3σ band.
///
/// The caption of each panel also gives the share of samples whose error lies
/// inside the band. The y range is symmetric and always covers the whole
/// error; a very large initial σ (before convergence) may be cut at the top
/// so that the converged band stays readable.
pub fn envelope_grid(
    path: &Path,
    title: &str,
    time_s: &[f64],
    panels: &[EnvelopePanel],
) -> anyhow::Result<()> {
    const PANEL_W: u32 = 400;
    const PANEL_H: u32 = 230;
    const TITLE_H: u32 = 44;
    let cols = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(cols).max(1);
    let size = (PANEL_W * cols as u32, TITLE_H + PANEL_H * rows as u32);
    render(path, size, |root| {
        let body = titled(root, title, TITLE_H)?;
        if panels.is_empty() {
            no_data(&body)?;
            return Ok(());
        }
        let cells = body.split_evenly((rows, cols));
        for (panel, area) in panels.iter().zip(cells.iter()) {
            draw_envelope_panel(area, time_s, panel)?;
        }
        Ok(())
    })
}

/// Writes a line chart of several `series` with a legend.
///
/// `band`, if given as `(low, high)`, is drawn as a shaded horizontal band
/// with dashed edges (e.g. a 95 % chi-square acceptance band). With `log_y`
/// the y axis is logarithmic and non-positive values are skipped.
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    band: Option<(f64, f64)>,
    log_y: bool,
) -> anyhow::Result<()> {
    let keep_y = |y: f64| y.is_finite() && (!log_y || y > 0.0);
    let data: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let pts: Vec<(f64, f64)> =
                s.x.iter()
                    .zip(s.y)
                    .map(|(&x, &y)| (x, y))
                    .filter(|&(x, y)| x.is_finite() && keep_y(y))
                    .collect();
            (s.name, decimate(&pts, MAX_LINE_POINTS))
        })
        .collect();
    let band = band.filter(|&(lo, hi)| lo.is_finite() && hi.is_finite());

    let x_range = padded_range(data.iter().flat_map(|(_, p)| p.iter().map(|q| q.0)), 0.0);
    let band_ys = band.into_iter().flat_map(|(lo, hi)| [lo, hi]);
    let ys = data
        .iter()
        .flat_map(|(_, p)| p.iter().map(|q| q.1))
        .chain(band_ys)
        .filter(|&y| keep_y(y));
    let chart = LineChart {
        title,
        x_label,
        y_label,
        x_range,
        data: &data,
        band,
    };
    render(path, (1000, 600), |root| {
        if log_y {
            let (lo, hi) = min_max(ys).unwrap_or((1.0, 10.0));
            let (lo, hi) = if hi > lo {
                (lo, hi)
            } else {
                (lo / 2.0, hi * 2.0)
            };
            let ratio = (hi / lo).powf(0.05);
            chart.draw(root, (lo / ratio..hi * ratio).log_scale())
        } else {
            chart.draw(root, padded_range(ys, 0.05))
        }
    })
}

/// Writes a log-log chart of `series` (an Allan deviation against tau), each with its
/// points marked; non-positive values are skipped.
pub fn log_log(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    let data: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let pts = s.x.iter().zip(s.y).map(|(&x, &y)| (x, y));
            let kept = pts.filter(|&(x, y)| x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0);
            (s.name, kept.collect())
        })
        .collect();
    let xs = data.iter().flat_map(|(_, p)| p.iter().map(|q| q.0));
    let ys = data.iter().flat_map(|(_, p)| p.iter().map(|q| q.1));
    let (x0, x1) = min_max(xs).unwrap_or((0.1, 10.0));
    let (y0, y1) = min_max(ys).unwrap_or((0.1, 10.0));
    render(path, (1000, 600), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 22))
            .margin(12)
            .margin_right(24)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(
                (x0 / 1.5..x1 * 1.5).log_scale(),
                (y0 / 1.5..y1 * 1.5).log_scale(),
            )?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&|v| fmt_tick(*v))
            .y_label_formatter(&|v| fmt_tick(*v))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()?;
        for (k, (name, pts)) in data.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font((FONT, 14))
            .draw()?;
        Ok(())
    })
}

/// Writes a heat map: cell `z[i][j]` (row `i` belongs to `y_values[i]`,
/// column `j` to `x_values[j]`) is coloured on a viridis scale and labelled
/// with its value; a colour bar titled `z_label` sits on the right. Row 0 is
/// at the bottom. When all values are positive and span more than a factor
/// of 30 the colour scale is logarithmic, otherwise linear.
///
/// Non-finite cells are drawn grey and labelled "n/a". Fails if `z` does not
/// have `y_values.len()` rows of `x_values.len()` values.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path: &Path,
    title: &str,
    x_label: &str,
    x_values: &[f64],
    y_label: &str,
    y_values: &[f64],
    z: &[Vec<f64>],
    z_label: &str,
) -> anyhow::Result<()> {
    let (nx, ny) = (x_values.len(), y_values.len());
    if z.len() != ny || z.iter().any(|row| row.len() != nx) {
        bail!(
            "heatmap {}: z must have {ny} rows of {nx} values, got {} rows",
            path.display(),
            z.len()
        );
    }
    let scale = ColourScale::new(z.iter().flatten().copied());

    const TITLE_H: u32 = 44;
    const BAR_W: u32 = 130;
    let width = (130 + 90 * nx as u32).max(500) + BAR_W;
    let height = (TITLE_H + 90 + 50 * ny as u32).max(360);
    render(path, (width, height), |root| {
        let body = titled(root, title, TITLE_H)?;
        let (grid_area, bar_area) = body.split_horizontally(width - BAR_W);
        if nx == 0 || ny == 0 {
            no_data(&grid_area)?;
            return Ok(());
        }

        // Cell (i, j) spans [j, j + 1] x [i, i + 1]; ticks sit at the cell centres.
        let label = |values: &[f64], v: f64| {
            let k = (v - 0.5).round();
            if k >= 0.0 && (v - 0.5 - k).abs() < 1e-6 {
                values
                    .get(k as usize)
                    .map_or(String::new(), |&x| fmt_sig(x, 3))
            } else {
                String::new()
            }
        };
        let label_x = |v: &f64| label(x_values, *v);
        let label_y = |v: &f64| label(y_values, *v);
        let mut chart = ChartBuilder::on(&grid_area)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(TickAxis::cells(nx), TickAxis::cells(ny))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_label_formatter(&label_x)
            .y_label_formatter(&label_y)
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()?;

        let cell_font = if nx > 8 { 11 } else { 14 };
        for (i, row) in z.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let (fill, text, ink) = if v.is_finite() {
                    let c = scale.colour(v);
                    (c, fmt_sig(v, 3), text_colour_on(c))
                } else {
                    (RGBColor(200, 200, 200), "n/a".to_string(), BLACK)
                };
                let (x, y) = (j as f64, i as f64);
                let corners = [(x, y), (x + 1.0, y + 1.0)];
                chart.draw_series([
                    Rectangle::new(corners, fill.filled()),
                    Rectangle::new(corners, WHITE.stroke_width(1)),
                ])?;
                let style = (FONT, cell_font)
                    .into_font()
                    .color(&ink)
                    .pos(Pos::new(HPos::Center, VPos::Center));
                chart.draw_series([Text::new(text, (x + 0.5, y + 0.5), style)])?;
            }
        }

        draw_colour_bar(&bar_area, &scale, z_label)
    })
}

/// A linear axis over `0.0..end` whose ticks are exactly `ticks`.
#[derive(Clone)]
struct TickAxis {
    end: f64,
    ticks: Vec<f64>,
}

impl TickAxis {
    /// `n` unit cells with one tick per cell centre.
    fn cells(n: usize) -> Self {
        Self {
            end: n.max(1) as f64,
            ticks: (0..n).map(|k| k as f64 + 0.5).collect(),
        }
    }
}

impl Ranged for TickAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let span = f64::from(limit.1 - limit.0);
        limit.0 + (value / self.end * span).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        0.0..self.end
    }
}

/// Maps heat-map values to colours: linear, or logarithmic when all values
/// are positive and span more than a factor of [`ColourScale::LOG_RATIO`].
struct ColourScale {
    lo: f64,
    hi: f64,
    log: bool,
}

impl ColourScale {
    /// Max/min ratio above which a positive colour scale becomes logarithmic.
    const LOG_RATIO: f64 = 30.0;

    fn new(values: impl IntoIterator<Item = f64>) -> Self {
        let (lo, hi) = min_max(values).unwrap_or((0.0, 1.0));
        if lo > 0.0 && hi / lo > Self::LOG_RATIO {
            return Self { lo, hi, log: true };
        }
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
            (lo - pad, hi + pad)
        };
        Self { lo, hi, log: false }
    }

    /// Position of `v` on the scale, 0 at `lo` and 1 at `hi`.
    fn fraction(&self, v: f64) -> f64 {
        if self.log {
            (v / self.lo).ln() / (self.hi / self.lo).ln()
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }

    /// The value at position `t` (inverse of [`ColourScale::fraction`]).
    fn value_at(&self, t: f64) -> f64 {
        if self.log {
            self.lo * (self.hi / self.lo).powf(t)
        } else {
            self.lo + (self.hi - self.lo) * t
        }
    }

    fn colour(&self, v: f64) -> RGBColor {
        viridis(self.fraction(v))
    }

    /// Round values inside the scale for the colour bar's axis: a 1-2-5
    /// sequence per decade on a log scale (decades only if that is too
    /// many), else about six evenly spaced round numbers.
    fn ticks(&self) -> Vec<f64> {
        let inside = |v: &f64| *v >= self.lo * (1.0 - 1e-9) && *v <= self.hi * (1.0 + 1e-9);
        if self.log {
            let (e0, e1) = (
                self.lo.log10().floor() as i32,
                self.hi.log10().ceil() as i32,
            );
            let with = |mantissas: &[f64]| -> Vec<f64> {
                (e0..=e1)
                    .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
                    .filter(inside)
                    .collect()
            };
            let fine = with(&[1.0, 2.0, 5.0]);
            if fine.len() <= 12 { fine } else { with(&[1.0]) }
        } else {
            let raw = (self.hi - self.lo) / 6.0;
            let mag = 10f64.powf(raw.log10().floor());
            let step = [1.0, 2.0, 5.0, 10.0]
                .into_iter()
                .map(|m| m * mag)
                .find(|s| *s >= raw)
                .unwrap_or(10.0 * mag);
            let first = (self.lo / step).ceil() as i64;
            let last = (self.hi / step).floor() as i64;
            (first..=last)
                .map(|k| k as f64 * step)
                .map(|v| if v.abs() < step * 1e-9 { 0.0 } else { v })
                .collect()
        }
    }
}

/// Draws the vertical colour bar of a heat map with its axis on the right.
fn draw_colour_bar(
    area: &DrawingArea<SVGBackend, Shift>,
    scale: &ColourScale,
    z_label: &str,
) -> anyhow::Result<()> {
    // The bar's y coordinate is the scale fraction 0..1; ticks are placed at
    // the fractions of round values and labelled with those values.
    let ticks = scale.ticks();
    let axis = TickAxis {
        end: 1.0,
        ticks: ticks.iter().map(|&v| scale.fraction(v)).collect(),
    };
    let label = |t: &f64| {
        ticks
            .iter()
            .find(|&&v| (scale.fraction(v) - t).abs() < 1e-9)
            .map_or_else(|| fmt_tick(scale.value_at(*t)), |&v| fmt_tick(v))
    };
    let mut bar = ChartBuilder::on(area)
        .margin_top(10)
        .margin_bottom(60)
        .margin_right(5)
        .right_y_label_area_size(80)
        .build_cartesian_2d(0.0..1.0, axis)?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_formatter(&label)
        .y_desc(z_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    const STEPS: usize = 64;
    bar.draw_series((0..STEPS).map(|k| {
        let a = k as f64 / STEPS as f64;
        let b = (k + 1) as f64 / STEPS as f64;
        let c = viridis((k as f64 + 0.5) / STEPS as f64);
        Rectangle::new([(0.0, a), (1.0, b)], c.filled())
    }))?;
    bar.draw_series([Rectangle::new(
        [(0.0, 0.0), (1.0, 1.0)],
        BLACK.stroke_width(1),
    )])?;
    Ok(())
}

/// The pieces of a [`lines`] chart that do not depend on the y axis type.
struct LineChart<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    x_range: Range<f64>,
    data: &'a [(&'a str, Vec<(f64, f64)>)],
    band: Option<(f64, f64)>,
}

impl LineChart<'_> {
    /// Draws the chart with the given y axis (linear or logarithmic).
    fn draw<Y>(&self, root: &DrawingArea<SVGBackend, Shift>, y_spec: Y) -> anyhow::Result<()>
    where
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(12)
            .margin_right(24)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(self.x_range.clone(), y_spec)?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .x_labels(10)
            .y_labels(10)
            .x_label_formatter(&|v| fmt_tick(*v))
            .y_label_formatter(&|v| fmt_tick(*v))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()?;

        if let Some((lo, hi)) = self.band {
            let y_range = chart.y_range();
            let clamp = |v: f64| v.clamp(y_range.start, y_range.end);
            let (lo, hi) = (clamp(lo.min(hi)), clamp(hi.max(lo)));
            let (x0, x1) = (self.x_range.start, self.x_range.end);
            let band_colour = RGBColor(120, 120, 120);
            chart.draw_series([Rectangle::new(
                [(x0, lo), (x1, hi)],
                band_colour.mix(0.12).filled(),
            )])?;
            for (k, y) in [lo, hi].into_iter().enumerate() {
                let s = chart.draw_series(DashedLineSeries::new(
                    [(x0, y), (x1, y)],
                    8,
                    5,
                    band_colour.stroke_width(1),
                ))?;
                if k == 0 {
                    s.label(format!("band [{}, {}]", fmt_sig(lo, 3), fmt_sig(hi, 3)))
                        .legend(move |(x, y)| {
                            Rectangle::new(
                                [(x, y - 5), (x + 20, y + 5)],
                                band_colour.mix(0.3).filled(),
                            )
                        });
                }
            }
        }

        for (k, (name, pts)) in self.data.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            let style = colour.stroke_width(2);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), style))?
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
            if pts.len() <= 40 {
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
            }
        }

        if !self.data.is_empty() || self.band.is_some() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()?;
        }
        Ok(())
    }
}

/// Draws one subplot of [`envelope_grid`].
fn draw_envelope_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    time_s: &[f64],
    panel: &EnvelopePanel,
) -> anyhow::Result<()> {
    let err = finite_pairs(time_s, panel.error);
    let sig: Vec<(f64, f64)> = finite_pairs(time_s, panel.sigma3)
        .into_iter()
        .map(|(t, s)| (t, s.abs()))
        .collect();

    let (mut n_in, mut n_all) = (0usize, 0usize);
    for (&e, &s) in panel.error.iter().zip(panel.sigma3) {
        if e.is_finite() && s.is_finite() {
            n_all += 1;
            n_in += usize::from(e.abs() <= s.abs());
        }
    }
    let caption = {
        let unit = if panel.unit.is_empty() {
            String::new()
        } else {
            format!(" [{}]", panel.unit)
        };
        if n_all > 0 {
            let share = 100.0 * n_in as f64 / n_all as f64;
            format!("{}{unit}   in ±3σ: {share:.1} %", panel.name)
        } else {
            format!("{}{unit}", panel.name)
        }
    };

    let x_range = padded_range(err.iter().chain(&sig).map(|p| p.0), 0.0);
    let err_max = err.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
    let sig_ref = quantile(sig.iter().map(|p| p.1).collect(), 0.99).unwrap_or(0.0);
    let lim = match 1.15 * err_max.max(sig_ref) {
        l if l > 0.0 && l.is_finite() => l,
        _ => 1.0,
    };

    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 16))
        .margin(6)
        .margin_right(14)
        .x_label_area_size(34)
        .y_label_area_size(66)
        .build_cartesian_2d(x_range, -lim..lim)?;
    chart
        .configure_mesh()
        .x_labels(6)
        .y_labels(5)
        .x_desc("time [s]")
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 13))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()?;

    let band_colour = RGBColor(31, 119, 180);
    let upper: Vec<(f64, f64)> = decimate(&sig, MAX_LINE_POINTS)
        .into_iter()
        .map(|(t, s)| (t, s.min(lim)))
        .collect();
    if !upper.is_empty() {
        let polygon: Vec<(f64, f64)> = upper
            .iter()
            .copied()
            .chain(upper.iter().rev().map(|&(t, s)| (t, -s)))
            .collect();
        chart.draw_series([Polygon::new(polygon, band_colour.mix(0.18).filled())])?;
        let edge = band_colour.mix(0.7).stroke_width(1);
        chart.draw_series(LineSeries::new(upper.iter().copied(), edge))?;
        chart.draw_series(LineSeries::new(upper.iter().map(|&(t, s)| (t, -s)), edge))?;
    }
    chart.draw_series(LineSeries::new(
        decimate(&err, MAX_LINE_POINTS),
        RGBColor(214, 39, 40).stroke_width(1),
    ))?;
    Ok(())
}

/// Renders into an in-memory SVG and writes it to `path`, attaching the path
/// to any error.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(anyhow::Error::from)
            .and_then(|()| draw(&root))
            .and_then(|()| root.present().map_err(anyhow::Error::from))
            .with_context(|| format!("drawing plot {}", path.display()))?;
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating directory for plot {}", path.display()))?;
    }
    std::fs::write(path, svg).with_context(|| format!("writing plot {}", path.display()))
}

/// Draws a centred title strip of height `h` and returns the area below it.
fn titled<'a>(
    root: &DrawingArea<SVGBackend<'a>, Shift>,
    title: &str,
    h: u32,
) -> anyhow::Result<DrawingArea<SVGBackend<'a>, Shift>> {
    let (top, body) = root.split_vertically(h);
    let (w, th) = top.dim_in_pixel();
    let style = (FONT, 22)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    top.draw(&Text::new(title, (w as i32 / 2, th as i32 / 2), style))?;
    Ok(body)
}

/// Writes "no data" in the middle of `area`.
fn no_data(area: &DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()> {
    let (w, h) = area.dim_in_pixel();
    let style = (FONT, 18)
        .into_font()
        .color(&RGBColor(120, 120, 120))
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw(&Text::new("no data", (w as i32 / 2, h as i32 / 2), style))?;
    Ok(())
}

/// Pairs `x` with `y`, dropping pairs with a non-finite member.
fn finite_pairs(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    x.iter()
        .zip(y)
        .map(|(&a, &b)| (a, b))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect()
}

/// Min/max-preserving decimation: splits `points` into `max_points / 2`
/// consecutive buckets and keeps each bucket's lowest and highest point (in
/// their original order), so peaks survive. Short inputs are returned as is.
fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let n = points.len();
    let buckets = max_points / 2;
    if n <= max_points || buckets == 0 {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let chunk = &points[b * n / buckets..(b + 1) * n / buckets];
        let (mut lo, mut hi) = (0, 0);
        for (k, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = k;
            }
            if p.1 > chunk[hi].1 {
                hi = k;
            }
        }
        out.push(chunk[lo.min(hi)]);
        if lo != hi {
            out.push(chunk[lo.max(hi)]);
        }
    }
    out
}

/// Smallest and largest finite value, if any.
fn min_max(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Range of the finite `values`, widened by `pad` times its width on both
/// sides; a degenerate or empty range is widened to something drawable.
fn padded_range(values: impl IntoIterator<Item = f64>, pad: f64) -> Range<f64> {
    match min_max(values) {
        None => 0.0..1.0,
        Some((lo, hi)) if hi > lo => {
            let d = (hi - lo) * pad;
            lo - d..hi + d
        }
        Some((v, _)) => {
            let d = if v == 0.0 { 1.0 } else { v.abs() * 0.1 };
            v - d..v + d
        }
    }
}

/// The `q` quantile (0..=1, nearest rank) of `values`.
fn quantile(mut values: Vec<f64>, q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let k = ((values.len() - 1) as f64 * q).round() as usize;
    Some(values[k.min(values.len() - 1)])
}

/// Formats an axis tick: plain decimals for moderate magnitudes, otherwise
/// scientific notation, without trailing zeros.
fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".to_string()
    } else if !(1e-3..1e5).contains(&a) {
        fmt_sci(v, 2)
    } else {
        trim_zeros(format!("{v:.4}"))
    }
}

/// Formats `v` with `digits` significant digits.
fn fmt_sig(v: f64, digits: usize) -> String {
    let a = v.abs();
    if a == 0.0 || !a.is_finite() {
        return format!("{v}");
    }
    let exp = a.log10().floor() as i32;
    if !(-3..5).contains(&exp) {
        return fmt_sci(v, digits.saturating_sub(1));
    }
    let decimals = (digits as i32 - 1 - exp).max(0) as usize;
    trim_zeros(format!("{v:.decimals$}"))
}

/// Scientific notation with up to `decimals` mantissa decimals, e.g. `1.5e-5`.
fn fmt_sci(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$e}");
    match s.split_once('e') {
        Some((mantissa, exp)) => format!("{}e{exp}", trim_zeros(mantissa.to_string())),
        None => s,
    }
}

/// Removes trailing zeros (and a trailing decimal point) after a decimal point.
fn trim_zeros(s: String) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Viridis colour map, `t` in 0..=1 (clamped), by linear interpolation
/// between nine anchor colours.
fn viridis(t: f64) -> RGBColor {
    const ANCHORS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (ANCHORS.len() - 1) as f64;
    let k = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - k as f64;
    let lerp = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (ANCHORS[k], ANCHORS[k + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// Black or white, whichever reads better on `bg`.
fn text_colour_on(bg: RGBColor) -> RGBColor {
    let luma = 0.299 * bg.0 as f64 + 0.587 * bg.1 as f64 + 0.114 * bg.2 as f64;
    if luma > 140.0 { BLACK } else { WHITE }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A fresh, uniquely named directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            use std::sync::atomic::{AtomicUsize, Ordering};
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            let dir = std::env::temp_dir().join(format!(
                "dimu-plot-{tag}-{}-{nanos}-{}",
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::Relaxed)
            ));
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn check_svg(path: &Path, title: &str) -> String {
        let svg = std::fs::read_to_string(path).unwrap();
        assert!(
            svg.starts_with("<svg") || svg.starts_with("<?xml"),
            "not an SVG: {}",
            &svg[..svg.len().min(80)]
        );
        assert!(svg.contains(title), "title {title:?} missing");
        assert!(svg.trim_end().ends_with("</svg>"));
        svg
    }

    #[test]
    fn envelope_grid_writes_svg() {
        let dir = TempDir::new("env");
        let n = 50_000;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.002).collect();
        let names: Vec<String> = (0..25)
            .map(|k| format!("gyro{} bias {}", k / 3, ["x", "y", "z"][k % 3]))
            .collect();
        let data: Vec<(Vec<f64>, Vec<f64>)> = (0..25)
            .map(|p| {
                let sig: Vec<f64> = t
                    .iter()
                    .map(|&ti| 3e-4 * (1.0 + 20.0 * (-ti / 5.0).exp()))
                    .collect();
                let err: Vec<f64> = t
                    .iter()
                    .zip(&sig)
                    .enumerate()
                    .map(|(k, (&ti, &s))| {
                        if k == 100 {
                            f64::NAN
                        } else {
                            0.3 * s * (ti * (1.0 + p as f64 * 0.1)).sin()
                                + if k % 7919 == 0 { s } else { 0.0 }
                        }
                    })
                    .collect();
                (err, sig)
            })
            .collect();
        let panels: Vec<EnvelopePanel> = names
            .iter()
            .zip(&data)
            .map(|(name, (err, sig))| EnvelopePanel {
                name,
                unit: "rad/s",
                error: err,
                sigma3: sig,
            })
            .collect();
        let path = dir.0.join("envelope.svg");
        envelope_grid(&path, "Gyro bias errors", &t, &panels).unwrap();
        let svg = check_svg(&path, "Gyro bias errors");
        assert!(svg.contains("gyro8 bias x"));
        // 25 panels, each with at most 4 decimated lines/polygon: keep the file small.
        assert!(svg.len() < 4_000_000, "svg is {} bytes", svg.len());

        let empty = dir.0.join("sub/empty.svg");
        envelope_grid(&empty, "Nothing", &[], &[]).unwrap();
        check_svg(&empty, "Nothing");
    }

    #[test]
    fn lines_writes_svg_linear_and_log() {
        let dir = TempDir::new("lines");
        let x: Vec<f64> = (0..5000).map(|k| k as f64 * 0.01).collect();
        let nees: Vec<f64> = x.iter().map(|&t| 3.0 + (t * 0.7).sin()).collect();
        let mut nis: Vec<f64> = x.iter().map(|&t| 3.0 + 1.5 * (t * 1.3).cos()).collect();
        nis[10] = f64::NAN;
        let series = [
            Series {
                name: "NEES",
                x: &x,
                y: &nees,
            },
            Series {
                name: "NIS",
                x: &x,
                y: &nis,
            },
        ];
        let path = dir.0.join("nees.svg");
        lines(
            &path,
            "NEES & NIS",
            "time [s]",
            "value",
            &series,
            Some((2.2, 4.1)),
            false,
        )
        .unwrap();
        let svg = check_svg(&path, "NEES &amp; NIS");
        assert!(svg.contains("NEES") && svg.contains("NIS"));

        let p = [50.0, 90.0, 99.0, 99.9, 99.99];
        let lat = [12e-6, 20e-6, 45e-6, 120e-6, 0.0];
        let path = dir.0.join("latency.svg");
        let series = [Series {
            name: "filter",
            x: &p,
            y: &lat,
        }];
        lines(
            &path,
            "Latency percentiles",
            "percentile",
            "latency [s]",
            &series,
            None,
            true,
        )
        .unwrap();
        check_svg(&path, "Latency percentiles");

        let path = dir.0.join("empty.svg");
        lines(&path, "Empty lines", "x", "y", &[], None, true).unwrap();
        check_svg(&path, "Empty lines");
    }

    #[test]
    fn heatmap_writes_svg() {
        let dir = TempDir::new("heat");
        let gyro: [f64; 4] = [1e-4, 3e-4, 1e-3, 3e-3];
        let enc: [f64; 3] = [1e-5, 1e-4, 1e-3];
        let z: Vec<Vec<f64>> = enc
            .iter()
            .map(|&e| gyro.iter().map(|&g| (g * g + e * e).sqrt() * 0.1).collect())
            .collect();
        let mut z = z;
        z[1][2] = f64::NAN;
        let path = dir.0.join("heat.svg");
        heatmap(
            &path,
            "Bias sigma grid",
            "gyro noise",
            &gyro,
            "encoder noise",
            &enc,
            &z,
            "sigma [rad/s]",
        )
        .unwrap();
        let svg = check_svg(&path, "Bias sigma grid");
        assert!(svg.contains("n/a"));

        let bad = heatmap(
            &dir.0.join("bad.svg"),
            "Bad",
            "x",
            &gyro,
            "y",
            &enc,
            &z[..1],
            "z",
        );
        let msg = format!("{:#}", bad.unwrap_err());
        assert!(msg.contains("bad.svg"), "{msg}");
    }

    #[test]
    fn heatmap_single_cell_and_colour_scales() {
        let dir = TempDir::new("heat1");
        let path = dir.0.join("one.svg");
        heatmap(
            &path,
            "Single cell",
            "x",
            &[1.0],
            "y",
            &[2.0],
            &[vec![5.0]],
            "z",
        )
        .unwrap();
        check_svg(&path, "Single cell");

        let log = ColourScale::new([1e-5, 2e-3]);
        assert!(log.log);
        assert_eq!(log.ticks().first().copied(), Some(1e-5));
        assert!((log.fraction(2e-3) - 1.0).abs() < 1e-12);
        let lin = ColourScale::new([0.0, 1.0, f64::NAN]);
        assert!(!lin.log);
        let labels: Vec<String> = lin.ticks().into_iter().map(fmt_tick).collect();
        assert_eq!(labels, ["0", "0.2", "0.4", "0.6", "0.8", "1"]);
        assert!((lin.value_at(lin.fraction(0.3)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn write_error_names_path() {
        let dir = TempDir::new("err");
        let blocker = dir.0.join("file");
        std::fs::write(&blocker, "x").unwrap();
        let path = blocker.join("plot.svg");
        let err = lines(&path, "T", "x", "y", &[], None, false).unwrap_err();
        assert!(format!("{err:#}").contains("plot.svg"));
    }

    #[test]
    fn decimation_keeps_extremes_and_bounds_length() {
        let pts: Vec<(f64, f64)> = (0..50_000)
            .map(|k| {
                (
                    k as f64,
                    if k == 31_337 {
                        100.0
                    } else if k == 777 {
                        -50.0
                    } else {
                        (k as f64).sin()
                    },
                )
            })
            .collect();
        let d = decimate(&pts, MAX_LINE_POINTS);
        assert!(d.len() <= MAX_LINE_POINTS);
        assert!(d.contains(&(31_337.0, 100.0)));
        assert!(d.contains(&(777.0, -50.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        let short = &pts[..100];
        assert_eq!(decimate(short, MAX_LINE_POINTS), short);
    }

    #[test]
    fn number_formatting() {
        assert_eq!(fmt_tick(0.0), "0");
        assert_eq!(fmt_tick(2.5), "2.5");
        assert_eq!(fmt_tick(1.5e-5), "1.5e-5");
        assert_eq!(fmt_sig(0.012345, 3), "0.0123");
        assert_eq!(fmt_sig(123456.0, 3), "1.23e5");
        assert_eq!(fmt_sig(3.0, 3), "3");
    }
}

/// One bar of a [`timeline`] panel: series `series` busy on row `row` from `x0` to `x1`.
#[derive(Debug, Clone, Copy)]
pub struct TimelineBar {
    pub row: usize,
    pub x0: f64,
    pub x1: f64,
    /// Index into the series names (its colour and legend entry).
    pub series: usize,
    /// Drawn thin and light: a waiting span (a wake-up's lateness), not work.
    pub thin: bool,
}

/// One panel of [`timeline`]: rows (e.g. cores) of bars on a common x axis, with a vertical
/// marker (e.g. the deadline).
#[derive(Debug, Clone)]
pub struct TimelinePanel {
    pub caption: String,
    pub rows: Vec<String>,
    pub bars: Vec<TimelineBar>,
    pub marker_x: f64,
    pub x_range: Range<f64>,
}

/// Writes stacked timeline panels (one per entry of `panels`), bars coloured by series.
pub fn timeline(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[&str],
    panels: &[TimelinePanel],
) -> anyhow::Result<()> {
    const W: u32 = 1000;
    const PANEL_H: u32 = 190;
    const TITLE_H: u32 = 44;
    let n = panels.len().max(1);
    render(path, (W, TITLE_H + PANEL_H * n as u32), |root| {
        let body = titled(root, title, TITLE_H)?;
        if panels.is_empty() {
            no_data(&body)?;
            return Ok(());
        }
        for (panel, area) in panels.iter().zip(body.split_evenly((n, 1)).iter()) {
            let rows = panel.rows.len().max(1) as f64;
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.caption, (FONT, 15))
                .margin(6)
                .x_label_area_size(30)
                .y_label_area_size(70)
                .build_cartesian_2d(panel.x_range.clone(), 0.0..rows)?;
            let row_names = panel.rows.clone();
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_labels(panel.rows.len() * 2 + 1)
                .y_label_formatter(&|y: &f64| {
                    let i = y.floor() as usize;
                    let centred = (y - y.floor() - 0.5).abs() < 0.01;
                    match row_names.get(i) {
                        Some(name) if centred => name.clone(),
                        _ => String::new(),
                    }
                })
                .label_style((FONT, 12))
                .draw()?;
            let (lo, hi) = (panel.x_range.start, panel.x_range.end);
            for (s, name) in series.iter().enumerate() {
                let colour = PALETTE[s % PALETTE.len()];
                let bars: Vec<Rectangle<(f64, f64)>> = panel
                    .bars
                    .iter()
                    .filter(|b| b.series == s && b.x1 >= lo && b.x0 <= hi)
                    .map(|b| {
                        let y = b.row as f64;
                        let (y0, y1, style) = if b.thin {
                            (y + 0.62, y + 0.78, colour.mix(0.35).filled())
                        } else {
                            (y + 0.2, y + 0.58, colour.filled())
                        };
                        Rectangle::new([(b.x0.max(lo), y0), (b.x1.min(hi), y1)], style)
                    })
                    .collect();
                chart.draw_series(bars)?.label(*name).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
                });
            }
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(panel.marker_x, 0.0), (panel.marker_x, rows)],
                RED.stroke_width(2),
            )))?;
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FONT, 11))
                .draw()?;
        }
        Ok(())
    })
}
