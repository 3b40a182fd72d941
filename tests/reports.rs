//! The reporting layer end to end: figures decode and are not blank, tables round-trip
//! exactly, report directories are replaced atomically, and the statistics match hand-checked
//! numbers. Set `REPORT_SAMPLES_DIR` to keep the sample figures for viewing.

mod common;

use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};

use dlg_analyze::report::atomic::MARKER;
use dlg_analyze::report::Output;
use dlg_analyze::report::{
    column_f64, line_figure, line_figure_size, mean, mean_std_by_index, read_csv, scatter_figure,
    scatter_figure_size, std, welch_t_test, write_file, Band, Ellipse, LinePanel, ScatterGroup,
    ScatterPanel, Series, SeriesStyle, StagedDir, Table,
};
use dlg_analyze::Error;

/// The kind of output the staging tests write.
const REPORT: Output = Output::Report("test");

/// Deterministic noise for test data (no dependency on the crate's RNG).
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Where a figure goes: the samples directory if requested, else the test's temp dir.
fn figure_path(tmp: &Path, name: &str) -> PathBuf {
    match std::env::var_os("REPORT_SAMPLES_DIR") {
        Some(d) => {
            let d = PathBuf::from(d);
            fs::create_dir_all(&d).unwrap();
            d.join(name)
        }
        None => tmp.join(name),
    }
}

/// The PNG decodes, has the expected size and enough ink and colours to be a real figure.
fn check_png(path: &Path, size: (u32, u32)) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), size, "{}", path.display());
    let total = (size.0 * size.1) as usize;
    let ink = img
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c < 235))
        .count();
    let colours: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(
        ink * 100 > total * 2,
        "{}: only {ink} of {total} pixels are not white",
        path.display()
    );
    assert!(
        colours.len() > 60,
        "{}: only {} distinct colours",
        path.display(),
        colours.len()
    );
}

fn curve(label: &str, color: usize, x: &[f64], y: Vec<f64>, band: Option<Vec<f64>>) -> Series {
    Series {
        label: label.to_string(),
        x: x.to_vec(),
        y,
        band: band.map(Band::PlusMinus),
        style: SeriesStyle::Line,
        color,
    }
}

fn training_panels() -> Vec<LinePanel> {
    let mut rng = Lcg(7);
    let x: Vec<f64> = (0..=60).map(|i| i as f64 * 500.0).collect();
    let sat = |rate: f64, top: f64| -> Vec<f64> {
        x.iter().map(|e| top * (1.0 - (-e / rate).exp())).collect()
    };
    let flat = sat(9000.0, 0.93);
    let hier = sat(4000.0, 0.98);
    let mut flat_noisy: Vec<f64> = flat.iter().map(|v| v + 0.01 * rng.normal()).collect();
    flat_noisy[20] = f64::NAN; // a missing evaluation must only break the line
    let band: Vec<f64> = x
        .iter()
        .map(|e| 0.03 + 0.08 * (-e / 8000.0).exp())
        .collect();
    let paper = Series {
        label: "paper (published)".into(),
        x: vec![5000.0, 10000.0, 20000.0, 30000.0],
        y: vec![0.4, 0.63, 0.85, 0.91],
        band: None,
        style: SeriesStyle::Markers,
        color: 3,
    };
    let ref_pts = Series {
        label: "reference code".into(),
        x: vec![2500.0, 7500.0, 15000.0, 25000.0],
        y: vec![0.5, 0.8, 0.95, 0.97],
        band: None,
        style: SeriesStyle::LineAndMarkers,
        color: 4,
    };
    let success = LinePanel {
        title: "Success rate (DLG, 2 agents)".into(),
        x_label: "episodes".into(),
        y_label: "success rate".into(),
        log_y: false,
        y_range: None,
        x_range: None,
        series: vec![
            curve(
                "flat DIAL (mean ± std, 5 seeds)",
                0,
                &x,
                flat_noisy,
                Some(band.clone()),
            ),
            curve("hierarchical DIAL", 1, &x, hier, Some(band.clone())),
            paper,
            ref_pts,
        ],
    };
    // Gradient norms spanning four decades; the bands reach below zero (clipped on a log axis),
    // and there are a zero, a negative value and a NaN that a log axis cannot show.
    let g1: Vec<f64> = x
        .iter()
        .map(|e| (-e / 7000.0).exp() * (1.0 + 0.2 * rng.normal()).abs())
        .collect();
    let mut g2: Vec<f64> = x.iter().map(|e| 0.3 * (-e / 3500.0).exp() + 1e-4).collect();
    g2[10] = 0.0;
    g2[11] = -1e-3;
    g2[30] = f64::NAN;
    let b1: Vec<f64> = g1.iter().map(|v| v * 1.2).collect();
    let b2: Vec<f64> = g2.iter().map(|v| v * 0.5).collect();
    let grads = LinePanel {
        title: "‖∂L/∂m‖ at the message (log scale)".into(),
        x_label: "episodes".into(),
        y_label: "gradient norm".into(),
        log_y: true,
        y_range: None,
        x_range: None,
        series: vec![
            curve("flat", 0, &x, g1, Some(b1)),
            curve("hierarchical", 1, &x, g2, Some(b2)),
        ],
    };
    vec![success, grads]
}

#[test]
fn line_figure_with_bands_markers_and_log_axis() {
    let tmp = tempfile::tempdir().unwrap();
    let path = figure_path(tmp.path(), "lines.png");
    line_figure(&path, "DIAL on the Dungeon Lever Game", &training_panels()).unwrap();
    check_png(&path, line_figure_size(2));
    assert_eq!(line_figure_size(2), (1600, 600));
}

#[test]
fn line_figure_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a.png"), tmp.path().join("b.png"));
    line_figure(&a, "same", &training_panels()).unwrap();
    line_figure(&b, "same", &training_panels()).unwrap();
    assert_eq!(fs::read(a).unwrap(), fs::read(b).unwrap());
}

#[test]
fn line_figure_survives_degenerate_data() {
    let tmp = tempfile::tempdir().unwrap();
    let x = vec![0.0, 1.0, 2.0, 3.0];
    let panel = |title: &str, log_y: bool, series: Vec<Series>| LinePanel {
        title: title.into(),
        x_label: "x".into(),
        y_label: "y".into(),
        log_y,
        y_range: None,
        x_range: None,
        series,
    };
    let panels = vec![
        panel("no series", false, vec![]),
        panel(
            "only NaN",
            false,
            vec![curve("nan", 0, &x, vec![f64::NAN; 4], None)],
        ),
        panel(
            "log of non-positive values",
            true,
            vec![curve("neg", 1, &x, vec![0.0, -1.0, -2.0, 0.0], None)],
        ),
        panel(
            "constant, one isolated point",
            false,
            vec![
                curve("flat", 2, &x, vec![1.0; 4], Some(vec![0.0; 4])),
                curve(
                    "lonely",
                    3,
                    &x,
                    vec![f64::NAN, 2.0, f64::NAN, f64::INFINITY],
                    None,
                ),
            ],
        ),
    ];
    let path = figure_path(tmp.path(), "lines-degenerate.png");
    line_figure(&path, "Degenerate inputs", &panels).unwrap();
    check_png(&path, line_figure_size(4));

    let empty = tmp.path().join("no-panels.png");
    line_figure(&empty, "No panels at all", &[]).unwrap();
    let img = image::open(&empty).unwrap();
    assert_eq!((img.width(), img.height()), line_figure_size(0));
}

#[test]
fn line_figure_explicit_ranges_clip_the_data() {
    let tmp = tempfile::tempdir().unwrap();
    let mut panels = training_panels();
    panels[0].x_range = Some((5000.0, 20000.0));
    panels[0].y_range = Some((0.5, 0.9));
    // A log axis cannot start at 0: the lower end is taken from the data instead.
    panels[1].y_range = Some((0.0, 1.0));
    let path = figure_path(tmp.path(), "lines-ranges.png");
    line_figure(&path, "Explicit ranges", &panels).unwrap();
    check_png(&path, line_figure_size(2));

    panels[0].y_range = Some((1.0, 1.0));
    let err = line_figure(tmp.path().join("bad.png"), "bad", &panels).unwrap_err();
    assert!(
        matches!(err, Error::Config { ref field, .. } if field == "y_range"),
        "{err}"
    );
}

#[test]
fn line_figure_rejects_mismatched_lengths() {
    let tmp = tempfile::tempdir().unwrap();
    let panel = LinePanel {
        title: "t".into(),
        x_label: String::new(),
        y_label: String::new(),
        log_y: false,
        y_range: None,
        x_range: None,
        series: vec![curve("short", 0, &[0.0, 1.0], vec![1.0], None)],
    };
    let path = tmp.path().join("x.png");
    let err = line_figure(&path, "t", &[panel]).unwrap_err();
    assert!(matches!(err, Error::Config { .. }), "{err}");
    assert!(err.to_string().contains("series `short`"), "{err}");
    assert!(!path.exists());
}

fn cloud(rng: &mut Lcg, n: usize, c: (f64, f64), s: (f64, f64), rho: f64) -> Vec<(f64, f64)> {
    (0..n)
        .map(|_| {
            let (a, b) = (rng.normal(), rng.normal());
            let y = rho * a + (1.0 - rho * rho).sqrt() * b;
            (c.0 + s.0 * a, c.1 + s.1 * y)
        })
        .collect()
}

#[test]
fn scatter_figure_grid_with_ellipses_arrows_and_empty_groups() {
    let tmp = tempfile::tempdir().unwrap();
    let mut rng = Lcg(11);
    let group = |label: &str, points, arrow, color| ScatterGroup {
        label: label.into(),
        points,
        arrow,
        color,
    };
    let mut with_nan = cloud(&mut rng, 40, (0.5, -0.2), (0.2, 0.1), 0.0);
    with_nan.push((f64::NAN, 1.0));
    with_nan.push((0.3, f64::INFINITY));
    let panels = vec![
        ScatterPanel {
            title: "Messages, step 3 (lever 0 vs 1)".into(),
            x_label: "message unit 1".into(),
            y_label: "message unit 2".into(),
            groups: vec![
                group(
                    "lever 0",
                    cloud(&mut rng, 150, (-1.0, 0.5), (0.4, 0.25), 0.7),
                    Some((3e-3, -1e-3)),
                    0,
                ),
                group(
                    "lever 1",
                    cloud(&mut rng, 150, (1.0, -0.3), (0.3, 0.5), -0.5),
                    Some((-5e-4, 2e-3)),
                    1,
                ),
            ],
        },
        ScatterPanel {
            title: "Sparse: one point, NaNs, an empty group".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            groups: vec![
                group("single", vec![(0.0, 0.0)], Some((1.0, 1.0)), 2),
                group("with NaN", with_nan, Some((f64::NAN, 1.0)), 3),
                group("empty", vec![], Some((1.0, 0.0)), 4),
            ],
        },
        ScatterPanel {
            title: "Nothing recorded".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            groups: vec![group("empty", vec![], None, 0)],
        },
    ];
    let path = figure_path(tmp.path(), "scatter.png");
    scatter_figure(&path, "Message space and mean gradients", &panels, 2).unwrap();
    assert_eq!(scatter_figure_size(3, 2), (1400, 50 + 2 * 620));
    check_png(&path, scatter_figure_size(3, 2));

    // More columns than panels, and no panels at all.
    let one = tmp.path().join("one.png");
    scatter_figure(&one, "one", &panels[..1], 5).unwrap();
    check_png(&one, scatter_figure_size(1, 5));
    assert_eq!(scatter_figure_size(1, 5), (700, 670));
    let none = tmp.path().join("none.png");
    scatter_figure(&none, "none", &[], 0).unwrap();
    let img = image::open(&none).unwrap();
    assert_eq!((img.width(), img.height()), scatter_figure_size(0, 0));
}

fn awkward_floats() -> Vec<f64> {
    vec![
        0.1,
        1.0 / 3.0,
        -2.5e17,
        1e-300,
        5e-324,
        123456.789,
        1.0,
        0.0,
        f64::MAX,
        std::f64::consts::PI,
        f64::NAN,
        f64::NEG_INFINITY,
    ]
}

fn sample_table() -> Table {
    let f = awkward_floats();
    let n = f.len();
    let opt: Vec<Option<f64>> = (0..n)
        .map(|i| (i % 3 != 1).then_some(i as f64 * 0.7))
        .collect();
    Table::new()
        .col_u64("seed", (0..n as u64).map(|s| s << 40).collect())
        .col_str(
            "arch",
            (0..n)
                .map(|i| if i % 2 == 0 { "flat" } else { "hier, \"v2\"" })
                .collect(),
        )
        .col_f64("value", f)
        .col_opt_f64("maybe", opt)
        .col_i64("delta", (0..n as i64).map(|i| i - 5).collect())
}

#[test]
fn csv_round_trip_is_exact_and_keeps_missing_cells() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("t.csv");
    sample_table().write_csv(&path).unwrap();

    let text = fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("seed,arch,value,maybe,delta"));
    // Row 1 has no `maybe`: an empty cell between two commas.
    let row1 = lines.nth(1).unwrap();
    assert!(row1.ends_with(",,-4"), "{row1}");

    let df = read_csv(&path).unwrap();
    let names = common::column_names(&df);
    assert_eq!(names, ["seed", "arch", "value", "maybe", "delta"]);
    let back = column_f64(&df, "value").unwrap();
    for (want, got) in awkward_floats().iter().zip(&back) {
        // A non-finite value is undefined: written as an empty cell, never as NaN or inf.
        if !want.is_finite() {
            assert_eq!(*got, None, "{want}");
            continue;
        }
        let got = got.expect("no missing finite values in `value`");
        assert_eq!(want.to_bits(), got.to_bits(), "{want} came back as {got}");
    }
    let maybe = column_f64(&df, "maybe").unwrap();
    for (i, v) in maybe.iter().enumerate() {
        assert_eq!(*v, (i % 3 != 1).then_some(i as f64 * 0.7), "row {i}");
    }
    let delta = column_f64(&df, "delta").unwrap();
    assert_eq!(delta[0], Some(-5.0));
    let seed = column_f64(&df, "seed").unwrap();
    assert_eq!(seed[3], Some((3u64 << 40) as f64));
    let arch = df.column("arch").unwrap().str().unwrap();
    assert_eq!(arch.get(1), Some("hier, \"v2\""));
    assert!(column_f64(&df, "nope").is_err());
    assert!(column_f64(&df, "arch").is_err());
}

#[test]
fn csv_output_is_byte_identical_for_the_same_table() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a.csv"), tmp.path().join("b.csv"));
    sample_table().write_csv(&a).unwrap();
    sample_table().write_csv(&b).unwrap();
    assert_eq!(fs::read(&a).unwrap(), fs::read(&b).unwrap());
    // Overwriting goes through a temp file too: no leftovers next to the output.
    sample_table().write_csv(&a).unwrap();
    let mut names: Vec<String> = fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["a.csv", "b.csv"]);
}

#[test]
fn csv_all_missing_column_and_unequal_lengths() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("m.csv");
    Table::new()
        .col_i64("step", vec![1, 2, 3])
        .col_opt_f64("p", vec![None, None, None])
        .write_csv(&path)
        .unwrap();
    assert_eq!(fs::read_to_string(&path).unwrap(), "step,p\n1,\n2,\n3,\n");
    let df = read_csv(&path).unwrap();
    assert_eq!(column_f64(&df, "p").unwrap(), vec![None, None, None]);

    let bad = Table::new()
        .col_f64("a", vec![1.0, 2.0])
        .col_f64("b", vec![1.0]);
    let err = bad.write_csv(tmp.path().join("bad.csv")).unwrap_err();
    assert!(matches!(err, Error::Csv(_)), "{err}");
    assert!(err.to_string().contains("`b`"), "{err}");
    assert!(!tmp.path().join("bad.csv").exists());
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn staged_dir_refuses_an_existing_report_without_force() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("report");
    StagedDir::new(&report, REPORT, false)
        .unwrap()
        .commit()
        .unwrap();
    let err = StagedDir::new(&report, REPORT, false).unwrap_err();
    assert!(
        matches!(err, Error::Exists { ref path } if *path == report),
        "{err}"
    );
    assert!(err
        .to_string()
        .contains("already exists; pass --force to overwrite"));
    assert_eq!(entries(tmp.path()), ["report"]);
}

#[test]
fn staged_dir_commit_creates_and_replaces() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("reports").join("run1");
    let staged = StagedDir::new(&report, REPORT, false).unwrap();
    write_file(staged.path().join("a.txt"), b"first").unwrap();
    assert!(!report.exists(), "nothing visible before commit");
    assert_eq!(staged.commit().unwrap(), report);
    assert_eq!(fs::read(report.join("a.txt")).unwrap(), b"first");

    let staged = StagedDir::new(&report, REPORT, true).unwrap();
    write_file(staged.path().join("b.txt"), b"second").unwrap();
    staged.commit().unwrap();
    assert_eq!(entries(&report), [MARKER, "b.txt"]);
    assert_eq!(
        entries(report.parent().unwrap()),
        ["run1"],
        "no temp or backup left"
    );
}

#[test]
fn dropping_an_uncommitted_staged_dir_keeps_the_old_report() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("report");
    let old = StagedDir::new(&report, REPORT, false).unwrap();
    fs::write(old.path().join("old.csv"), "x\n1\n").unwrap();
    old.commit().unwrap();
    {
        let staged = StagedDir::new(&report, REPORT, true).unwrap();
        fs::create_dir(staged.path().join("figures")).unwrap();
        write_file(staged.path().join("figures").join("half.png"), b"...").unwrap();
        assert!(staged.path().starts_with(tmp.path()));
        // A failing run: the staged directory goes out of scope without commit.
    }
    assert_eq!(entries(tmp.path()), ["report"]);
    assert_eq!(entries(&report), [MARKER, "old.csv"]);
    assert_eq!(
        fs::read_to_string(report.join("old.csv")).unwrap(),
        "x\n1\n"
    );
}

#[test]
fn unwritable_destinations_give_io_errors_naming_the_path() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("missing").join("x.csv");
    let err = write_file(&missing, b"1").unwrap_err();
    match &err {
        Error::Io { path, .. } => assert_eq!(path, &missing),
        e => panic!("expected Io, got {e}"),
    }
    assert!(
        err.to_string().contains(&missing.display().to_string()),
        "{err}"
    );

    let err = Table::new()
        .col_f64("a", vec![1.0])
        .write_csv(&missing)
        .unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err}");

    // A regular file where a directory should be: fails even for root, unlike permissions.
    let file = tmp.path().join("plain-file");
    fs::write(&file, "").unwrap();
    let err = StagedDir::new(file.join("report"), REPORT, false).unwrap_err();
    assert!(matches!(err, Error::Refused { .. }), "{err}");
    assert!(
        err.to_string().contains(&file.display().to_string()),
        "{err}"
    );

    let err = line_figure(file.join("fig.png"), "t", &training_panels()).unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err}");

    let err = read_csv(tmp.path().join("absent.csv")).unwrap_err();
    assert!(err.to_string().contains("absent.csv"), "{err}");
}

#[test]
fn error_messages() {
    let e = Error::Config {
        field: "episodes".into(),
        message: "must be positive".into(),
    };
    assert_eq!(
        e.to_string(),
        "invalid value for `episodes`: must be positive"
    );
    let e = Error::Exists {
        path: PathBuf::from("reports/x"),
    };
    assert_eq!(
        e.to_string(),
        "`reports/x` already exists; pass --force to overwrite"
    );
}

#[test]
fn welch_t_test_matches_textbook_example() {
    // Wikipedia, "Welch's t-test", example 3 (unequal variances). Reference values computed
    // independently (plain Python: sample moments, Welch–Satterthwaite, Simpson integration of
    // the t density): t = -2.455356398, df = 24.988529, p = 0.0213780.
    let a = [
        27.5, 21.0, 19.0, 23.6, 17.0, 17.9, 16.9, 20.1, 21.9, 22.6, 23.1, 19.6, 19.0, 21.7, 21.4,
    ];
    let b = [
        27.1, 22.0, 20.8, 23.4, 23.4, 23.5, 25.8, 22.0, 24.8, 20.2, 21.9, 22.1, 22.9, 20.5, 24.4,
    ];
    let r = welch_t_test(&a, &b).unwrap();
    assert!((r.t - -2.45535639828601).abs() < 1e-10, "{r:?}");
    assert!((r.df - 24.98852929023142).abs() < 1e-9, "{r:?}");
    assert!((r.p_two_sided - 0.021378001462862062).abs() < 1e-7, "{r:?}");

    let s = welch_t_test(&b, &a).unwrap();
    assert!((s.t + r.t).abs() < 1e-12 && (s.p_two_sided - r.p_two_sided).abs() < 1e-12);

    let mut with_nan = a.to_vec();
    with_nan.push(f64::NAN);
    assert_eq!(welch_t_test(&with_nan, &b), Some(r));

    assert_eq!(welch_t_test(&[1.0], &b), None);
    assert_eq!(welch_t_test(&[2.0, 2.0], &[3.0, 3.0, 3.0]), None);
    // One side constant is fine: t is finite, df = n - 1 of the other side.
    let c = welch_t_test(&[1.0, 2.0, 3.0], &[5.0, 5.0]).unwrap();
    assert!((c.df - 2.0).abs() < 1e-12 && c.t < 0.0);
}

#[test]
fn descriptive_statistics() {
    let x = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
    assert_eq!(mean(&x), 5.0);
    assert!((std(&x) - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
    assert_eq!(std(&[3.0]), 0.0);
    assert!(mean(&[]).is_nan());

    let runs = vec![
        vec![1.0, 2.0, f64::NAN],
        vec![3.0, f64::NAN, 5.0, 7.0],
        vec![2.0, 4.0],
    ];
    let (m, s) = mean_std_by_index(&runs);
    assert_eq!(m[..3], [2.0, 3.0, 5.0]);
    assert_eq!(m[3], 7.0);
    assert!((s[0] - 1.0).abs() < 1e-12);
    assert!((s[1] - 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(s[2..], [0.0, 0.0]);
    let (m, _) = mean_std_by_index(&[vec![f64::NAN]]);
    assert!(m[0].is_nan());
}

#[test]
fn ellipse_of_points_with_known_covariance() {
    // (±1, 0), (0, ±2): mean 0, covariance diag(2/3, 8/3) with ddof 1, major axis along y.
    let pts = [(1.0, 0.0), (-1.0, 0.0), (0.0, 2.0), (0.0, -2.0)];
    let e = Ellipse::from_points(&pts).unwrap();
    assert!(e.mean.0.abs() < 1e-15 && e.mean.1.abs() < 1e-15);
    assert!((e.cov[0][0] - 2.0 / 3.0).abs() < 1e-12);
    assert!((e.cov[1][1] - 8.0 / 3.0).abs() < 1e-12);
    assert!(e.cov[0][1].abs() < 1e-12);
    assert!((e.semi_axes.0 - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert!((e.semi_axes.1 - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert!((e.angle.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);

    // Rotated by 30° and shifted: the covariance is R diag(2/3, 8/3) Rᵀ, the major axis at 120°.
    let th = 30f64.to_radians();
    let (s, c) = th.sin_cos();
    let moved: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(x, y)| (3.0 + c * x - s * y, -1.0 + s * x + c * y))
        .collect();
    let e = Ellipse::from_points(&moved).unwrap();
    let (l1, l2) = (2.0 / 3.0, 8.0 / 3.0);
    assert!((e.mean.0 - 3.0).abs() < 1e-12 && (e.mean.1 + 1.0).abs() < 1e-12);
    assert!((e.cov[0][0] - (c * c * l1 + s * s * l2)).abs() < 1e-12);
    assert!((e.cov[1][1] - (s * s * l1 + c * c * l2)).abs() < 1e-12);
    assert!((e.cov[0][1] - c * s * (l1 - l2)).abs() < 1e-12);
    let major = e.angle.rem_euclid(std::f64::consts::PI);
    assert!((major - 120f64.to_radians()).abs() < 1e-9, "{}", e.angle);
    // Every outline point is at Mahalanobis distance 1 from the mean.
    let [[a, b], [_, d]] = e.cov;
    let det = a * d - b * b;
    for (x, y) in e.polygon(64) {
        let (dx, dy) = (x - e.mean.0, y - e.mean.1);
        let m2 = (d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
        assert!((m2 - 1.0).abs() < 1e-9, "{m2}");
    }
    let (x0, x1, y0, y1) = e.bounds();
    assert!((x1 - x0 - 2.0 * a.sqrt()).abs() < 1e-12 && (y1 - y0 - 2.0 * d.sqrt()).abs() < 1e-12);

    assert!(Ellipse::from_points(&[(1.0, 1.0), (f64::NAN, 0.0)]).is_none());
}

/// A dense, jagged series (a run's test curve over thousands of epochs) stays within its data:
/// thick mitred joins once drew spikes far above it.
#[test]
fn dense_jagged_series_draws_no_spikes_beyond_its_data() {
    let tmp = tempfile::tempdir().unwrap();
    let path = figure_path(tmp.path(), "dense.png");
    let n = 3000;
    let x: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let jagged: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 0.0 } else { 0.3 }).collect();
    let flat = |label: &str, y: f64, color: usize| Series {
        label: label.into(),
        x: vec![0.0, n as f64],
        y: vec![y, y],
        band: None,
        style: SeriesStyle::Line,
        color,
    };
    let panel = LinePanel {
        title: "dense".into(),
        x_label: "epoch".into(),
        y_label: "value".into(),
        log_y: false,
        y_range: Some((0.0, 1.0)),
        x_range: Some((0.0, n as f64)),
        series: vec![
            Series {
                label: "jagged".into(),
                x: x.clone(),
                y: jagged,
                band: None,
                style: SeriesStyle::Line,
                color: 1,
            },
            flat("level 0.5", 0.5, 2),
        ],
    };
    line_figure(&path, "dense", &[panel]).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    let close = |p: &image::Rgb<u8>, c: (u8, u8, u8)| {
        let d = |a: u8, b: u8| (a as i32 - b as i32).abs();
        d(p.0[0], c.0) + d(p.0[1], c.1) + d(p.0[2], c.2) < 60
    };
    // Rows holding the series' colour, and the row of the 0.5 line (legends sit below the plot).
    let rows_of = |c: (u8, u8, u8)| -> Vec<u32> {
        (0..img.height())
            .filter(|&y| (0..img.width()).any(|x| close(img.get_pixel(x, y), c)))
            .collect()
    };
    let orange = rows_of(dlg_analyze::report::palette(1));
    let green = rows_of(dlg_analyze::report::palette(2));
    let (top_orange, level_row) = (orange[0], green[0]);
    assert!(
        top_orange > level_row,
        "the series (0 to 0.3) reaches row {top_orange}, above the 0.5 line at row {level_row}"
    );
}
