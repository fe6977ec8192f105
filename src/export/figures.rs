//! Figures (PNG and SVG) drawn with plotters and an embedded font.
//!
//! A figure is described as data ([`Figure`] → [`Panel`] → [`Series`]) and rendered twice from
//! the same description: a PNG for a quick look and an SVG for papers. Both are rendered in
//! memory and then written atomically, so a failed run never leaves half a figure.
//!
//! Conventions:
//! - Log axes drop points whose coordinate on that axis is ≤ 0 (as matplotlib masks them); a
//!   series that keeps no point at all is an error. Error bars reaching ≤ 0 on a log axis are
//!   cut at the bottom of the axes. NaN and infinities are always an error naming the series.
//! - Automatic ranges cover all data, error bars, reference lines and markers, plus 5 %.
//! - Horizontal reference lines are dashed, vertical ones dotted, both labelled in place.
//! - [`Style::Raster`] draws every point as a small square without outline: fast enough for
//!   spike rasters of 10⁵ spikes (the SVG then holds one `<rect>` per spike).
//! - Colours index the Okabe–Ito palette (distinguishable with colour-vision deficiencies),
//!   cycling after 8.

use crate::error::{Result, SpindleError};
use crate::export::atomic::write_bytes;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// DejaVu Sans, shipped in the crate so that rendering needs no system font library.
static FONT_TTF: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// Registered under plotters' generic family name, so the SVG names a font every viewer has.
const FAMILY: &str = "sans-serif";

/// Okabe & Ito (2008) colour-blind-safe palette, yellow last because it is faint on white, and
/// a mid grey so that nine series (three layers of three rules) stay apart.
pub const PALETTE: [RGBColor; 9] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
    RGBColor(240, 228, 66),  // yellow
    RGBColor(140, 140, 140), // grey
];
const MARKER_RED: RGBColor = RGBColor(200, 0, 0);
const REF_GREY: RGBColor = RGBColor(80, 80, 80);

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Style {
    #[default]
    Line,
    Points,
    LinePoints,
    /// Small filled squares, no legend-sized markers: for spike rasters and dense scatter.
    Raster,
}

/// Where a panel's legend goes (only series with a non-empty label appear in it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Legend {
    #[default]
    UpperRight,
    UpperLeft,
    LowerRight,
    LowerLeft,
    Hidden,
}

/// One data series of a panel.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Legend text; empty keeps the series out of the legend.
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Symmetric error bar half-lengths, one per point, ≥ 0.
    pub y_err: Option<Vec<f64>>,
    pub style: Style,
    /// Index into [`PALETTE`] (cycles).
    pub color: usize,
}

impl Series {
    /// A line series in the first palette colour.
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Series {
            label: label.into(),
            x,
            y,
            ..Default::default()
        }
    }

    pub fn style(mut self, style: Style) -> Self {
        self.style = style;
        self
    }

    pub fn color(mut self, color: usize) -> Self {
        self.color = color;
        self
    }

    pub fn y_err(mut self, y_err: Vec<f64>) -> Self {
        self.y_err = Some(y_err);
        self
    }
}

/// One set of axes.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_log: bool,
    pub y_log: bool,
    pub series: Vec<Series>,
    /// Dashed horizontal reference lines `(y, label)`.
    pub hlines: Vec<(f64, String)>,
    /// Dotted vertical reference lines `(x, label)`.
    pub vlines: Vec<(f64, String)>,
    /// Annotated points `(x, y, label)`, drawn as a red downward triangle over the point
    /// (the paper's red "V").
    pub markers: Vec<(f64, f64, String)>,
    /// Fixed axis ranges in data units; `None` fits the data.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    pub legend: Legend,
}

impl Panel {
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Default::default()
        }
    }
}

/// Panels laid out row by row on a grid with `columns` columns.
#[derive(Debug, Clone)]
pub struct Figure {
    pub panels: Vec<Panel>,
    pub columns: usize,
    pub width_px: u32,
    pub height_px: u32,
}

/// Writes `stem.png` and `stem.svg` (the extensions are appended, so `fig2.cip` gives
/// `fig2.cip.png`) and returns their paths. Nothing is written unless the figure is valid and
/// both images rendered; if the second write fails, the first file is removed again.
///
/// ```
/// use spindle::export::figures::{save, Figure, Panel, Series, Style};
/// let n: Vec<f64> = vec![50.0, 100.0, 200.0, 400.0];
/// let err: Vec<f64> = n.iter().map(|n| 2.0 / n).collect();
/// let mut panel = Panel::new("Readout error", "network size N", "RMS error");
/// panel.x_log = true;
/// panel.y_log = true;
/// panel.series.push(Series::new("spiking", n, err).style(Style::LinePoints));
/// panel.hlines.push((0.01, "1 % of a decoder unit".into()));
/// let fig = Figure { panels: vec![panel], columns: 1, width_px: 640, height_px: 480 };
/// let dir = std::env::temp_dir().join(format!("spindle-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let written = save(&fig, &dir.join("scaling")).unwrap();
/// assert!(written.iter().all(|p| p.exists()));
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn save(fig: &Figure, stem: &Path) -> Result<Vec<PathBuf>> {
    let png_path = with_suffix(stem, ".png");
    let svg_path = with_suffix(stem, ".svg");
    let png = render_png(fig).map_err(|e| retarget(e, &png_path))?;
    let svg = render_svg(fig).map_err(|e| retarget(e, &svg_path))?;
    write_bytes(&png_path, &png)?;
    if let Err(e) = write_bytes(&svg_path, svg.as_bytes()) {
        let _ = std::fs::remove_file(&png_path);
        return Err(e);
    }
    Ok(vec![png_path, svg_path])
}

fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// Rendering errors are reported against the file they were meant for.
fn retarget(e: SpindleError, path: &Path) -> SpindleError {
    match e {
        SpindleError::Io { source, .. } => SpindleError::io(path, source),
        other => other,
    }
}

fn draw_error(e: impl std::fmt::Display) -> SpindleError {
    SpindleError::io(
        "<figure in memory>",
        std::io::Error::other(format!("drawing failed: {e}")),
    )
}

/// Renders `fig` to PNG bytes (RGB, `width_px` × `height_px`).
pub fn render_png(fig: &Figure) -> Result<Vec<u8>> {
    let prepared = prepare(fig)?;
    register_font()?;
    let (w, h) = (fig.width_px, fig.height_px);
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw_figure(&root, fig, &prepared).map_err(draw_error)?;
        root.present().map_err(draw_error)?;
    }
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        &rgb,
        w,
        h,
        image::ColorType::Rgb8,
    )
    .map_err(draw_error)?;
    Ok(png)
}

/// Renders `fig` to an SVG document.
pub fn render_svg(fig: &Figure) -> Result<String> {
    let prepared = prepare(fig)?;
    register_font()?;
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (fig.width_px, fig.height_px)).into_drawing_area();
        draw_figure(&root, fig, &prepared).map_err(draw_error)?;
        root.present().map_err(draw_error)?;
    }
    Ok(svg)
}

fn register_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_TTF).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(draw_error(
            "the embedded DejaVuSans.ttf could not be parsed",
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// Validation and layout in "display space": log10 of the value on a log axis, the value itself
// on a linear one. Plotters then only ever sees linear f64 coordinates with our own ticks.

/// One axis after layout.
#[derive(Debug, Clone)]
struct Axis {
    log: bool,
    lo: f64,
    hi: f64,
    major: Vec<f64>,
    minor: Vec<f64>,
    /// Decimals for linear labels; `None` means scientific notation.
    decimals: Option<usize>,
}

/// Linear mapping of display values with our own ticks: majors for labels and grid, minors
/// (log subdivisions) for the light grid.
impl Ranged for Axis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let frac = (v - self.lo) / (self.hi - self.lo);
        limit.0 + (frac * (limit.1 - limit.0) as f64).round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.clone()
        } else {
            self.major.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

impl Axis {
    fn label(&self, d: f64) -> String {
        if self.log {
            log_tick_label(d)
        } else {
            match self.decimals {
                Some(n) => {
                    let s = format!("{d:.n$}");
                    // Avoid "-0" / "-0.00" at the origin.
                    if s.trim_start_matches('-')
                        .chars()
                        .all(|c| c == '0' || c == '.')
                    {
                        s.trim_start_matches('-').to_string()
                    } else {
                        s
                    }
                }
                None => sci_label(d),
            }
        }
    }
}

/// A series mapped to display space.
struct Mapped {
    points: Vec<(f64, f64)>,
    /// (x, y_low, y_high); y_low is −∞ where a log axis cut it.
    bars: Vec<(f64, f64, f64)>,
}

struct Prepared {
    x: Axis,
    y: Axis,
    series: Vec<Mapped>,
    hlines: Vec<(f64, String)>,
    vlines: Vec<(f64, String)>,
    markers: Vec<(f64, f64, String)>,
}

fn to_display(log: bool, v: f64) -> Option<f64> {
    match log {
        true if v > 0.0 => Some(v.log10()),
        true => None,
        false => Some(v),
    }
}

fn series_name(panel: &Panel, i: usize) -> String {
    let s = &panel.series[i];
    if s.label.is_empty() {
        format!("panel `{}` series #{i}", panel.title)
    } else {
        format!("panel `{}` series `{}`", panel.title, s.label)
    }
}

fn finite_or_err(v: f64, field: impl FnOnce() -> String) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SpindleError::invalid(
            field(),
            v,
            "figure data must be finite",
        ))
    }
}

fn prepare(fig: &Figure) -> Result<Vec<Prepared>> {
    if fig.panels.is_empty() {
        return Err(SpindleError::invalid(
            "figure.panels",
            0,
            "a figure needs a panel",
        ));
    }
    if fig.columns == 0 {
        return Err(SpindleError::invalid(
            "figure.columns",
            0,
            "must be at least 1",
        ));
    }
    let cols = fig.columns.min(fig.panels.len()) as u32;
    let rows = fig.panels.len().div_ceil(fig.columns) as u32;
    for (name, px, cells) in [
        ("figure.width_px", fig.width_px, cols),
        ("figure.height_px", fig.height_px, rows),
    ] {
        if px > 16_384 || px / cells < 120 {
            return Err(SpindleError::invalid(
                name,
                px,
                format!("must allow 120 px per panel ({cells} across) and be ≤ 16384"),
            ));
        }
    }
    fig.panels.iter().map(prepare_panel).collect()
}

fn prepare_panel(panel: &Panel) -> Result<Prepared> {
    let (xl, yl) = (panel.x_log, panel.y_log);
    let mut series = Vec::with_capacity(panel.series.len());
    for (i, s) in panel.series.iter().enumerate() {
        let name = || series_name(panel, i);
        if s.x.len() != s.y.len() {
            return Err(SpindleError::invalid(
                format!("{}.y", name()),
                format!("{} values", s.y.len()),
                format!("x has {} values", s.x.len()),
            ));
        }
        if let Some(e) = &s.y_err {
            if e.len() != s.y.len() {
                return Err(SpindleError::invalid(
                    format!("{}.y_err", name()),
                    format!("{} values", e.len()),
                    format!("y has {} values", s.y.len()),
                ));
            }
        }
        let mut points = Vec::with_capacity(s.x.len());
        let mut bars = Vec::new();
        for k in 0..s.x.len() {
            let (x, y) = (s.x[k], s.y[k]);
            finite_or_err(x, || format!("{}.x[{k}]", name()))?;
            finite_or_err(y, || format!("{}.y[{k}]", name()))?;
            let err = match &s.y_err {
                Some(e) => {
                    finite_or_err(e[k], || format!("{}.y_err[{k}]", name()))?;
                    if e[k] < 0.0 {
                        return Err(SpindleError::invalid(
                            format!("{}.y_err[{k}]", name()),
                            e[k],
                            "error bars must be ≥ 0",
                        ));
                    }
                    Some(e[k])
                }
                None => None,
            };
            let (Some(dx), Some(dy)) = (to_display(xl, x), to_display(yl, y)) else {
                continue; // non-positive on a log axis
            };
            points.push((dx, dy));
            if let Some(e) = err {
                let lo = to_display(yl, y - e).unwrap_or(f64::NEG_INFINITY);
                let hi = to_display(yl, y + e).expect("y + e ≥ y > 0 on a log axis");
                bars.push((dx, lo, hi));
            }
        }
        if points.is_empty() && !s.x.is_empty() {
            return Err(SpindleError::invalid(
                name(),
                format!("{} points", s.x.len()),
                "no point is positive on the log axis",
            ));
        }
        series.push(Mapped { points, bars });
    }

    let mut hlines = Vec::new();
    for (k, (y, label)) in panel.hlines.iter().enumerate() {
        let field = || format!("panel `{}` hlines[{k}]", panel.title);
        finite_or_err(*y, field)?;
        let d = to_display(yl, *y)
            .ok_or_else(|| SpindleError::invalid(field(), y, "must be positive on a log y axis"))?;
        hlines.push((d, label.clone()));
    }
    let mut vlines = Vec::new();
    for (k, (x, label)) in panel.vlines.iter().enumerate() {
        let field = || format!("panel `{}` vlines[{k}]", panel.title);
        finite_or_err(*x, field)?;
        let d = to_display(xl, *x)
            .ok_or_else(|| SpindleError::invalid(field(), x, "must be positive on a log x axis"))?;
        vlines.push((d, label.clone()));
    }
    let mut markers = Vec::new();
    for (k, (x, y, label)) in panel.markers.iter().enumerate() {
        let field = || format!("panel `{}` markers[{k}]", panel.title);
        finite_or_err(*x, field)?;
        finite_or_err(*y, field)?;
        match (to_display(xl, *x), to_display(yl, *y)) {
            (Some(dx), Some(dy)) => markers.push((dx, dy, label.clone())),
            _ => {
                return Err(SpindleError::invalid(
                    field(),
                    format!("({x}, {y})"),
                    "must be positive on a log axis",
                ))
            }
        }
    }

    // Extents in display space over everything that is drawn.
    let mut xs: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .collect();
    xs.extend(vlines.iter().map(|v| v.0));
    xs.extend(markers.iter().map(|m| m.0));
    let mut ys: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .collect();
    for s in &series {
        ys.extend(
            s.bars
                .iter()
                .flat_map(|b| [b.1, b.2])
                .filter(|v| v.is_finite()),
        );
    }
    ys.extend(hlines.iter().map(|h| h.0));
    ys.extend(markers.iter().map(|m| m.1));

    let field = |axis: &str| format!("panel `{}` {axis}_range", panel.title);
    let x = layout_axis(xl, panel.x_range, &xs, &field("x"))?;
    let y = layout_axis(yl, panel.y_range, &ys, &field("y"))?;
    Ok(Prepared {
        x,
        y,
        series,
        hlines,
        vlines,
        markers,
    })
}

fn layout_axis(log: bool, fixed: Option<(f64, f64)>, values: &[f64], field: &str) -> Result<Axis> {
    let (lo, hi) = match fixed {
        Some((a, b)) => {
            let ok = a.is_finite() && b.is_finite() && a < b && (!log || a > 0.0);
            if !ok {
                return Err(SpindleError::invalid(
                    field,
                    format!("({a}, {b})"),
                    if log {
                        "needs 0 < low < high on a log axis"
                    } else {
                        "needs finite low < high"
                    },
                ));
            }
            (to_display(log, a).unwrap(), to_display(log, b).unwrap())
        }
        None => {
            let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !lo.is_finite() {
                (0.0, 1.0) // empty panel
            } else if hi - lo <= 1e-12 * lo.abs().max(1.0) {
                let half = if log { 0.5 } else { 0.5 * lo.abs().max(1.0) };
                (lo - half, hi + half)
            } else {
                let pad = 0.05 * (hi - lo);
                (lo - pad, hi + pad)
            }
        }
    };
    let (major, minor, decimals) = if log {
        let (major, minor) = log_ticks(lo, hi);
        (major, minor, None)
    } else {
        let (major, decimals) = linear_ticks(lo, hi);
        (major, Vec::new(), decimals)
    };
    Ok(Axis {
        log,
        lo,
        hi,
        major,
        minor,
        decimals,
    })
}

/// Step of 1, 2 or 5 × 10^k giving about five to eight ticks over `span`.
fn nice_step(span: f64) -> f64 {
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * 0.999)
        .unwrap_or(10.0 * mag)
}

/// Ticks at multiples of a nice step; decimals for their labels, or `None` for scientific.
fn linear_ticks(lo: f64, hi: f64) -> (Vec<f64>, Option<usize>) {
    let step = nice_step(hi - lo);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let ticks = (first..=last)
        .map(|k| {
            let v = k as f64 * step;
            if v.abs() < 1e-9 * step {
                0.0
            } else {
                v
            }
        })
        .collect();
    let biggest = lo.abs().max(hi.abs());
    let decimals = if !(1e-3..1e5).contains(&biggest) || step < 1e-4 {
        None
    } else {
        Some((-step.log10().floor()).max(0.0) as usize)
    };
    (ticks, decimals)
}

/// Major ticks at decades (thinned when there are many), at 2 and 5 × 10^k when fewer than
/// three decades are shown, or at nice linear steps when that still gives fewer than three; minor ticks
/// at the other integer multiples.
fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    let d0 = lo.ceil() as i64;
    let d1 = hi.floor() as i64;
    let n_decades = (d1 - d0 + 1).max(0);
    let inside = |v: f64| v >= lo - 1e-12 && v <= hi + 1e-12;
    let multiples = |ms: &[f64]| -> Vec<f64> {
        (lo.floor() as i64..=hi.ceil() as i64)
            .flat_map(|d| ms.iter().map(move |m| (m * 10f64.powi(d as i32)).log10()))
            .filter(|v| inside(*v))
            .collect()
    };
    let mut major: Vec<f64> = if n_decades >= 3 {
        let stride = (n_decades as usize).div_ceil(7).max(1);
        (d0..=d1)
            .filter(|d| ((d - d0) as usize).is_multiple_of(stride))
            .map(|d| d as f64)
            .collect()
    } else {
        multiples(&[1.0, 2.0, 5.0])
    };
    if major.len() < 3 {
        // About a decade or less: linear steps in value space read better.
        let (ticks, _) = linear_ticks(10f64.powf(lo), 10f64.powf(hi));
        major = ticks
            .into_iter()
            .filter(|v| *v > 0.0)
            .map(f64::log10)
            .filter(|v| inside(*v))
            .collect();
        return (major, Vec::new());
    }
    let minor = if hi - lo <= 6.0 {
        multiples(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
            .into_iter()
            .filter(|v| !major.iter().any(|m| (m - v).abs() < 1e-9))
            .collect()
    } else {
        Vec::new()
    };
    (major, minor)
}

const SUPERSCRIPT: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];

/// Label for a log-axis tick at display value `d` (= log10 of the value).
fn log_tick_label(d: f64) -> String {
    let v = 10f64.powf(d);
    let exp = d.floor() as i32;
    let exp = if 10f64.powi(exp + 1) <= v * (1.0 + 1e-9) {
        exp + 1
    } else {
        exp
    };
    let mantissa = v / 10f64.powi(exp);
    let integral = (mantissa - mantissa.round()).abs() < 1e-6;
    if (-3..4).contains(&exp) || !integral {
        return trim_decimal(v);
    }
    let digits: String = exp
        .unsigned_abs()
        .to_string()
        .chars()
        .map(|c| SUPERSCRIPT[c.to_digit(10).unwrap() as usize])
        .collect();
    let sign = if exp < 0 { "⁻" } else { "" };
    let m = mantissa.round() as i64;
    if m == 1 {
        format!("10{sign}{digits}")
    } else {
        format!("{m}×10{sign}{digits}")
    }
}

/// Up to four significant digits, trailing zeros trimmed; scientific outside 1e-3 … 1e5.
fn trim_decimal(v: f64) -> String {
    if v != 0.0 && !(1e-3..1e5).contains(&v.abs()) {
        return sci_label(v);
    }
    let decimals = (3 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn sci_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let s = format!("{v:.2e}");
    let (m, e) = s.split_once('e').unwrap();
    let m = m.trim_end_matches('0').trim_end_matches('.');
    format!("{m}e{e}")
}

// ---------------------------------------------------------------------------------------------
// Drawing, generic over the backend so PNG and SVG come from one code path.

type DrawResult<DB> =
    std::result::Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
    prepared: &[Prepared],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let rows = fig.panels.len().div_ceil(fig.columns);
    let cells = root.split_evenly((rows, fig.columns));
    for ((panel, prep), cell) in fig.panels.iter().zip(prepared).zip(&cells) {
        draw_panel(cell, panel, prep)?;
    }
    Ok(())
}

fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size).into_font()).color(&BLACK)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
    p: &Prepared,
) -> DrawResult<DB> {
    let (w, h) = area.dim_in_pixel();
    // Text and strokes grow with the panel, so large print-size figures stay legible.
    let s = (w.min(h) as f64 / 420.0).clamp(0.8, 3.0);
    let px = |v: f64| (v * s).round() as i32;
    let tick_font = font(13.0 * s);
    let desc_font = font(15.0 * s);
    let title_font = font(17.0 * s);

    let mut widest = 0u32;
    for &t in &p.y.major {
        widest = widest.max(area.estimate_text_size(&p.y.label(t), &tick_font)?.0);
    }
    let y_area = widest as i32 + px(15.0 + 12.0);
    let x_area = px(13.0 + 15.0 + 14.0);

    let mut builder = ChartBuilder::on(area);
    builder
        .margin_top(px(8.0))
        .margin_left(px(6.0))
        .margin_bottom(px(6.0))
        .margin_right(px(18.0))
        .x_label_area_size(x_area)
        .y_label_area_size(y_area);
    if !panel.title.is_empty() {
        builder.caption(&panel.title, title_font);
    }
    let mut chart = builder.build_cartesian_2d(p.x.clone(), p.y.clone())?;

    let x_fmt = |v: &f64| p.x.label(*v);
    let y_fmt = |v: &f64| p.y.label(*v);
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(tick_font.clone())
        .axis_desc_style(desc_font)
        .bold_line_style(RGBColor(222, 222, 222).stroke_width(1))
        .light_line_style(RGBColor(242, 242, 242).stroke_width(1))
        .axis_style(BLACK.stroke_width(1))
        .set_all_tick_mark_size(px(4.0))
        .draw()?;

    let xr = (p.x.lo, p.x.hi);
    let yr = (p.y.lo, p.y.hi);
    let inside = |&(x, y): &(f64, f64)| x >= xr.0 && x <= xr.1 && y >= yr.0 && y <= yr.1;
    let mut any_label = false;

    for (series, mapped) in panel.series.iter().zip(&p.series) {
        let color = PALETTE[series.color % PALETTE.len()];
        let line = color.stroke_width(px(1.8).max(1) as u32);
        let dot = px(3.0).max(2);

        // Error bars first, so the points sit on top.
        let bar_style = color.mix(0.8).stroke_width(px(1.2).max(1) as u32);
        let cap = px(3.5);
        for &(x, lo, hi) in &mapped.bars {
            if x < xr.0 || x > xr.1 || hi < yr.0 || lo > yr.1 {
                continue;
            }
            let (blo, bhi) = (lo.max(yr.0), hi.min(yr.1));
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x, blo), (x, bhi)],
                bar_style,
            )))?;
            for (end, clipped) in [(blo, lo < yr.0), (bhi, hi > yr.1)] {
                if !clipped {
                    chart.draw_series(std::iter::once(
                        EmptyElement::at((x, end))
                            + PathElement::new(vec![(-cap, 0), (cap, 0)], bar_style),
                    ))?;
                }
            }
        }

        if matches!(series.style, Style::Line | Style::LinePoints) {
            for run in clip_polyline(&mapped.points, xr, yr) {
                chart.draw_series(LineSeries::new(run, line))?;
            }
        }
        if matches!(series.style, Style::Points | Style::LinePoints) {
            chart.draw_series(
                mapped
                    .points
                    .iter()
                    .filter(|q| inside(q))
                    .map(|&q| Circle::new(q, dot, color.filled())),
            )?;
        }
        if series.style == Style::Raster {
            // Square of `side` pixels centred on the point.
            let side = px(2.0).max(1);
            // Backends fill [a, b) in each direction.
            let (a, b) = (-side / 2, side - side / 2);
            chart.draw_series(mapped.points.iter().filter(|q| inside(q)).map(|&q| {
                EmptyElement::at(q) + Rectangle::new([(a, a), (b, b)], color.filled())
            }))?;
        }

        if !series.label.is_empty() && panel.legend != Legend::Hidden {
            any_label = true;
            let anno = chart.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?;
            anno.label(series.label.as_str());
            let (l, d) = (px(22.0), dot);
            match series.style {
                Style::Line => {
                    anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + l, y)], line));
                }
                Style::Points | Style::Raster => {
                    anno.legend(move |(x, y)| Circle::new((x + l / 2, y), d, color.filled()));
                }
                Style::LinePoints => {
                    anno.legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (l, 0)], line)
                            + Circle::new((l / 2, 0), d, color.filled())
                    });
                }
            }
        }
    }

    let ref_style = REF_GREY.stroke_width(px(1.3).max(1) as u32);
    let ref_font = font(12.0 * s).color(&REF_GREY);
    for (y, label) in &p.hlines {
        if *y < yr.0 || *y > yr.1 {
            continue;
        }
        chart.draw_series(DashedLineSeries::new(
            [(xr.0, *y), (xr.1, *y)],
            px(7.0),
            px(4.0),
            ref_style,
        ))?;
        if !label.is_empty() {
            chart.draw_series(std::iter::once(
                EmptyElement::at((xr.1, *y))
                    + Text::new(
                        label.clone(),
                        (-px(4.0), -px(3.0)),
                        ref_font.pos(Pos::new(HPos::Right, VPos::Bottom)),
                    ),
            ))?;
        }
    }
    for (x, label) in &p.vlines {
        if *x < xr.0 || *x > xr.1 {
            continue;
        }
        chart.draw_series(DashedLineSeries::new(
            [(*x, yr.0), (*x, yr.1)],
            px(2.0),
            px(3.0),
            ref_style,
        ))?;
        if !label.is_empty() {
            chart.draw_series(std::iter::once(
                EmptyElement::at((*x, yr.1))
                    + Text::new(
                        label.clone(),
                        (px(4.0), px(4.0)),
                        ref_font.pos(Pos::new(HPos::Left, VPos::Top)),
                    ),
            ))?;
        }
    }
    let marker_font = font(12.0 * s).color(&MARKER_RED);
    for (x, y, label) in &p.markers {
        if !inside(&(*x, *y)) {
            continue;
        }
        let (half, top, tip) = (px(6.0), px(17.0), px(4.0));
        chart.draw_series(std::iter::once(
            EmptyElement::at((*x, *y))
                + Polygon::new(
                    vec![(-half, -top), (half, -top), (0, -tip)],
                    MARKER_RED.filled(),
                )
                // Label centred above the triangle, clear of the line through the point.
                + Text::new(
                    label.clone(),
                    (0, -top - px(3.0)),
                    marker_font.pos(Pos::new(HPos::Center, VPos::Bottom)),
                ),
        ))?;
    }

    if any_label {
        let position = match panel.legend {
            Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
            Legend::LowerRight => SeriesLabelPosition::LowerRight,
            Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
            _ => SeriesLabelPosition::UpperRight,
        };
        chart
            .configure_series_labels()
            .position(position)
            .margin(px(8.0))
            .legend_area_size(px(30.0))
            .label_font(tick_font)
            .background_style(WHITE.mix(0.88))
            .border_style(RGBColor(160, 160, 160))
            .draw()?;
    }
    Ok(())
}

/// Splits a polyline into the runs visible inside the box (Liang–Barsky clipping per segment),
/// because plotters clamps out-of-range points onto the plotting area's edge, which bends a
/// line instead of cutting it when an axis range is fixed.
fn clip_polyline(pts: &[(f64, f64)], xr: (f64, f64), yr: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    for seg in pts.windows(2) {
        match clip_segment(seg[0], seg[1], xr, yr) {
            Some((a, b)) => {
                if current.last() != Some(&a) {
                    if current.len() > 1 {
                        runs.push(std::mem::take(&mut current));
                    }
                    current = vec![a];
                }
                current.push(b);
            }
            None => {
                if current.len() > 1 {
                    runs.push(std::mem::take(&mut current));
                }
                current.clear();
            }
        }
    }
    if current.len() > 1 {
        runs.push(current);
    }
    runs
}

fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    xr: (f64, f64),
    yr: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - xr.0),
        (dx, xr.1 - a.0),
        (-dy, a.1 - yr.0),
        (dy, yr.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((at(t0), at(t1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_labels_read_as_numbers() {
        assert_eq!(log_tick_label(0.0), "1");
        assert_eq!(log_tick_label(-2.0), "0.01");
        assert_eq!(log_tick_label(3.0), "1000");
        assert_eq!(log_tick_label(-5.0), "10⁻⁵");
        assert_eq!(log_tick_label(6.0), "10⁶");
        assert_eq!(log_tick_label(2f64.log10() - 6.0), "2×10⁻⁶");
        assert_eq!(log_tick_label(5f64.log10() + 1.0), "50");
    }

    #[test]
    fn linear_ticks_are_nice() {
        let (t, d) = linear_ticks(-0.13, 1.07);
        assert_eq!(t, vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]);
        assert_eq!(d, Some(1));
        let axis = Axis {
            log: false,
            lo: -0.13,
            hi: 1.07,
            major: t,
            minor: vec![],
            decimals: d,
        };
        assert_eq!(axis.label(0.6000000000000001), "0.6");
        assert_eq!(axis.label(-1e-17), "0.0");
        assert_eq!(linear_ticks(0.0, 2e6).1, None);
        assert_eq!(sci_label(1.5e6), "1.5e6");
    }

    #[test]
    fn log_ticks_decades_and_subdecades() {
        // Five decades: majors at each decade, minors at 2..9 × 10^k.
        let (major, minor) = log_ticks(-3.1, 1.2);
        assert_eq!(major, vec![-3.0, -2.0, -1.0, 0.0, 1.0]);
        // 8e-4 and 9e-4 below the first decade, then 2..9 × 10^k for k = -3 … 0 (20 > 10^1.2).
        assert_eq!(minor.len(), 2 + 4 * 8);
        assert!((minor[0] - 8e-4f64.log10()).abs() < 1e-12);
        // Under a decade: linear steps, e.g. 2, 3, 4, 5 for [1.8, 5.5].
        let (major, minor) = log_ticks(1.8f64.log10(), 5.5f64.log10());
        let values: Vec<f64> = major.iter().map(|d| 10f64.powf(*d)).collect();
        assert_eq!(values.len(), 4);
        assert!((values[0] - 2.0).abs() < 1e-12 && (values[3] - 5.0).abs() < 1e-12);
        assert!(minor.is_empty());
    }

    #[test]
    fn clipping_keeps_visible_runs() {
        let pts = [(0.0, 0.0), (2.0, 2.0), (4.0, 0.0), (6.0, 0.0)];
        let runs = clip_polyline(&pts, (0.0, 5.0), (0.0, 1.0));
        // Up to y = 1 at x = 1; back in at x = 3, then flat to the x limit.
        assert_eq!(
            runs,
            vec![
                vec![(0.0, 0.0), (1.0, 1.0)],
                vec![(3.0, 1.0), (4.0, 0.0), (5.0, 0.0)]
            ]
        );
        assert!(clip_polyline(&[(0.0, 5.0), (1.0, 6.0)], (0.0, 1.0), (0.0, 1.0)).is_empty());
    }
}
