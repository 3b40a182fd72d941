//! Scatter figures (Figure 4): point clouds with 1-std ellipses and mean vectors as arrows.
//! Every panel of a figure shares its axes and its arrow scale, so that clouds and arrows
//! compare across panels; the scale is stated in each panel's legend.

use plotters::prelude::*;

use super::perr;
use super::{
    chart_builder, color, draw_arrow, draw_marker, draw_mesh, draw_no_data, draw_title, fmt_num,
    grid, min_max, padded, px, pxf, render, scatter_figure_size, tick_candidates, with_legend,
    y_label_area, Area, Ellipse, LegendEntry, Pt, ScatterGroup, ScatterPanel, Swatch,
};
use crate::error::Result;

/// A grid of scatter panels (`cols` per row) under a common title, written to `path` as PNG.
/// All panels share their axis ranges and one arrow scale, chosen so that the longest arrow
/// of the figure spans about a quarter of the axes; the factor is stated in every legend.
pub fn scatter_figure(
    path: impl AsRef<std::path::Path>,
    title: &str,
    panels: &[ScatterPanel],
    cols: usize,
) -> Result<()> {
    let clouds: Vec<Vec<Cloud>> = panels.iter().map(clouds_of).collect();
    let (scale, ranges) = layout(&clouds);
    let (rows, cols) = grid(panels.len(), cols);
    render(
        path.as_ref(),
        scatter_figure_size(panels.len(), cols),
        |root| {
            let body = draw_title(root, title)?;
            if panels.is_empty() {
                return draw_no_data(&body, "");
            }
            let cells = body.split_evenly((rows, cols));
            for ((p, c), cell) in panels.iter().zip(&clouds).zip(cells.iter()) {
                draw_scatter_panel(root, cell, p, c, scale, ranges)?;
            }
            Ok(())
        },
    )
}

/// The arrow scale and the axis ranges every panel shares: one 1-2-5 factor such that the
/// longest arrow of the figure spans about a quarter of the axes, and ranges that hold every
/// point, ellipse and arrow tip of every panel.
fn layout(clouds: &[Vec<Cloud>]) -> (Option<f64>, Option<Ranges>) {
    let all = || clouds.iter().flatten();
    let (bx, by) = extent(all());
    let scale = match (bx, by) {
        (Some(bx), Some(by)) => {
            let sx = if bx.1 > bx.0 { bx.1 - bx.0 } else { 1.0 };
            let sy = if by.1 > by.0 { by.1 - by.0 } else { 1.0 };
            let longest = all()
                .filter(|c| c.mean.is_some())
                .filter_map(|c| c.arrow)
                .map(|a| (a.0 / sx).hypot(a.1 / sy))
                .fold(0.0f64, f64::max);
            (longest > 0.0 && longest.is_finite()).then(|| nice_floor(0.25 / longest))
        }
        _ => None,
    };
    // The shared axes hold every point, ellipse and arrow tip of every panel.
    let tips = all().filter_map(|c| Some(tip(c.mean?, c.arrow?, scale?)));
    let ranges = match (bx, by) {
        (Some(bx), Some(by)) => {
            let tips: Vec<Pt> = tips.collect();
            let (x0, x1) = min_max(tips.iter().map(|t| t.0).chain([bx.0, bx.1])).unwrap_or(bx);
            let (y0, y1) = min_max(tips.iter().map(|t| t.1).chain([by.0, by.1])).unwrap_or(by);
            Some((padded(x0, x1, 0.06, 0.5), padded(y0, y1, 0.06, 0.5)))
        }
        _ => None,
    };
    (scale, ranges)
}

struct Cloud<'a> {
    g: &'a ScatterGroup,
    pts: Vec<(f64, f64)>,
    mean: Option<(f64, f64)>,
    ellipse: Option<Ellipse>,
    arrow: Option<(f64, f64)>,
}

fn clouds_of(p: &ScatterPanel) -> Vec<Cloud<'_>> {
    p.groups
        .iter()
        .map(|g| {
            let pts: Vec<(f64, f64)> = g
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let mean = (!pts.is_empty()).then(|| {
                let n = pts.len() as f64;
                (
                    pts.iter().map(|p| p.0).sum::<f64>() / n,
                    pts.iter().map(|p| p.1).sum::<f64>() / n,
                )
            });
            let ellipse = Ellipse::from_points(&pts);
            let arrow = g
                .arrow
                .filter(|a| a.0.is_finite() && a.1.is_finite() && (a.0 != 0.0 || a.1 != 0.0));
            Cloud {
                g,
                pts,
                mean,
                ellipse,
                arrow,
            }
        })
        .collect()
}

/// The x and y extents of points and ellipses (arrows are scaled against them).
type Extent = (Option<(f64, f64)>, Option<(f64, f64)>);

fn extent<'a, 'b: 'a>(clouds: impl Iterator<Item = &'a Cloud<'b>> + Clone) -> Extent {
    let axis = |i: usize| {
        clouds.clone().flat_map(move |c| {
            let e = c.ellipse.as_ref().map(|e| e.bounds());
            c.pts
                .iter()
                .map(move |p| if i == 0 { p.0 } else { p.1 })
                .chain(e.into_iter().flat_map(
                    move |b| {
                        if i == 0 {
                            [b.0, b.1]
                        } else {
                            [b.2, b.3]
                        }
                    },
                ))
        })
    };
    (min_max(axis(0)), min_max(axis(1)))
}

fn tip(m: Pt, a: Pt, k: f64) -> Pt {
    (m.0 + k * a.0, m.1 + k * a.1)
}

/// Largest 1-2-5 number not above `v` (> 0), so that scale factors read nicely.
fn nice_floor(v: f64) -> f64 {
    let e = v.log10().floor();
    let m = v / 10f64.powf(e);
    let m = if m >= 5.0 {
        5.0
    } else if m >= 2.0 {
        2.0
    } else {
        1.0
    };
    m * 10f64.powf(e)
}

type Ranges = ((f64, f64), (f64, f64));

fn draw_scatter_panel(
    root: &Area,
    cell: &Area,
    p: &ScatterPanel,
    clouds: &[Cloud],
    scale: Option<f64>,
    ranges: Option<Ranges>,
) -> Result<()> {
    let mut entries: Vec<LegendEntry> = clouds
        .iter()
        .filter(|c| !c.g.label.is_empty())
        .map(|c| LegendEntry {
            swatch: Swatch::Cloud {
                col: color(c.g.color),
            },
            text: if c.pts.is_empty() {
                format!("{} (no data)", c.g.label)
            } else {
                format!("{} (n={})", c.g.label, c.pts.len())
            },
        })
        .collect();
    if let Some(k) = scale {
        entries.push(LegendEntry {
            swatch: Swatch::Arrow,
            text: format!("arrow = vector × {} (every panel)", fmt_num(k)),
        });
    }
    let chart_area = with_legend(cell, &entries)?;
    let Some(((x0, x1), (y0, y1))) = ranges.filter(|_| clouds.iter().any(|c| !c.pts.is_empty()))
    else {
        return draw_no_data(&chart_area, &p.title);
    };
    let ticks = tick_candidates(y0, y1, false);
    let y_area = y_label_area(&chart_area, &ticks, y1 - y0, !p.y_label.is_empty());
    let mut chart = chart_builder(&chart_area, &p.title, y_area)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(perr)?;
    draw_mesh(&mut chart, &p.x_label, &p.y_label, x1 - x0, y1 - y0)?;
    let plot = chart.plotting_area();
    for c in clouds {
        let col = color(c.g.color);
        for &pt in &c.pts {
            root.draw(&Circle::new(
                chart.backend_coord(&pt),
                pxf(3.5),
                col.mix(0.35).filled(),
            ))
            .map_err(perr)?;
        }
    }
    for c in clouds {
        let Some(e) = &c.ellipse else { continue };
        let col = color(c.g.color);
        let poly = e.polygon(120);
        plot.draw(&Polygon::new(poly.clone(), col.mix(0.12).filled()))
            .map_err(perr)?;
        let mut outline = poly.clone();
        outline.push(poly[0]);
        plot.draw(&PathElement::new(outline, col.stroke_width(px(2) as u32)))
            .map_err(perr)?;
    }
    for c in clouds {
        if let Some(m) = c.mean {
            draw_marker(root, 0, chart.backend_coord(&m), 6.0, color(c.g.color))?;
        }
    }
    for c in clouds {
        let (Some(m), Some(a), Some(k)) = (c.mean, c.arrow, scale) else {
            continue;
        };
        let col = color(c.g.color);
        // Darker than the points so the arrow reads against its own cloud.
        let dark = RGBColor(
            (col.0 as f64 * 0.6) as u8,
            (col.1 as f64 * 0.6) as u8,
            (col.2 as f64 * 0.6) as u8,
        );
        draw_arrow(
            root,
            chart.backend_coord(&m),
            chart.backend_coord(&tip(m, a, k)),
            dark,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(arrow: (f64, f64), points: Vec<(f64, f64)>) -> ScatterPanel {
        ScatterPanel {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            groups: vec![ScatterGroup {
                label: "g".into(),
                points,
                arrow: Some(arrow),
                color: 0,
            }],
        }
    }

    /// Arrows 10x apart in two panels get one factor, set by the longer one, and both panels
    /// one x and y range holding both clouds.
    #[test]
    fn every_panel_shares_one_arrow_scale_and_one_range() {
        let panels = [
            panel((0.1, 0.0), vec![(0.0, 0.0), (1.0, 1.0), (2.0, 0.0)]),
            panel((1.0, 0.0), vec![(10.0, 5.0), (11.0, 6.0), (12.0, 5.0)]),
        ];
        let clouds: Vec<Vec<Cloud>> = panels.iter().map(clouds_of).collect();
        let (scale, ranges) = layout(&clouds);
        let k = scale.unwrap();
        // The longest arrow (1.0 in x) spans at most a quarter of the shared x extent.
        let ((x0, x1), (y0, y1)) = ranges.unwrap();
        assert!(k * 1.0 <= 0.25 * (x1 - x0) && k > 0.0, "{k} {x0} {x1}");
        assert!(x0 <= 0.0 && x1 >= 12.0 && x1 >= 11.0 + k, "{x0} {x1}");
        assert!(y0 <= 0.0 && y1 >= 6.0, "{y0} {y1}");
        // Alone, the short arrow's panel would have taken a larger factor.
        let (alone, _) = layout(&clouds[..1]);
        assert!(alone.unwrap() > 1.5 * k, "{alone:?} {k}");
    }
}
