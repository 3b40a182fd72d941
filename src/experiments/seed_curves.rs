//! Learning curves seed by seed: every seed's greedy test success as its own line, coloured by
//! the seed's final grade. A set of seeds that splits into protocols and failures is bimodal,
//! and a mean over seeds would draw a curve no seed followed, so the reports draw no mean.

use crate::probe::listening::Grade;
use crate::report::{LinePanel, Series, SeriesStyle, Table};

/// One seed's learning curve.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedCurve {
    /// The series' key, as in the report's other CSVs and its run directories' names.
    pub series: String,
    /// The series' name in the figure.
    pub label: String,
    pub seed: u64,
    /// The run's final grade (None: no final evaluation, or a level without a channel).
    pub grade: Option<Grade>,
    /// (epoch, greedy test success); None where the window holds no test.
    pub points: Vec<(f64, Option<f64>)>,
}

/// A flat line drawn in a series' panel: a success bar such as the no-communication floor.
#[derive(Debug, Clone, PartialEq)]
pub struct Level {
    pub label: &'static str,
    pub value: f64,
    /// Palette index.
    pub color: usize,
}

/// The palette colour of a grade in every figure (green, orange, grey; brown for no grade),
/// the learning curves' lines as the robustness charts' bars.
pub fn grade_color(grade: Option<Grade>) -> usize {
    match grade {
        Some(Grade::Full) => 2,
        Some(Grade::Partial) => 1,
        Some(Grade::None) => 7,
        None => 5,
    }
}

/// The palette colour of the exact no-communication floor drawn beside the grades' colours.
pub const FLOOR_COLOR: usize = 9;

/// The grade as the CSV and the legend name it.
pub fn grade_name(grade: Option<Grade>) -> &'static str {
    grade.map_or("not graded", Grade::name)
}

/// `learning_curves.csv`: one row per seed and point, with the seed's final grade.
pub fn seed_curves_table(curves: &[SeedCurve]) -> Table {
    seed_values_table(curves, "test_success")
}

/// One row per seed and point of curves of any statistic, its values in the column `value`.
pub fn seed_values_table(curves: &[SeedCurve], value: &str) -> Table {
    let rows: Vec<(&SeedCurve, f64, Option<f64>)> = curves
        .iter()
        .flat_map(|c| c.points.iter().map(move |&(x, y)| (c, x, y)))
        .collect();
    Table::new()
        .col_str("series", rows.iter().map(|r| r.0.series.clone()).collect())
        .col_u64("seed", rows.iter().map(|r| r.0.seed).collect())
        .col_str(
            "grade",
            rows.iter()
                .map(|r| grade_name(r.0.grade).to_string())
                .collect(),
        )
        .col_f64("epoch", rows.iter().map(|r| r.1).collect())
        .col_opt_f64(value, rows.iter().map(|r| r.2).collect())
}

/// One panel per series (in the order of `curves`), each seed a line in its grade's colour,
/// the series' `levels` as flat lines. The legend names each grade once, with its count of seeds.
pub fn seed_curve_panels(
    curves: &[SeedCurve],
    levels: impl Fn(&str) -> Vec<Level>,
    x_label: &str,
) -> Vec<LinePanel> {
    let mut keys: Vec<&str> = curves.iter().map(|c| c.series.as_str()).collect();
    keys.dedup();
    let rank = |g: Option<Grade>| g.map_or(Grade::ALL.len(), |g| g as usize);
    keys.into_iter()
        .map(|key| {
            // Grade by grade (full first), so that every legend has the same order.
            let mut seeds: Vec<&SeedCurve> = curves.iter().filter(|c| c.series == key).collect();
            seeds.sort_by_key(|c| (rank(c.grade), c.seed));
            let x_max = seeds
                .iter()
                .flat_map(|c| c.points.iter().map(|p| p.0))
                .fold(0.0_f64, f64::max);
            let mut series = Vec::new();
            let mut named = Vec::new();
            for c in &seeds {
                let label = if named.contains(&c.grade) {
                    String::new()
                } else {
                    named.push(c.grade);
                    let n = seeds.iter().filter(|o| o.grade == c.grade).count();
                    format!("{} ({n} of {} seeds)", grade_name(c.grade), seeds.len())
                };
                series.push(Series {
                    label,
                    x: c.points.iter().map(|p| p.0).collect(),
                    y: c.points.iter().map(|p| p.1.unwrap_or(f64::NAN)).collect(),
                    band: None,
                    style: SeriesStyle::Line,
                    color: grade_color(c.grade),
                });
            }
            for b in levels(key) {
                series.push(Series {
                    label: format!("{} {}", b.label, crate::report::sig(b.value)),
                    x: vec![0.0, x_max],
                    y: vec![b.value, b.value],
                    band: None,
                    style: SeriesStyle::Line,
                    color: b.color,
                });
            }
            LinePanel {
                title: format!("{}: per seed", seeds[0].label),
                x_label: x_label.into(),
                y_label: "greedy test success".into(),
                log_y: false,
                y_range: Some((0.0, 1.05)),
                x_range: Some((0.0, x_max.max(1.0))),
                series,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(series: &str, seed: u64, grade: Option<Grade>) -> SeedCurve {
        SeedCurve {
            series: series.into(),
            label: format!("series {series}"),
            seed,
            grade,
            points: vec![
                (10.0, Some(0.5)),
                (20.0, None),
                (30.0, Some(seed as f64 / 10.0)),
            ],
        }
    }

    /// Each seed is its own line in its grade's colour; the legend counts each grade once,
    /// full first; the bars span the panel; no series is a mean over seeds.
    #[test]
    fn panels_draw_every_seed_by_grade_and_no_mean() {
        let curves = [
            curve("a", 1, Some(Grade::None)),
            curve("a", 2, Some(Grade::Full)),
            curve("a", 3, Some(Grade::None)),
            curve("b", 1, None),
        ];
        let bar = |k: &str| {
            (k == "a")
                .then_some(Level {
                    label: "floor",
                    value: 0.4,
                    color: FLOOR_COLOR,
                })
                .into_iter()
                .collect()
        };
        let panels = seed_curve_panels(&curves, bar, "epoch");
        assert_eq!(panels.len(), 2);
        let a = &panels[0];
        assert_eq!(a.title, "series a: per seed");
        let labels: Vec<&str> = a.series.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(
            labels,
            [
                "full (1 of 3 seeds)",
                "none (2 of 3 seeds)",
                "",
                "floor 0.400"
            ]
        );
        let colors: Vec<usize> = a.series.iter().map(|s| s.color).collect();
        assert_eq!(colors, [2, 7, 7, FLOOR_COLOR]);
        // Seed 2 (full), then seeds 1 and 3: their own last points, a gap where no test is.
        let last: Vec<f64> = a.series[..3].iter().map(|s| s.y[2]).collect();
        assert_eq!(last, [0.2, 0.1, 0.3]);
        assert!(a.series[0].y[1].is_nan());
        assert_eq!(a.series[3].x, [0.0, 30.0]);
        assert!(a.series.iter().all(|s| s.band.is_none()));
        let b = &panels[1];
        assert_eq!(b.series.len(), 1);
        assert_eq!(b.series[0].label, "not graded (1 of 1 seeds)");
    }

    #[test]
    fn the_table_has_a_row_per_seed_and_point() {
        let curves = [curve("a", 1, Some(Grade::Partial)), curve("b", 4, None)];
        let t = seed_curves_table(&curves);
        let csv = String::from_utf8(t.to_csv_bytes().unwrap()).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "series,seed,grade,epoch,test_success");
        assert_eq!(lines.len(), 7);
        assert_eq!(lines[1], "a,1,partial,10.0,0.5");
        assert_eq!(lines[2], "a,1,partial,20.0,");
        assert_eq!(lines[6], "b,4,not graded,30.0,0.4");
    }
}
