//! Stacked horizontal bars: one bar per row (e.g. a setting), split into the shares of a few
//! categories (e.g. the grades of its seeds), each segment labelled with its count.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{color, draw_title, font, perr, px, render, Area};
use crate::error::{Error, Result};

/// One bar: its label and a count per category.
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    pub label: String,
    pub counts: Vec<usize>,
}

/// Height of one bar's row in the final image, in pixels.
const ROW: u32 = 44;

/// Stacked bars of shares (each bar's counts over its total), one row per bar, categories
/// `categories` with palette colours `colors`, as PNG.
pub fn stacked_bars(
    path: impl AsRef<Path>,
    title: &str,
    categories: &[&str],
    colors: &[usize],
    bars: &[Bar],
) -> Result<()> {
    if let Some(b) = bars.iter().find(|b| b.counts.len() != categories.len()) {
        return Err(Error::config(
            format!("bar `{}`", b.label),
            format!(
                "has {} counts for {} categories",
                b.counts.len(),
                categories.len()
            ),
        ));
    }
    let width = 1100u32;
    let height = super::TITLE_HEIGHT + 130 + ROW * bars.len().max(1) as u32;
    render(path.as_ref(), (width, height), |root| {
        let body = draw_title(root, title)?;
        draw_bars(&body, categories, colors, bars)
    })
}

fn draw_bars(area: &Area, categories: &[&str], colors: &[usize], bars: &[Bar]) -> Result<()> {
    let (legend, chart) = area.split_vertically(px(40));
    let mut x = px(20);
    for (i, c) in categories.iter().enumerate() {
        let col = color(colors.get(i).copied().unwrap_or(i));
        legend
            .draw(&Rectangle::new(
                [(x, px(12)), (x + px(22), px(30))],
                col.filled(),
            ))
            .map_err(perr)?;
        legend
            .draw_text(
                c,
                &font(18.0)
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Left, VPos::Center)),
                (x + px(30), px(21)),
            )
            .map_err(perr)?;
        x += px(40) + px(11 * c.len() as i32);
    }
    let label_w = bars
        .iter()
        .map(|b| {
            chart
                .estimate_text_size(&b.label, &font(17.0).into_text_style(&chart))
                .map_or(px(100), |(w, _)| w as i32)
        })
        .max()
        .unwrap_or(px(100))
        + px(20);
    let n = bars.len().max(1);
    let labels: Vec<String> = bars.iter().map(|b| b.label.clone()).collect();
    let mut c = ChartBuilder::on(&chart)
        .margin_right(px(30))
        .margin_left(px(6))
        .margin_bottom(px(4))
        .x_label_area_size(px(50))
        .y_label_area_size(label_w)
        .build_cartesian_2d(0f64..1f64, 0f64..n as f64)
        .map_err(perr)?;
    c.configure_mesh()
        .disable_y_mesh()
        .x_labels(6)
        .x_desc("share of seeds")
        .y_labels(n * 2 + 1)
        .y_label_formatter(&|y: &f64| {
            // Labels sit at the bars' centres (k + 0.5), the first bar on top.
            let k = y - 0.5;
            if (k - k.round()).abs() > 1e-6 || k < 0.0 {
                return String::new();
            }
            labels
                .get(n - 1 - k.round() as usize)
                .cloned()
                .unwrap_or_default()
        })
        .label_style(font(17.0))
        .axis_desc_style(font(18.0))
        .draw()
        .map_err(perr)?;
    for (row, b) in bars.iter().enumerate() {
        let total: usize = b.counts.iter().sum();
        if total == 0 {
            continue;
        }
        let y = (n - 1 - row) as f64;
        let mut left = 0.0;
        for (i, &k) in b.counts.iter().enumerate() {
            if k == 0 {
                continue;
            }
            let right = left + k as f64 / total as f64;
            let col = color(colors.get(i).copied().unwrap_or(i));
            c.draw_series(std::iter::once(Rectangle::new(
                [(left, y + 0.15), (right, y + 0.85)],
                col.filled(),
            )))
            .map_err(perr)?;
            c.draw_series(std::iter::once(Text::new(
                k.to_string(),
                ((left + right) / 2.0, y + 0.5),
                font(17.0)
                    .color(&WHITE)
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            )))
            .map_err(perr)?;
            left = right;
        }
    }
    Ok(())
}
