//! Report figures as PNG: line panels (mean ± std bands, published reference points, optional
//! log y) and scatter panels (point clouds with 1-std ellipses and mean vectors as arrows).
//! Drawn headless with plotters into memory at 2× size and box-downsampled, because the bitmap
//! backend does not antialias lines; the bundled DejaVu font makes the output machine-independent.

use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use image::codecs::png::PngEncoder;
use image::{ColorType, ImageEncoder};
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::{Error, Result};
use crate::report::atomic::write_file;
use crate::report::stats::Ellipse;

pub mod bars;
mod scatter;
pub use scatter::scatter_figure;

/// Width and height of one line panel in the final image, in pixels.
pub const LINE_PANEL_SIZE: (u32, u32) = (800, 550);
/// Width and height of one scatter panel in the final image, in pixels.
pub const SCATTER_PANEL_SIZE: (u32, u32) = (700, 620);
/// Height of the figure title band above the panels.
pub const TITLE_HEIGHT: u32 = 50;

/// Supersampling factor: everything is drawn this many times larger, then averaged down.
const SS: i32 = 2;

/// Colour-blind-friendly categorical palette (matplotlib's tab10); indices wrap around.
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

/// The palette colour `i` (wrapping).
pub fn palette(i: usize) -> (u8, u8, u8) {
    PALETTE[i % PALETTE.len()]
}

fn color(i: usize) -> RGBColor {
    let (r, g, b) = palette(i);
    RGBColor(r, g, b)
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesStyle {
    Line,
    Markers,
    LineAndMarkers,
}

/// One curve of a line panel.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// A shaded band around `y` (e.g. the spread over seeds); same length as `y`.
    pub band: Option<Band>,
    pub style: SeriesStyle,
    /// Palette index, see [`palette`].
    pub color: usize,
}

/// The shaded band of a [`Series`], one value per point.
#[derive(Debug, Clone, PartialEq)]
pub enum Band {
    /// `y ± w` (e.g. mean ± std over seeds).
    PlusMinus(Vec<f64>),
    /// `y ×/÷ f` with a factor `f >= 1` (geometric mean ×/÷ geometric std): the band of a
    /// magnitude on a log axis, which never reaches zero.
    TimesDivide(Vec<f64>),
}

impl Band {
    fn values(&self) -> &[f64] {
        match self {
            Band::PlusMinus(v) | Band::TimesDivide(v) => v,
        }
    }

    /// The band's lower and upper edge at point `i` of a series whose value there is `y`.
    fn edges(&self, y: f64, i: usize) -> (f64, f64) {
        match self {
            Band::PlusMinus(w) => (y - w[i].abs(), y + w[i].abs()),
            Band::TimesDivide(f) => {
                let f = f[i].abs().max(1.0);
                (y / f, y * f)
            }
        }
    }
}

/// One panel of [`line_figure`]. Ranges are chosen from the data when `None`.
#[derive(Debug, Clone)]
pub struct LinePanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_y: bool,
    pub y_range: Option<(f64, f64)>,
    pub x_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
}

/// One point cloud of a scatter panel.
#[derive(Debug, Clone)]
pub struct ScatterGroup {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// A vector drawn as an arrow from the group's mean point (e.g. the mean gradient).
    pub arrow: Option<(f64, f64)>,
    /// Palette index, see [`palette`].
    pub color: usize,
}

/// One panel of [`scatter_figure`].
#[derive(Debug, Clone)]
pub struct ScatterPanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub groups: Vec<ScatterGroup>,
}

/// Pixel size of a [`line_figure`] with `n_panels` panels (an empty list draws one blank panel).
pub fn line_figure_size(n_panels: usize) -> (u32, u32) {
    let n = n_panels.max(1) as u32;
    (n * LINE_PANEL_SIZE.0, TITLE_HEIGHT + LINE_PANEL_SIZE.1)
}

/// Pixel size of a [`scatter_figure`] with `n_panels` panels in `cols` columns.
pub fn scatter_figure_size(n_panels: usize, cols: usize) -> (u32, u32) {
    let (rows, cols) = grid(n_panels, cols);
    (
        cols as u32 * SCATTER_PANEL_SIZE.0,
        TITLE_HEIGHT + rows as u32 * SCATTER_PANEL_SIZE.1,
    )
}

fn grid(n_panels: usize, cols: usize) -> (usize, usize) {
    let n = n_panels.max(1);
    let cols = cols.clamp(1, n);
    (n.div_ceil(cols), cols)
}

/// Side-by-side line panels under a common title, written to `path` as PNG.
pub fn line_figure(path: impl AsRef<Path>, title: &str, panels: &[LinePanel]) -> Result<()> {
    line_figure_grid(path, title, panels, panels.len())
}

/// Pixel size of a [`line_figure_grid`] with `n_panels` panels in `cols` columns.
pub fn line_grid_size(n_panels: usize, cols: usize) -> (u32, u32) {
    let (rows, cols) = grid(n_panels, cols);
    (
        cols as u32 * LINE_PANEL_SIZE.0,
        TITLE_HEIGHT + rows as u32 * LINE_PANEL_SIZE.1,
    )
}

/// Line panels in a grid of `cols` columns (row by row) under a common title, as PNG.
pub fn line_figure_grid(
    path: impl AsRef<Path>,
    title: &str,
    panels: &[LinePanel],
    cols: usize,
) -> Result<()> {
    for p in panels {
        for s in &p.series {
            check_series(s)?;
        }
    }
    let (rows, cols) = grid(panels.len(), cols);
    render(path.as_ref(), line_grid_size(panels.len(), cols), |root| {
        let body = draw_title(root, title)?;
        if panels.is_empty() {
            return draw_no_data(&body, "");
        }
        let cells = body.split_evenly((rows, cols));
        for (p, cell) in panels.iter().zip(&cells) {
            draw_line_panel(root, cell, p)?;
        }
        Ok(())
    })
}

// ---------------------------------------------------------------------------------------------
// Canvas, fonts, text

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A point in data coordinates.
type Pt = (f64, f64);

/// Final-image pixels to drawing pixels.
fn px(v: i32) -> i32 {
    v * SS
}

fn pxf(v: f64) -> i32 {
    (v * SS as f64).round() as i32
}

fn perr<E: std::fmt::Display>(e: E) -> Error {
    Error::Plot(e.to_string())
}

/// plotters' `ab_glyph` backend reads no system fonts; register the bundled ones once.
fn register_fonts() -> Result<()> {
    static FONTS: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let reg = |style, bytes| {
                plotters::style::register_font("sans-serif", style, bytes)
                    .map_err(|_| "bundled DejaVu font rejected".to_string())
            };
            reg(FontStyle::Normal, dejavu::sans::regular())?;
            reg(FontStyle::Bold, dejavu::sans::bold())
        })
        .clone()
        .map_err(Error::Plot)
}

fn font(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::SansSerif, size * SS as f64, FontStyle::Normal)
}

fn bold(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::SansSerif, size * SS as f64, FontStyle::Bold)
}

/// `make(size)` at the largest size from `size` down to 60 % of it whose text fits `max_w`.
fn fitted(
    area: &Area,
    text: &str,
    max_w: i32,
    size: f64,
    make: fn(f64) -> FontDesc<'static>,
) -> FontDesc<'static> {
    let mut s = size;
    while s > size * 0.6 {
        match area.estimate_text_size(text, &make(s).into_text_style(area)) {
            Ok((w, _)) if (w as i32) <= max_w => break,
            Err(_) => break,
            _ => s -= 1.0,
        }
    }
    make(s)
}

/// Draw the whole image with `draw`, downsample, PNG-encode and write atomically.
fn render(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> Result<()>) -> Result<()> {
    register_fonts()?;
    let (w, h) = (size.0 * SS as u32, size.1 * SS as u32);
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        draw(&root)?;
        root.present().map_err(perr)?;
    }
    let small = downsample(&buf, w as usize, h as usize, SS as usize);
    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(&small, size.0, size.1, ColorType::Rgb8)
        .map_err(perr)?;
    write_file(path, &png)
}

/// Average `f`×`f` blocks of an RGB buffer (box filter): cheap, exact antialiasing.
fn downsample(buf: &[u8], w: usize, h: usize, f: usize) -> Vec<u8> {
    let (sw, sh) = (w / f, h / f);
    let n = (f * f) as u32;
    let mut out = vec![0u8; sw * sh * 3];
    for y in 0..sh {
        for x in 0..sw {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..f {
                    let row = (y * f + dy) * w;
                    for dx in 0..f {
                        sum += u32::from(buf[(row + x * f + dx) * 3 + c]);
                    }
                }
                out[(y * sw + x) * 3 + c] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    out
}

/// The figure title, centred in a band at the top; returns the area below it.
fn draw_title<'a>(root: &Area<'a>, title: &str) -> Result<Area<'a>> {
    let (top, body) = root.split_vertically(px(TITLE_HEIGHT as i32));
    let (w, h) = top.dim_in_pixel();
    let f = fitted(&top, title, w as i32 - px(20), 28.0, bold);
    top.draw_text(
        title,
        &f.color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center)),
        (w as i32 / 2, h as i32 / 2 + px(4)),
    )
    .map_err(perr)?;
    Ok(body)
}

/// A panel without anything to plot: its title, a frame, and a "no data" note.
fn draw_no_data(area: &Area, title: &str) -> Result<()> {
    let (w, h) = area.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    let gray = RGBColor(120, 120, 120);
    if !title.is_empty() {
        let f = fitted(area, title, w - px(20), 22.0, font);
        area.draw_text(
            title,
            &f.color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top)),
            (w / 2, px(8)),
        )
        .map_err(perr)?;
    }
    area.draw(&Rectangle::new(
        [(px(30), px(45)), (w - px(30), h - px(30))],
        RGBColor(190, 190, 190).stroke_width(SS as u32),
    ))
    .map_err(perr)?;
    area.draw_text(
        "no data",
        &font(22.0)
            .color(&gray)
            .pos(Pos::new(HPos::Center, VPos::Center)),
        (w / 2, h / 2),
    )
    .map_err(perr)
}

/// Tick label: at most 4 significant digits, scientific outside [1e-3, 1e6). Values within
/// `span * 1e-9` of zero print as "0", hiding float noise such as 5.55e-17 from tick stepping.
fn fmt_tick(v: f64, span: f64) -> String {
    if span > 0.0 && v.abs() < span * 1e-9 {
        return "0".to_string();
    }
    fmt_num(v)
}

/// A number for humans: at most 4 significant digits, trailing zeros dropped.
pub fn fmt_num(v: f64) -> String {
    fn trim(s: &str) -> &str {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.')
        } else {
            s
        }
    }
    if v == 0.0 {
        return "0".to_string();
    }
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-3..1e6).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
        trim(&format!("{v:.decimals$}")).to_string()
    } else {
        let s = format!("{v:.3e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim(m)),
            None => s,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Markers and legends

/// A filled marker of shape `shape` (circle, square, triangle, diamond, inverted triangle)
/// centred at `c` (pixels of `area`), with a dark outline so it stands out from lines and bands.
fn draw_marker(area: &Area, shape: usize, c: (i32, i32), r: f64, col: RGBColor) -> Result<()> {
    let edge = RGBColor(30, 30, 30).stroke_width(SS as u32);
    let at = |dx: f64, dy: f64| (c.0 + pxf(dx * r), c.1 + pxf(dy * r));
    let poly = match shape % 5 {
        0 => {
            let rr = pxf(r);
            area.draw(&Circle::new(c, rr, col.filled())).map_err(perr)?;
            return area.draw(&Circle::new(c, rr, edge)).map_err(perr);
        }
        1 => vec![
            at(-0.85, -0.85),
            at(0.85, -0.85),
            at(0.85, 0.85),
            at(-0.85, 0.85),
        ],
        2 => vec![at(0.0, -1.2), at(1.05, 0.65), at(-1.05, 0.65)],
        3 => vec![at(0.0, -1.25), at(1.0, 0.0), at(0.0, 1.25), at(-1.0, 0.0)],
        _ => vec![at(0.0, 1.2), at(1.05, -0.65), at(-1.05, -0.65)],
    };
    area.draw(&Polygon::new(poly.clone(), col.filled()))
        .map_err(perr)?;
    let mut outline = poly.clone();
    outline.push(poly[0]);
    area.draw(&PathElement::new(outline, edge)).map_err(perr)
}

/// An arrow from `p0` to `p1` in pixels: shaft plus a filled head, with a white halo so it
/// stays visible over dense points.
fn draw_arrow(area: &Area, p0: (i32, i32), p1: (i32, i32), col: RGBColor) -> Result<()> {
    let (dx, dy) = ((p1.0 - p0.0) as f64, (p1.1 - p0.1) as f64);
    let len = dx.hypot(dy);
    if len < 1.0 {
        return Ok(());
    }
    let (ux, uy) = (dx / len, dy / len);
    let head = (px(16) as f64).min(0.6 * len);
    let half = 0.45 * head;
    let base = (p1.0 as f64 - ux * head, p1.1 as f64 - uy * head);
    let b1 = ((base.0 - uy * half) as i32, (base.1 + ux * half) as i32);
    let b2 = ((base.0 + uy * half) as i32, (base.1 - ux * half) as i32);
    // The shaft stops inside the head so its thick end does not poke out beside the tip.
    let shaft_end = (
        (base.0 + ux * head * 0.3) as i32,
        (base.1 + uy * head * 0.3) as i32,
    );
    let halo = WHITE.stroke_width(px(6) as u32);
    area.draw(&PathElement::new(vec![p0, shaft_end], halo))
        .map_err(perr)?;
    area.draw(&PathElement::new(vec![p1, b1, b2, p1], halo))
        .map_err(perr)?;
    area.draw(&PathElement::new(
        vec![p0, shaft_end],
        col.stroke_width(px(3) as u32),
    ))
    .map_err(perr)?;
    area.draw(&Polygon::new(vec![p1, b1, b2], col.filled()))
        .map_err(perr)
}

enum Swatch {
    /// A line sample, optionally over a band patch and with a marker.
    Line {
        col: RGBColor,
        band: bool,
        marker: Option<usize>,
    },
    Marker {
        col: RGBColor,
        shape: usize,
    },
    /// A scatter group: a translucent patch with its mean marker.
    Cloud {
        col: RGBColor,
    },
    Arrow,
}

struct LegendEntry {
    swatch: Swatch,
    text: String,
}

const LEGEND_FONT: f64 = 17.0;
const LEGEND_ROW: i32 = 28;
const LEGEND_PAD: i32 = 8;
const SWATCH_W: i32 = 44;

/// Entries flowed into centred rows of at most `width` pixels; each row lists
/// `(entry index, entry width)`.
fn legend_rows(area: &Area, entries: &[LegendEntry], width: i32) -> Vec<Vec<(usize, i32)>> {
    let f = font(LEGEND_FONT).into_text_style(area);
    let sep = px(28);
    let mut rows: Vec<Vec<(usize, i32)>> = Vec::new();
    let mut used = 0;
    for (i, e) in entries.iter().enumerate() {
        let tw = area
            .estimate_text_size(&e.text, &f)
            .map_or(e.text.len() as i32 * px(9), |(w, _)| w as i32);
        let ew = px(SWATCH_W) + px(8) + tw;
        match rows.last_mut() {
            Some(row) if used + sep + ew <= width => {
                row.push((i, ew));
                used += sep + ew;
            }
            _ => {
                rows.push(vec![(i, ew)]);
                used = ew;
            }
        }
    }
    rows
}

fn legend_height(rows: usize) -> i32 {
    if rows == 0 {
        0
    } else {
        px(LEGEND_ROW) * rows as i32 + px(2 * LEGEND_PAD)
    }
}

fn draw_legend(area: &Area, entries: &[LegendEntry], rows: &[Vec<(usize, i32)>]) -> Result<()> {
    let (w, _) = area.dim_in_pixel();
    let sep = px(28);
    let f = font(LEGEND_FONT);
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(_, ew)| ew).sum::<i32>() + sep * (row.len() as i32 - 1);
        let mut x = (w as i32 - total) / 2;
        let y = px(LEGEND_PAD) + px(LEGEND_ROW) * r as i32 + px(LEGEND_ROW) / 2;
        for &(i, ew) in row {
            let e = &entries[i];
            let (x0, x1) = (x + px(2), x + px(SWATCH_W) - px(2));
            let mid = ((x0 + x1) / 2, y);
            match e.swatch {
                Swatch::Line { col, band, marker } => {
                    if band {
                        area.draw(&Rectangle::new(
                            [(x0, y - px(8)), (x1, y + px(8))],
                            col.mix(0.2).filled(),
                        ))
                        .map_err(perr)?;
                    }
                    area.draw(&PathElement::new(
                        vec![(x0, y), (x1, y)],
                        col.stroke_width(px(3) as u32),
                    ))
                    .map_err(perr)?;
                    if let Some(shape) = marker {
                        draw_marker(area, shape, mid, 5.0, col)?;
                    }
                }
                Swatch::Marker { col, shape } => draw_marker(area, shape, mid, 6.5, col)?,
                Swatch::Cloud { col } => {
                    area.draw(&Rectangle::new(
                        [(x0 + px(4), y - px(9)), (x1 - px(4), y + px(9))],
                        col.mix(0.25).filled(),
                    ))
                    .map_err(perr)?;
                    draw_marker(area, 0, mid, 5.0, col)?;
                }
                Swatch::Arrow => draw_arrow(area, (x0, y), (x1, y), RGBColor(40, 40, 40))?,
            }
            area.draw_text(
                &e.text,
                &f.color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
                (x + px(SWATCH_W) + px(8), y),
            )
            .map_err(perr)?;
            x += ew + sep;
        }
    }
    Ok(())
}

/// Split a panel into chart (top) and legend strip (bottom) and draw the legend.
fn with_legend<'a>(cell: &Area<'a>, entries: &[LegendEntry]) -> Result<Area<'a>> {
    let (w, h) = cell.dim_in_pixel();
    let rows = legend_rows(cell, entries, w as i32 - px(40));
    if rows.is_empty() {
        return Ok(cell.clone());
    }
    let (chart, strip) = cell.split_vertically(h as i32 - legend_height(rows.len()));
    draw_legend(&strip, entries, &rows)?;
    Ok(chart)
}

/// Axis styling shared by all panels: light grid, readable tick labels, thick axis lines.
fn draw_mesh<X, Y>(
    chart: &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, Y>>,
    x_label: &str,
    y_label: &str,
    x_span: f64,
    y_span: f64,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let xf = move |v: &f64| fmt_tick(*v, x_span);
    let yf = move |v: &f64| fmt_tick(*v, y_span);
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(font(16.0))
        .axis_desc_style(font(20.0))
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .x_labels(8)
        .y_labels(8)
        .max_light_lines(4)
        .bold_line_style(RGBColor(210, 210, 210).stroke_width(SS as u32))
        .light_line_style(RGBColor(238, 238, 238).stroke_width(1))
        .axis_style(RGBColor(60, 60, 60).stroke_width(SS as u32))
        .set_all_tick_mark_size(px(6))
        .draw()
        .map_err(perr)
}

/// Values that tick labels on a `lo..hi` axis can take: multiples of a 1-2-5 step somewhat
/// finer than the one plotters picks (so never fewer digits), or 1..9 × powers of ten on a log
/// axis. Used only to size the label area before the chart exists.
fn tick_candidates(lo: f64, hi: f64, log: bool) -> Vec<f64> {
    if log {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        return (a..=b)
            .flat_map(|k| (1..10).map(move |m| m as f64 * 10f64.powi(k)))
            .filter(|v| *v >= lo && *v <= hi)
            .collect();
    }
    let span = hi - lo;
    if span.is_nan() || span <= 0.0 {
        return vec![lo, hi];
    }
    let mut step = 10f64.powf(span.log10().ceil());
    let mut i = 0;
    while span / step < 16.0 {
        step /= [2.0, 2.5, 2.0][i % 3];
        i += 1;
    }
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// Width of the y label area: the widest tick label, tick marks, and the rotated axis title.
fn y_label_area(area: &Area, ticks: &[f64], span: f64, has_title: bool) -> i32 {
    let style = font(16.0).into_text_style(area);
    let widest = ticks
        .iter()
        .map(|&v| {
            let t = fmt_tick(v, span);
            area.estimate_text_size(&t, &style)
                .map_or(t.len() as i32 * px(10), |(w, _)| w as i32)
        })
        .max()
        .unwrap_or(px(30));
    widest + px(if has_title { 46 } else { 18 })
}

fn chart_builder<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
    y_area: i32,
) -> ChartBuilder<'a, 'static, BitMapBackend<'b>> {
    let (w, _) = area.dim_in_pixel();
    let mut b = ChartBuilder::on(area);
    b.caption(title, fitted(area, title, w as i32 - px(30), 22.0, font))
        .margin_top(px(6))
        .margin_right(px(28))
        .margin_left(px(6))
        .margin_bottom(px(4))
        .x_label_area_size(px(62))
        .y_label_area_size(y_area);
    b
}

// ---------------------------------------------------------------------------------------------
// Line panels

fn check_series(s: &Series) -> Result<()> {
    let field = || format!("series `{}`", s.label);
    if s.x.len() != s.y.len() {
        return Err(Error::config(
            field(),
            format!("x has {} values but y has {}", s.x.len(), s.y.len()),
        ));
    }
    if let Some(b) = &s.band {
        let b = b.values();
        if b.len() != s.y.len() {
            return Err(Error::config(
                field(),
                format!("band has {} values but y has {}", b.len(), s.y.len()),
            ));
        }
    }
    Ok(())
}

/// The visible window of a panel, in data units, and the y transform (log10 or identity).
#[derive(Clone, Copy)]
struct Frame {
    x: (f64, f64),
    y: (f64, f64),
    log: bool,
}

impl Frame {
    fn ty(&self, y: f64) -> f64 {
        if self.log {
            y.log10()
        } else {
            y
        }
    }
    fn inv(&self, t: f64) -> f64 {
        if self.log {
            10f64.powf(t)
        } else {
            t
        }
    }
    /// Whether a data point can be drawn at all (log axes cannot show y <= 0).
    fn valid(&self, x: f64, y: f64) -> bool {
        x.is_finite() && y.is_finite() && (!self.log || y > 0.0)
    }
    fn inside(&self, x: f64, y: f64) -> bool {
        self.valid(x, y) && x >= self.x.0 && x <= self.x.1 && y >= self.y.0 && y <= self.y.1
    }
    /// Clip rectangle in (x, transformed y) space.
    fn rect(&self) -> [f64; 4] {
        [self.x.0, self.x.1, self.ty(self.y.0), self.ty(self.y.1)]
    }
}

/// Liang–Barsky: the part of segment a→b inside `r` = [x0, x1, y0, y1], with flags telling
/// whether each end was moved.
fn clip_segment(a: (f64, f64), b: (f64, f64), r: [f64; 4]) -> Option<(Pt, Pt, bool, bool)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - r[0]),
        (dx, r[1] - a.0),
        (-dy, a.1 - r[2]),
        (dy, r[3] - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
    Some((at(t0), at(t1), t0 > 0.0, t1 < 1.0))
}

/// Sutherland–Hodgman: polygon `poly` clipped to rectangle `r` (correct for concave input).
fn clip_polygon(poly: Vec<(f64, f64)>, r: [f64; 4]) -> Vec<(f64, f64)> {
    // Each edge: (is the point inside?, intersection of segment a-b with the edge line).
    type Inside = fn((f64, f64), f64) -> bool;
    let edges: [(Inside, bool, f64); 4] = [
        (|p, v| p.0 >= v, true, r[0]),
        (|p, v| p.0 <= v, true, r[1]),
        (|p, v| p.1 >= v, false, r[2]),
        (|p, v| p.1 <= v, false, r[3]),
    ];
    let mut out = poly;
    for (inside, vertical, v) in edges {
        if out.is_empty() {
            break;
        }
        let input = std::mem::take(&mut out);
        let cross = |a: (f64, f64), b: (f64, f64)| {
            if vertical {
                let t = (v - a.0) / (b.0 - a.0);
                (v, a.1 + t * (b.1 - a.1))
            } else {
                let t = (v - a.1) / (b.1 - a.1);
                (a.0 + t * (b.0 - a.0), v)
            }
        };
        let mut prev = input[input.len() - 1];
        for &cur in &input {
            match (inside(cur, v), inside(prev, v)) {
                (true, true) => out.push(cur),
                (true, false) => {
                    out.push(cross(prev, cur));
                    out.push(cur);
                }
                (false, true) => out.push(cross(prev, cur)),
                (false, false) => {}
            }
            prev = cur;
        }
    }
    out
}

/// Series with more points than this are drawn with thin lines (see `line_chart`).
const DENSE_SERIES: usize = 400;

/// For each series, how many later series of another colour (drawn over it) lie on it: at
/// half or more of its points, a later series has a point at the same x within 0.5 % of the y
/// axis. A later series of the same colour hides nothing (seed-by-seed curves in a grade's
/// colour), and widening under it would only thicken the stroke.
fn covered_by_later(series: &[Series], frame: &Frame) -> Vec<usize> {
    let span = (frame.ty(frame.y.1) - frame.ty(frame.y.0))
        .abs()
        .max(1e-300);
    let points = |s: &Series| -> Vec<(f64, f64)> {
        s.x.iter()
            .zip(&s.y)
            .filter(|(x, y)| x.is_finite() && y.is_finite() && frame.inside(**x, **y))
            .map(|(&x, &y)| (x, frame.ty(y)))
            .collect()
    };
    let pts: Vec<Vec<(f64, f64)>> = series.iter().map(points).collect();
    let covers = |over: &[(f64, f64)], under: &[(f64, f64)]| {
        let hit = under
            .iter()
            .filter(|(x, y)| {
                over.iter()
                    .any(|(ox, oy)| ox == x && (oy - y).abs() <= 0.005 * span)
            })
            .count();
        !under.is_empty() && 2 * hit >= under.len()
    };
    (0..series.len())
        .map(|i| {
            if series[i].x.len() > DENSE_SERIES {
                return 0;
            }
            (i + 1..series.len())
                .filter(|&j| series[j].color != series[i].color && covers(&pts[j], &pts[i]))
                .count()
        })
        .collect()
}

/// The polylines of a series inside the frame: broken at invalid points, clipped at the edges.
/// Also returns isolated points (no valid neighbour), which a pure line would not show.
fn polylines(s: &Series, f: &Frame) -> (Vec<Vec<Pt>>, Vec<Pt>) {
    fn flush(lines: &mut Vec<Vec<(f64, f64)>>, cur: &mut Vec<(f64, f64)>) {
        if cur.len() > 1 {
            lines.push(std::mem::take(cur));
        }
        cur.clear();
    }
    let r = f.rect();
    let n = s.x.len();
    let valid = |i: usize| f.valid(s.x[i], s.y[i]);
    let mut lines = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for i in 0..n.saturating_sub(1) {
        if !(valid(i) && valid(i + 1)) {
            flush(&mut lines, &mut cur);
            continue;
        }
        let a = (s.x[i], f.ty(s.y[i]));
        let b = (s.x[i + 1], f.ty(s.y[i + 1]));
        match clip_segment(a, b, r) {
            Some((ca, cb, moved_a, moved_b)) => {
                if moved_a || cur.is_empty() {
                    flush(&mut lines, &mut cur);
                    cur.push(ca);
                }
                cur.push(cb);
                if moved_b {
                    flush(&mut lines, &mut cur);
                }
            }
            None => flush(&mut lines, &mut cur),
        }
    }
    flush(&mut lines, &mut cur);
    let singles = (0..n)
        .filter(|&i| valid(i) && !(i > 0 && valid(i - 1)) && !(i + 1 < n && valid(i + 1)))
        .filter(|&i| f.inside(s.x[i], s.y[i]))
        .map(|i| (s.x[i], s.y[i]))
        .collect();
    let back = |l: Vec<(f64, f64)>| l.into_iter().map(|(x, t)| (x, f.inv(t))).collect();
    (lines.into_iter().map(back).collect(), singles)
}

/// Band polygons (one per run of points with a finite band), clipped to the frame. On a log
/// axis a lower edge at or below zero is raised to the bottom of the axis.
fn band_polygons(s: &Series, f: &Frame) -> Vec<Vec<(f64, f64)>> {
    let Some(band) = &s.band else {
        return Vec::new();
    };
    let ok = |i: usize| f.valid(s.x[i], s.y[i]) && band.values()[i].is_finite();
    let mut polys = Vec::new();
    let mut i = 0;
    while i < s.x.len() {
        if !ok(i) {
            i += 1;
            continue;
        }
        let start = i;
        while i < s.x.len() && ok(i) {
            i += 1;
        }
        if i - start < 2 {
            continue;
        }
        let edge = |j: usize, sign: f64| {
            let (lo, hi) = band.edges(s.y[j], j);
            let v = if sign > 0.0 { hi } else { lo };
            let v = if f.log && v <= 0.0 { f.y.0 } else { v };
            (s.x[j], f.ty(v))
        };
        let mut poly: Vec<(f64, f64)> = (start..i).map(|j| edge(j, 1.0)).collect();
        poly.extend((start..i).rev().map(|j| edge(j, -1.0)));
        let clipped = clip_polygon(poly, f.rect());
        if clipped.len() >= 3 {
            polys.push(clipped.into_iter().map(|(x, t)| (x, f.inv(t))).collect());
        }
    }
    polys
}

/// `lo..hi` widened by `frac` of its span on each side, or by `flat` (at least 10 % of the
/// value) when the span is zero.
fn padded(lo: f64, hi: f64, frac: f64, flat: f64) -> (f64, f64) {
    if hi > lo {
        let pad = (hi - lo) * frac;
        (lo - pad, hi + pad)
    } else {
        let pad = (lo.abs() * 0.1).max(flat);
        (lo - pad, hi + pad)
    }
}

fn min_max(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    vals.filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((a, b)) => Some((a.min(v), b.max(v))),
        })
}

fn check_range(field: &str, r: (f64, f64)) -> Result<(f64, f64)> {
    if r.0.is_finite() && r.1.is_finite() && r.0 < r.1 {
        Ok(r)
    } else {
        Err(Error::config(
            field,
            format!("range ({}, {}) must be finite and increasing", r.0, r.1),
        ))
    }
}

/// The frame of a line panel, from the explicit ranges or the data; `None` without data.
fn line_frame(p: &LinePanel) -> Result<Option<Frame>> {
    let log = p.log_y;
    let probe = Frame {
        x: (0.0, 0.0),
        y: (0.0, 0.0),
        log,
    };
    let valid_pts = || {
        p.series.iter().flat_map(move |s| {
            (0..s.x.len())
                .filter(move |&i| probe.valid(s.x[i], s.y[i]))
                .map(move |i| (s, i))
        })
    };
    if valid_pts().next().is_none() {
        return Ok(None);
    }
    let x = match p.x_range {
        Some(r) => check_range("x_range", r)?,
        None => {
            let (a, b) = min_max(valid_pts().map(|(s, i)| s.x[i])).unwrap_or((0.0, 1.0));
            padded(a, b, 0.03, 0.5)
        }
    };
    // Every y the panel wants to show: values and band edges (non-positive ones dropped on log).
    let ys = || {
        valid_pts().flat_map(|(s, i)| {
            let (lo, hi) = match &s.band {
                Some(b) if b.values()[i].is_finite() => b.edges(s.y[i], i),
                _ => (s.y[i], s.y[i]),
            };
            [s.y[i], hi, lo]
        })
    };
    let auto_y = || -> (f64, f64) {
        if log {
            let (a, b) = min_max(ys().filter(|&v| v > 0.0).map(f64::log10)).unwrap_or((0.0, 1.0));
            let (mut a, mut b) = padded(a, b, 0.05, 0.5);
            // plotters labels only powers of ten and their multiples: make sure the range
            // contains one, by extending towards the nearer power.
            if b.floor() < a {
                if a - a.floor() <= b.ceil() - b {
                    a = a.floor();
                } else {
                    b = b.ceil();
                }
            }
            (10f64.powf(a), 10f64.powf(b))
        } else {
            let (a, b) = min_max(ys()).unwrap_or((0.0, 1.0));
            padded(a, b, 0.06, 0.5)
        }
    };
    let y = match p.y_range {
        Some(r) => {
            let r = check_range("y_range", r)?;
            if log && r.0 <= 0.0 {
                // A log axis cannot start at or below zero: keep the top, take the data's bottom.
                let lo = auto_y().0.min(r.1 / 10.0);
                (lo, r.1)
            } else {
                r
            }
        }
        None => auto_y(),
    };
    Ok(Some(Frame { x, y, log }))
}

fn draw_line_panel(root: &Area, cell: &Area, p: &LinePanel) -> Result<()> {
    let mut entries = Vec::new();
    let mut shapes = Vec::with_capacity(p.series.len());
    let mut next_shape = 0;
    for s in &p.series {
        let col = color(s.color);
        let shape = match s.style {
            SeriesStyle::Line => None,
            _ => {
                next_shape += 1;
                Some(next_shape - 1)
            }
        };
        shapes.push(shape);
        if s.label.is_empty() {
            continue;
        }
        let swatch = match (s.style, shape) {
            (SeriesStyle::Markers, Some(shape)) => Swatch::Marker { col, shape },
            _ => Swatch::Line {
                col,
                band: s.band.is_some(),
                marker: shape,
            },
        };
        entries.push(LegendEntry {
            swatch,
            text: s.label.clone(),
        });
    }
    let chart_area = with_legend(cell, &entries)?;
    let Some(frame) = line_frame(p)? else {
        return draw_no_data(&chart_area, &p.title);
    };
    if frame.log {
        let spec = (frame.y.0..frame.y.1).log_scale();
        line_chart(root, &chart_area, p, &shapes, frame, spec)
    } else {
        line_chart(root, &chart_area, p, &shapes, frame, frame.y.0..frame.y.1)
    }
}

fn line_chart<Y>(
    root: &Area,
    area: &Area,
    p: &LinePanel,
    shapes: &[Option<usize>],
    frame: Frame,
    y_spec: Y,
) -> Result<()>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let x_spec: Range<f64> = frame.x.0..frame.x.1;
    let y_span = if frame.log {
        0.0
    } else {
        frame.y.1 - frame.y.0
    };
    let ticks = tick_candidates(frame.y.0, frame.y.1, frame.log);
    let y_area = y_label_area(area, &ticks, y_span, !p.y_label.is_empty());
    let mut chart = chart_builder(area, &p.title, y_area)
        .build_cartesian_2d(x_spec, y_spec)
        .map_err(perr)?;
    draw_mesh(
        &mut chart,
        &p.x_label,
        &p.y_label,
        frame.x.1 - frame.x.0,
        y_span,
    )?;
    let plot = chart.plotting_area();
    // Bands first so that every line stays visible on top of every band.
    for s in &p.series {
        for poly in band_polygons(s, &frame) {
            plot.draw(&Polygon::new(poly, color(s.color).mix(0.2).filled()))
                .map_err(perr)?;
        }
    }
    // A series that later ones lie on (e.g. several at exactly 1.0) is drawn wider, with
    // bigger markers, so that it shows around them.
    let under = covered_by_later(&p.series, &frame);
    let widen = |i: usize, v: f64| v + 2.5 * under[i] as f64;
    for (i, s) in p.series.iter().enumerate() {
        if s.style == SeriesStyle::Markers {
            continue;
        }
        let col = color(s.color);
        let (lines, singles) = polylines(s, &frame);
        // A polyline's joins are mitred: on a dense, jagged series (thousands of test points)
        // they spike far beyond the data, so such a series is drawn thin, segment by segment.
        if s.x.len() > DENSE_SERIES {
            for l in lines {
                for seg in l.windows(2) {
                    plot.draw(&PathElement::new(
                        seg.to_vec(),
                        col.stroke_width(px(1) as u32),
                    ))
                    .map_err(perr)?;
                }
            }
        } else {
            for l in lines {
                plot.draw(&PathElement::new(
                    l,
                    col.stroke_width(pxf(widen(i, 3.0)) as u32),
                ))
                .map_err(perr)?;
            }
        }
        for pt in singles {
            root.draw(&Circle::new(chart.backend_coord(&pt), px(3), col.filled()))
                .map_err(perr)?;
        }
    }
    // Markers last, in pixel space on the root so their shapes are not distorted.
    for (i, (s, shape)) in p.series.iter().zip(shapes).enumerate() {
        let Some(shape) = *shape else { continue };
        let r = widen(
            i,
            if s.style == SeriesStyle::Markers {
                6.5
            } else {
                4.5
            },
        );
        for (&x, &y) in s.x.iter().zip(&s.y) {
            if frame.inside(x, y) {
                draw_marker(root, shape, chart.backend_coord(&(x, y)), r, color(s.color))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(x: &[f64], y: &[f64]) -> Series {
        Series {
            label: "s".into(),
            x: x.to_vec(),
            y: y.to_vec(),
            band: None,
            style: SeriesStyle::Line,
            color: 0,
        }
    }

    /// Three series at exactly 1.0 (the first under both others, the second under the third)
    /// and one elsewhere, each of its own colour: only the covered ones are widened; series of
    /// one colour are not.
    #[test]
    fn series_under_later_ones_are_counted() {
        let x = [0.0, 100.0, 200.0];
        let frame = Frame {
            x: (0.0, 200.0),
            y: (0.0, 1.0),
            log: false,
        };
        let coloured = |c: usize, y: &[f64]| Series {
            color: c,
            ..line(&x, y)
        };
        let series = [
            coloured(0, &[1.0, 1.0, 1.0]),
            coloured(1, &[1.0, 1.0, 1.0]),
            coloured(2, &[0.2, 0.1, 0.0]),
            coloured(3, &[1.0, 0.999, 1.0]),
        ];
        assert_eq!(covered_by_later(&series, &frame), vec![2, 1, 0, 0]);
        // Of one colour (seeds of one grade): nothing to show around, so none is widened.
        let same = [line(&x, &[1.0, 1.0, 1.0]), line(&x, &[1.0, 1.0, 1.0])];
        assert_eq!(covered_by_later(&same, &frame), vec![0, 0]);
        // Apart by more than 0.5 % of the axis, or at other epochs: not covered.
        let apart = [
            line(&x, &[0.9, 0.9, 0.9]),
            line(&[50.0, 150.0], &[0.9, 0.9]),
        ];
        let close = [line(&x, &[0.9, 0.9, 0.9]), line(&x, &[0.95, 0.95, 0.95])];
        assert_eq!(covered_by_later(&apart, &frame), vec![0, 0]);
        assert_eq!(covered_by_later(&close, &frame), vec![0, 0]);
    }
}
