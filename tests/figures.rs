//! `dlg-analyze figures`: two user analyses (small copies of analyses/dlg.toml, with the
//! paper's routing, and analyses/waiting.toml) trained over two seeds each with the real binary, then drawn as two
//! labelled series. The Figure-5 numbers are recomputed here from the runs' own CSV files.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

const SEEDS: [u64; 2] = [1, 2];
const CHECKPOINTS: [usize; 3] = [0, 30, 60];

struct Fixture {
    _tmp: tempfile::TempDir,
    root: PathBuf,
    /// (series, run directories)
    runs: Vec<(&'static str, Vec<PathBuf>)>,
}

fn run_bin(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `analyses/<name>.toml` with tiny settings, as a user's own analysis file.
fn tiny_analysis(name: &str, dir: &Path) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("analyses/{name}.toml"));
    let mut t: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    t.insert("epochs".into(), 60.into());
    let sub = |t: &toml::Table, k: &str| t[k].as_table().unwrap().clone();
    let mut model = sub(&t, "model");
    model.insert("hidden".into(), 16.into());
    model.insert("dropout".into(), 0.0.into());
    t.insert("model".into(), model.into());
    let mut train = sub(&t, "train");
    train.insert("test_every".into(), 10.into());
    if name == "dlg" {
        // The reference's routing zeroes the gradients of some trials: shares strictly between
        // 0 and 1, so that the recomputation below can disagree.
        train.insert("routing".into(), "paper".into());
    }
    t.insert("train".into(), train.into());
    let mut probe = sub(&t, "probe");
    let ck: Vec<toml::Value> = CHECKPOINTS.iter().map(|&c| (c as i64).into()).collect();
    probe.insert("checkpoints".into(), ck.into());
    probe.insert("probe_trials".into(), 96.into());
    probe.insert("final_trials".into(), 64.into());
    t.insert("probe".into(), probe.into());
    let file = dir.join(format!("my-{name}.toml"));
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    file
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let tmp = common::static_tempdir();
        let root = tmp.path().to_path_buf();
        let mut runs = Vec::new();
        let mut jobs = Vec::new();
        for (series, game) in [("DLG ours", "dlg"), ("long-term", "waiting")] {
            let file = tiny_analysis(game, &root);
            let mut dirs = Vec::new();
            for seed in SEEDS {
                let out = root.join("runs").join(format!("my-{game}-seed{seed}"));
                dirs.push(out.clone());
                let file = file.clone();
                jobs.push(std::thread::spawn(move || {
                    let seed = seed.to_string();
                    let (code, _, err) = run_bin(&[
                        "train",
                        s(&file),
                        "--seed",
                        &seed,
                        "--out",
                        s(&out),
                        "--quiet",
                    ]);
                    assert_eq!(code, 0, "train failed: {err}");
                }));
            }
            runs.push((series, dirs));
        }
        for j in jobs {
            j.join().unwrap();
        }
        Fixture {
            _tmp: tmp,
            root,
            runs,
        }
    })
}

/// The `figures` arguments of the fixture: every run, two labels, `--out out`.
fn figures_args(f: &Fixture, out: &Path) -> Vec<String> {
    let mut a = vec!["figures".to_string()];
    for (_, dirs) in &f.runs {
        a.extend(dirs.iter().map(|d| s(d).to_string()));
    }
    a.extend([
        "--label".into(),
        "DLG ours=*/my-dlg-seed*".into(),
        "--label".into(),
        "long-term=my-waiting-*".into(),
        "--out".into(),
        s(out).into(),
    ]);
    a
}

fn figures(args: &[String]) -> (i32, String, String) {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    run_bin(&a)
}

/// A CSV as (header, rows of fields), read with plain string splitting (the figures' CSVs
/// quote no field: series names without commas).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (head, rows)
}

fn col(head: &[String], name: &str) -> usize {
    head.iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {head:?}"))
}

/// Per epoch: the share of gradients of agent 2's step-1 message to agent 1 that are not 0,
/// and that are above 1e-8 (the analyses' probe.nonzero_eps), from probe_trials.csv.
fn paper_scope_shares(run: &Path) -> BTreeMap<usize, (f64, f64)> {
    let (head, rows) = read_csv(&run.join("probe_trials.csv"));
    let (e, st, se, re, g) = (
        col(&head, "epoch"),
        col(&head, "send_step"),
        col(&head, "sender"),
        col(&head, "receiver"),
        col(&head, "gradient"),
    );
    let mut counts: BTreeMap<usize, (usize, usize, usize)> = BTreeMap::new();
    for r in &rows {
        if r[st] != "1" || r[se] != "1" || r[re] != "0" {
            continue;
        }
        let grad: f64 = r[g].parse().unwrap();
        let c = counts.entry(r[e].parse().unwrap()).or_default();
        c.0 += 1;
        c.1 += usize::from(grad != 0.0);
        c.2 += usize::from(grad.abs() > 1e-8);
    }
    counts
        .into_iter()
        .map(|(k, (n, nz, above))| (k, (nz as f64 / n as f64, above as f64 / n as f64)))
        .collect()
}

/// Per epoch: `grad_nonzero_frac` of checkpoints.csv.
fn pooled_shares(run: &Path) -> BTreeMap<usize, f64> {
    let (head, rows) = read_csv(&run.join("checkpoints.csv"));
    let (e, nz) = (col(&head, "epoch"), col(&head, "grad_nonzero_frac"));
    rows.iter()
        .map(|r| (r[e].parse().unwrap(), r[nz].parse().unwrap()))
        .collect()
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{} is no PNG",
        path.display()
    );
    let img = image::load_from_memory(&bytes).unwrap();
    assert!(
        img.width() > 100 && img.height() > 100,
        "{}",
        path.display()
    );
}

#[test]
fn figures_of_two_labelled_series_match_the_runs_and_rerun_identically() {
    let f = fixture();
    let out = f.root.join("figs");
    let args = figures_args(f, &out);
    let (code, stdout, err) = figures(&args);
    assert_eq!(code, 0, "figures failed: {err}");
    assert!(stdout.contains("DLG ours (2 runs)"), "{stdout}");

    for stem in [
        "fig5_nonzero_fraction",
        "fig6_mean_nonzero_gradient",
        "learning_curves",
        "fig4_DLG-ours",
        "fig4_long-term",
    ] {
        assert_png(&out.join(format!("{stem}.png")));
        assert!(out.join(format!("{stem}.csv")).is_file(), "{stem}.csv");
    }
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(index.contains("| grades (full / partial / none / no final evaluation) |"));
    for (series, dirs) in &f.runs {
        assert!(index.contains(&format!("| {series} |")), "{index}");
        let mut full_partial = [0usize; 2];
        for d in dirs {
            assert!(index.contains(s(d)), "{} not in index.md", d.display());
            // Each run's grade, from its own final.json: a full protocol needs listening.
            let f: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(d.join("final.json")).unwrap())
                    .unwrap();
            let sh = &f["listening"]["shuffled"];
            let listens = sh["lost"].as_u64().unwrap() > sh["gained"].as_u64().unwrap()
                && sh["p_drop"].as_f64().unwrap() < 0.01;
            let lo = f["success_interval"]["lo"]
                .as_f64()
                .unwrap()
                .min(f["success_interval_batches"]["lo"].as_f64().unwrap());
            let informative = f["mi_p_value"].as_f64().unwrap() < 0.01;
            let grade = if !listens {
                "none"
            } else if lo >= 0.95 {
                full_partial[0] += 1;
                "full"
            } else if lo > 0.4375 && informative {
                full_partial[1] += 1;
                "partial"
            } else {
                "none"
            };
            let entry = format!("`{}` (", s(d));
            let at = index.find(&entry).unwrap();
            assert!(
                index[at..].split(')').next().unwrap().ends_with(grade),
                "{}: {grade} in {index}",
                d.display()
            );
        }
        let n = dirs.len() - full_partial[0] - full_partial[1];
        let counts = format!("| {} / {} / {n} / 0 |", full_partial[0], full_partial[1]);
        assert!(index.contains(&counts), "{counts} in {index}");
    }

    // Figure 5: both series at every checkpoint, in both sources and statistics, with the
    // numbers recomputed from each run's own files.
    let (head, rows) = read_csv(&out.join("fig5_nonzero_fraction.csv"));
    let (cs, cso, cst, ce, cm, csd, cn) = (
        col(&head, "series"),
        col(&head, "source"),
        col(&head, "statistic"),
        col(&head, "epoch"),
        col(&head, "mean"),
        col(&head, "std"),
        col(&head, "n"),
    );
    let find = |series: &str, source: &str, stat: &str, epoch: usize| -> (f64, f64, usize) {
        let r = rows
            .iter()
            .find(|r| {
                r[cs] == series && r[cso] == source && r[cst] == stat && r[ce] == epoch.to_string()
            })
            .unwrap_or_else(|| panic!("no fig5 row {series}/{source}/{stat}@{epoch}"));
        (
            r[cm].parse().unwrap(),
            r[csd].parse().unwrap(),
            r[cn].parse().unwrap(),
        )
    };
    let mut checked_nonzero_values = Vec::new();
    for (series, dirs) in &f.runs {
        let scope: Vec<BTreeMap<usize, (f64, f64)>> =
            dirs.iter().map(|d| paper_scope_shares(d)).collect();
        let pooled: Vec<BTreeMap<usize, f64>> = dirs.iter().map(|d| pooled_shares(d)).collect();
        for e in CHECKPOINTS {
            for (stat, pick) in [("nonzero", 0usize), ("above_threshold", 1)] {
                let v: Vec<f64> = scope
                    .iter()
                    .map(|m| {
                        let p = m[&e];
                        if pick == 0 {
                            p.0
                        } else {
                            p.1
                        }
                    })
                    .collect();
                let (m, sd) = mean_std(&v);
                let (got_m, got_sd, n) = find(series, "paper scope", stat, e);
                assert_eq!(n, 2);
                assert!(
                    (got_m - m).abs() < 1e-12,
                    "{series} {stat}@{e}: {got_m} vs {m}"
                );
                assert!(
                    (got_sd - sd).abs() < 1e-12,
                    "{series} {stat}@{e}: std {got_sd} vs {sd}"
                );
                if pick == 0 {
                    checked_nonzero_values.push(m);
                }
            }
            let v: Vec<f64> = pooled.iter().map(|m| m[&e]).collect();
            let (m, _) = mean_std(&v);
            let (got_m, _, n) = find(series, "pooled", "nonzero", e);
            assert_eq!(n, 2);
            assert!(
                (got_m - m).abs() < 1e-12,
                "{series} pooled@{e}: {got_m} vs {m}"
            );
        }
    }
    // The comparison means something only if the shares are not all 0 or 1.
    assert!(
        checked_nonzero_values.iter().any(|&v| v > 0.0 && v < 1.0),
        "{checked_nonzero_values:?}"
    );

    // Figure 6 and the learning curves hold both series.
    for (file, epochs) in [
        ("fig6_mean_nonzero_gradient.csv", CHECKPOINTS.to_vec()),
        ("learning_curves.csv", vec![10, 30, 60]),
    ] {
        let (head, rows) = read_csv(&out.join(file));
        let (cs, ce) = (col(&head, "series"), col(&head, "epoch"));
        for (series, _) in &f.runs {
            for e in &epochs {
                assert!(
                    rows.iter()
                        .any(|r| r[cs] == *series && r[ce].parse::<f64>().unwrap() == *e as f64),
                    "{file}: no row for {series} at {e}"
                );
            }
        }
    }

    // Again into the same --out: replaced, byte for byte the same.
    let before: Vec<Vec<u8>> = [
        "fig5_nonzero_fraction.csv",
        "fig5_nonzero_fraction.png",
        "index.md",
    ]
    .iter()
    .map(|n| std::fs::read(out.join(n)).unwrap())
    .collect();
    let (code, _, err) = figures(&args);
    assert_eq!(code, 0, "second figures failed: {err}");
    for (n, b) in [
        "fig5_nonzero_fraction.csv",
        "fig5_nonzero_fraction.png",
        "index.md",
    ]
    .iter()
    .zip(before)
    {
        assert_eq!(std::fs::read(out.join(n)).unwrap(), b, "{n} differs");
    }
}

#[test]
fn a_damaged_run_is_refused_naming_its_file() {
    let f = fixture();
    let bad = f.root.join("damaged").join("my-dlg-seed3");
    std::fs::create_dir_all(&bad).unwrap();
    for e in std::fs::read_dir(&f.runs[0].1[0]).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), bad.join(e.file_name())).unwrap();
    }
    let csv = bad.join("epochs.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, &text[..text.len() * 2 / 3]).unwrap();
    let out = f.root.join("figs-damaged");
    let mut args = figures_args(f, &out);
    args.insert(1, s(&bad).to_string());
    let (code, _, err) = figures(&args);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(s(&csv)),
        "the error does not name {}: {err}",
        csv.display()
    );
    assert!(!out.exists(), "nothing may be written");

    // A directory that is no run: the figures directory of another invocation.
    let figs = f.root.join("figs-first");
    let (code, _, err) = figures(&figures_args(f, &figs));
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run_bin(&["figures", s(&figs), "--out", s(&out)]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("`figures` report, not a run directory"),
        "{err}"
    );
}

#[test]
fn a_foreign_out_is_refused_and_unlabelled_runs_are_named_by_directory() {
    let f = fixture();
    let mine = f.root.join("my-files");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "mine").unwrap();
    let (code, _, err) = figures(&figures_args(f, &mine));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no .dlg-analyze.json"), "{err}");
    assert_eq!(
        std::fs::read_to_string(mine.join("notes.txt")).unwrap(),
        "mine"
    );
    assert_eq!(std::fs::read_dir(&mine).unwrap().count(), 1);

    // Without labels: one series per directory name without `-seed<N>`.
    let out = f.root.join("figs-unlabelled");
    let mut args = vec!["figures".to_string()];
    for (_, dirs) in &f.runs {
        args.extend(dirs.iter().map(|d| s(d).to_string()));
    }
    args.extend(["--out".into(), s(&out).into()]);
    let (code, stdout, err) = figures(&args);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("my-dlg (2 runs)") && stdout.contains("my-waiting (2 runs)"),
        "{stdout}"
    );

    // A label that matches nothing is a configuration error.
    args.extend(["--label".into(), "typo=*nothing*".into()]);
    let (code, _, err) = figures(&args);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--label") && err.contains("typo=*nothing*"),
        "{err}"
    );
}
