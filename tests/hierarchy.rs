//! Hierarchical DIAL (docs/reference-code.md §6) and the `--quick` Table-3 report: the schedules, the trainer's
//! connection of the two levels (upper rewards, repair, gradients at the upper channel),
//! determinism, configuration errors, and the quick report's files and regression tolerances
//! (`fixtures/regression/hierarchy-quick.json`).

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use dlg_analyze::config::{HierarchyConfig, HierarchySchedule, TrainSchedule};
use dlg_analyze::experiments::hierarchy::{
    run_hierarchy, HierarchyOptions, HierarchyReportConfig, ScheduleChoice, SeriesId,
};
use dlg_analyze::experiments::runs::{Outcome, ReportOptions};
use dlg_analyze::learn::hierarchy::{lower_first_schedule, train, HierarchyTrainer, LevelRates};
use dlg_analyze::report::{column_f64, read_csv};

fn small() -> HierarchyConfig {
    let mut c = HierarchyReportConfig::load_default().unwrap().combined;
    c.upper.hidden = 16;
    c.lower.hidden = 16;
    c.epochs = 30;
    c.probe.checkpoints = vec![0, 20];
    c.probe.probe_trials = 64;
    c
}

// ---------------------------------------------------------------------------------------------
// Schedules

#[test]
fn lower_first_schedule_follows_the_table_of_spec_6_4() {
    let start = LevelRates {
        upper_lr: 7.0,
        upper_eps: 0.3,
        lower_lr: 9.0,
        lower_eps: 0.2,
    };
    let at = |te: f64| lower_first_schedule(te, 1.0, 2.0, start);
    let row = |low_f: f64, low_eps: f32, up_eps: f32, up_f: f64| LevelRates {
        upper_lr: up_f,
        upper_eps: up_eps,
        lower_lr: 2.0 * low_f,
        lower_eps: low_eps,
    };
    assert_eq!(at(1.0), row(1e-4, 0.001, 0.05, 1.0));
    assert_eq!(at(0.97), row(1e-3, 0.002, 0.05, 0.1));
    assert_eq!(at(0.96), row(1e-3, 0.002, 0.05, 0.1));
    assert_eq!(at(0.93), row(1e-2, 0.005, 0.05, 0.01));
    assert_eq!(at(0.85), row(0.1, 0.01, 0.05, 1e-3));
    assert_eq!(at(0.8), row(0.1, 0.01, 0.5, 1e-4));
    assert_eq!(at(0.6), row(1.0, 0.05, 0.5, 1e-5));
    assert_eq!(at(-0.3), row(1.0, 0.05, 0.5, 1e-5));
    // 0.6 < te < 0.75 keeps whatever was set before.
    assert_eq!(at(0.7), start);
}

#[test]
fn flat_test_success_schedule_follows_spec_4_5() {
    let s = TrainSchedule::TestSuccess;
    assert_eq!(s.after_test(1.0, 2.0), Some((2e-3, 0.002)));
    assert_eq!(s.after_test(0.98, 2.0), Some((0.02, 0.005)));
    assert_eq!(s.after_test(0.95, 2.0), Some((0.2, 0.01)));
    assert_eq!(s.after_test(0.9, 2.0), None);
    assert_eq!(s.after_test(0.8, 2.0), Some((2.0, 0.05)));
    assert_eq!(TrainSchedule::Constant.after_test(1.0, 2.0), None);
}

#[test]
fn batch_reaching_probability_is_the_binomial_tail() {
    use dlg_analyze::experiments::hierarchy::batch_reaches;
    // 0.95 of 32 needs 31 or 32 successes: 32 p^31 (1 - p) + p^32.
    let p: f64 = 0.85;
    let want = 32.0 * p.powi(31) * (1.0 - p) + p.powi(32);
    assert!((batch_reaches(p, 32, 0.95) - want).abs() < 1e-12);
    assert!((batch_reaches(1.0, 32, 0.95) - 1.0).abs() < 1e-12);
    assert_eq!(batch_reaches(0.0, 32, 0.95), 0.0);
    // Level 0: always.
    assert!((batch_reaches(0.3, 10, 0.0) - 1.0).abs() < 1e-9);
}

// ---------------------------------------------------------------------------------------------
// The trainer

#[test]
fn one_epoch_connects_the_levels_and_records_the_upper_channel() {
    let mut c = small();
    c.train.schedule = HierarchySchedule::LowerFirst;
    let mut t = HierarchyTrainer::new(&c).unwrap();
    let e = t.train_epoch().unwrap();
    assert_eq!(e.epoch, 1);
    // Every trial delivers 3 bits to each of 2 agents at step 2.
    assert_eq!(e.grads.all.count, 2 * 32 * 3);
    assert_eq!(
        e.grads.by_send_step.keys().copied().collect::<Vec<_>>(),
        [1]
    );
    assert!((0.0..=1.0).contains(&e.train_success));
    assert!((-1.0..=1.0).contains(&e.lower_return));
    assert!((0.0..=1.0).contains(&e.failed_frac));
    // An untrained controller earns little, so the schedule makes the upper level explore.
    assert_eq!(e.rates.upper_eps, 0.5);
    assert!(e.upper_td_loss.is_finite() && e.lower_td_loss.is_finite());
}

/// The upper level's gradient, exactly: with gamma 0 the goal outputs' bias gradient is the sum
/// of (Q - r) over both steps, r = 0 at step 1 and at step 2 the upper reward worked out here
/// from the controller's episode (the first pull of the trial is a joint one at step max(L),
/// and no goal was repaired); the message outputs have no TD error, so their bias gradient is
/// exactly the sum of the gradients at the step-2 receivers' probes (the DIAL path from the
/// receiver back to the sender).
#[test]
fn upper_gradients_carry_the_controllers_reward_and_reach_the_senders() {
    const PULL: usize = 2;
    let mut c = small();
    c.train.schedule = HierarchySchedule::Fixed;
    let mut t = HierarchyTrainer::new(&c).unwrap();
    let (p, loss) = t
        .upper_episode_loss(&mut dlg_analyze::rng::rng_for(3, 7))
        .unwrap();
    let grads = t.upper_net.backward(&loss).unwrap();
    let i = t
        .upper_params
        .names
        .iter()
        .position(|n| n == "head.2.bias")
        .unwrap();
    let g: Vec<f32> = grads
        .get(t.upper_params.vars[i].as_tensor())
        .unwrap()
        .to_vec1()
        .unwrap();
    let b = c.batch;
    let paid: Vec<bool> = (0..b)
        .map(|trial| {
            let max_lever = p.levers[2 * trial].max(p.levers[2 * trial + 1]) as usize;
            let first_pull = p.lower.steps.iter().enumerate().find(|(_, st)| {
                st.alive[trial] && (0..2).any(|a| st.actions[a * b + trial] == PULL)
            });
            match first_pull {
                Some((s, st)) => {
                    s + 1 == max_lever
                        && (0..2).all(|a| st.actions[a * b + trial] == PULL)
                        && !p.failed[trial]
                }
                None => false,
            }
        })
        .collect();
    let n_paid = paid.iter().filter(|&&x| x).count();
    assert!(
        0 < n_paid && n_paid < b,
        "some trials are paid, some not: {n_paid} of {b}"
    );
    assert_eq!(p.upper.steps.len(), 2);
    let (n_goals, bits) = (3, c.comm_bits);
    let mut td = vec![0f64; n_goals];
    for (s, step) in p.upper.steps.iter().enumerate() {
        for row in 0..2 * b {
            let r = if s == 1 && paid[row % b] { 1.0 } else { 0.0 };
            let a = step.actions[row];
            td[a] += step.q_host[row * n_goals + a] as f64 - r;
        }
    }
    for (k, (&x, &y)) in g.iter().zip(&td).enumerate() {
        assert!(
            (x as f64 - y).abs() <= 1e-4 * (1.0 + y.abs()),
            "goal {}: bias gradient {x} vs hand TD sum {y}",
            k + 1
        );
    }
    let step2 = &p.upper.steps[1];
    assert!(
        step2.delivered.iter().all(|&d| d),
        "both agents hear each other"
    );
    let pg: Vec<f32> = grads
        .get(step2.probe.as_ref().unwrap().as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    for k in 0..bits {
        let at_receivers: f64 = pg.iter().skip(k).step_by(bits).map(|&x| x as f64).sum();
        let x = g[n_goals + k] as f64;
        assert!(
            at_receivers.abs() > 1e-6,
            "bit {k}: the receivers' gradient is not negligible"
        );
        assert!(
            (x - at_receivers).abs() <= 1e-4 * at_receivers.abs().max(1e-6),
            "message bit {k}: sender bias gradient {x} vs sum at the receivers {at_receivers}"
        );
    }
}

#[test]
fn fixed_schedule_keeps_the_configured_rates() {
    let mut c = small();
    c.train.schedule = HierarchySchedule::Fixed;
    let mut t = HierarchyTrainer::new(&c).unwrap();
    for _ in 0..3 {
        let e = t.train_epoch().unwrap();
        assert_eq!(e.rates.upper_eps, c.upper.epsilon);
        assert_eq!(e.rates.lower_lr, c.lower.learning_rate);
        assert_eq!(e.rates.upper_lr, c.upper.learning_rate);
    }
}

#[test]
fn a_run_is_deterministic_and_probes_at_its_checkpoints() {
    let c = small();
    let a = train(&c, &mut |_| {}).unwrap();
    let b = train(&c, &mut |_| {}).unwrap();
    assert_eq!(a.epochs.len(), 30);
    type Trace = Vec<(f64, f64, Option<(f64, f64)>)>;
    let key = |r: &dlg_analyze::learn::hierarchy::HierarchyRun| -> Trace {
        r.epochs
            .iter()
            .map(|e| (e.stats.train_success, e.stats.lower_td_loss, e.test))
            .collect()
    };
    assert_eq!(key(&a), key(&b));
    assert_eq!(
        a.probe_summaries.iter().map(|p| p.0).collect::<Vec<_>>(),
        [0, 20]
    );
    assert!(a.probe_summaries[0].1.all.count >= 64 * 3);
    assert_eq!(a.goals.len(), 100 * 32);
    assert_eq!(a.goals, b.goals);
    // Tests every 10 epochs.
    assert_eq!(a.epochs.iter().filter(|e| e.test.is_some()).count(), 3);
}

#[test]
fn early_stop_ends_patience_epochs_after_the_first_test_reaching_the_level() {
    let mut c = small();
    // A level every test reaches.
    c.train.stop_at_success = Some(1e-9);
    c.train.stop_patience = 5;
    c.epochs = 100;
    let r = train(&c, &mut |_| {}).unwrap();
    let first = r
        .epochs
        .iter()
        .find(|e| e.test.is_some_and(|t| t.0 >= 1e-9))
        .map(|e| e.stats.epoch);
    match first {
        Some(f) => assert_eq!(r.epochs.len(), f + 5),
        None => assert_eq!(r.epochs.len(), 100),
    }
}

#[test]
fn bad_hierarchy_values_name_their_field() {
    let mut c = small();
    c.upper.hidden = 0;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("upper.hidden"), "{e}");
    let mut c = small();
    c.lower.epsilon = 2.0;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("lower.epsilon"), "{e}");
    let mut c = small();
    c.comm_bits = 0;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("`comm_bits`"), "{e}");
    let text = HierarchyReportConfig::load_default()
        .map(|_| include_str!("../analyses/hierarchy.toml"))
        .unwrap()
        .replace("schedule = \"fixed\"", "schedule = \"sometimes\"");
    let e = HierarchyReportConfig::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("lower-first") && e.contains("fixed"), "{e}");
    // `--schedule` and `--series` take the names the report itself uses.
    use clap::ValueEnum;
    for (choice, name) in [
        (ScheduleChoice::LowerFirst, "lower-first"),
        (ScheduleChoice::Fixed, "fixed"),
        (ScheduleChoice::Both, "both"),
    ] {
        assert_eq!(choice.to_possible_value().unwrap().get_name(), name);
    }
    assert!(ScheduleChoice::from_str("often", false).is_err());
    let names: Vec<String> = SeriesId::value_variants()
        .iter()
        .map(|id| {
            let name = id.to_possible_value().unwrap().get_name().to_string();
            assert_eq!(name, id.key());
            name
        })
        .collect();
    assert_eq!(names, ["upper", "lower", "combined", "flat-dlg"]);
}

// ---------------------------------------------------------------------------------------------
// The quick report

struct Quick {
    _dir: tempfile::TempDir,
    out: PathBuf,
    /// The runs directory beside the report.
    runs: PathBuf,
    summary: serde_json::Value,
}

fn quick() -> &'static Quick {
    static Q: OnceLock<Quick> = OnceLock::new();
    Q.get_or_init(|| {
        let dir = common::static_tempdir();
        let out = dir.path().join("hier");
        let mut report = ReportOptions::new(&out, true);
        report.jobs = 2;
        report.force = false;
        report.progress = dlg_analyze::progress::Progress::None;
        let opts = HierarchyOptions {
            report,
            schedule: None,
            series: Vec::new(),
        };
        assert!(matches!(
            run_hierarchy(&opts).expect("quick report runs"),
            Outcome::Report(_)
        ));
        let summary =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        Quick {
            _dir: dir,
            runs: opts.report.runs_dir(),
            out,
            summary,
        }
    })
}

fn check_png(path: &std::path::Path) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert!(img.width() >= 600 && img.height() >= 400);
    let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(
        non_white as f64 / (img.width() * img.height()) as f64 > 0.02,
        "{} looks blank",
        path.display()
    );
}

#[test]
fn quick_report_writes_every_file() {
    let q = quick();
    for f in ["learning_curves.png", "upper_channel_gradients.png"] {
        check_png(&q.out.join(f));
    }
    for f in [
        "table3_hierarchy.csv",
        "learning_curves.csv",
        "upper_channel_gradients_nonzero_fraction.csv",
        "upper_channel_gradients_mean_nonzero.csv",
        "goal_table.csv",
        "config.toml",
    ] {
        assert!(q.out.join(f).exists(), "missing {f}");
    }
    for f in [
        "combined-seed1/epochs.csv",
        "combined-seed2/checkpoints.csv",
        "combined-seed2/record.json",
        "upper-seed2/epochs.csv",
        "flat-dlg-seed1/checkpoints.csv",
    ] {
        assert!(q.runs.join(f).exists(), "missing run file {f}");
    }
    let index = std::fs::read_to_string(q.out.join("index.md")).unwrap();
    for s in [
        "## Verdict",
        "## Table 3",
        "learning_curves.png",
        "upper_channel_gradients.png",
        "## Learned goals",
        "0.996",
    ] {
        assert!(index.contains(s), "index.md lacks {s}");
    }
}

#[test]
fn table3_has_the_paper_values_beside_ours_and_matches_the_runs() {
    let q = quick();
    let df = read_csv(q.out.join("table3_hierarchy.csv")).unwrap();
    let series = df.column("series").unwrap().str().unwrap().clone();
    let rows: Vec<&str> = (0..df.height()).map(|i| series.get(i).unwrap()).collect();
    assert_eq!(rows, ["upper", "lower", "combined"]);
    let paper = column_f64(&df, "paper_average_performance").unwrap();
    assert_eq!(paper, [Some(1.0), Some(0.999), Some(0.996)]);
    let epochs = column_f64(&df, "paper_average_epoch").unwrap();
    assert_eq!(epochs, [Some(1080.0), Some(780.0), Some(1510.0)]);
    // Combined performance = mean over seeds of the last 10 tests of each run's epochs.csv.
    let ours = column_f64(&df, "final_test_success_mean").unwrap()[2].unwrap();
    let mut per_seed = Vec::new();
    for seed in [1, 2] {
        let e = read_csv(q.runs.join(format!("combined-seed{seed}/epochs.csv"))).unwrap();
        let t: Vec<f64> = column_f64(&e, "test_success")
            .unwrap()
            .into_iter()
            .flatten()
            .collect();
        let last: Vec<f64> = t.iter().rev().take(10).copied().collect();
        per_seed.push(last.iter().sum::<f64>() / last.len() as f64);
    }
    let expect = per_seed.iter().sum::<f64>() / 2.0;
    assert!((ours - expect).abs() < 1e-12, "{ours} vs {expect}");
}

/// The grades of `hypothesis4` for the talking levels: recomputed per seed from each run's
/// final evaluation (`final.json`), whose listening measures replay its trials.
#[test]
fn table3_grades_the_talking_levels_from_their_final_evaluations() {
    use dlg_analyze::game::floor::hierarchy_floors;
    use dlg_analyze::run::FinalInfo;
    let q = quick();
    let df = read_csv(q.out.join("table3_hierarchy.csv")).unwrap();
    let col = |c: &str| column_f64(&df, c).unwrap();
    // Lower has no channel: no grades.
    assert_eq!(col("grade_full")[1], None);
    let mut counts = [0.0; 3];
    let mut listening = 0.0;
    for seed in [1, 2] {
        let text = std::fs::read_to_string(q.runs.join(format!("combined-seed{seed}/final.json")))
            .unwrap();
        let eval: FinalInfo = serde_json::from_str(&text).unwrap();
        let l = eval
            .listening
            .as_ref()
            .expect("the final evaluation listens");
        assert_eq!(l.trials, eval.trials);
        assert_eq!(eval.batch_wins.len() * eval.batch_size, eval.trials);
        // Shuffled messages change what the meta-controllers choose.
        assert!(l.shuffled.action_change_share > 0.0, "{l:?}");
        let g = eval.grade(hierarchy_floors().no_comm);
        counts[dlg_analyze::probe::listening::Grade::ALL
            .iter()
            .position(|x| *x == g)
            .unwrap()] += 1.0;
        listening += f64::from(u8::from(l.listening()));
    }
    let combined = 2;
    assert_eq!(
        [
            col("grade_full")[combined],
            col("grade_partial")[combined],
            col("grade_none")[combined]
        ],
        counts.map(Some)
    );
    assert_eq!(col("seeds_listening")[combined], Some(listening));
}

/// The learning curves are every seed's own greedy tests (those of its `epochs.csv`, up to
/// where it stopped), with the seed's grade; the grades of a series add up to its Table 3
/// counts, and the level without a channel is not graded.
#[test]
fn learning_curves_are_each_seeds_tests_with_its_grade() {
    let q = quick();
    let df = read_csv(q.out.join("learning_curves.csv")).unwrap();
    let names = common::column_names(&df);
    assert_eq!(names, ["series", "seed", "grade", "epoch", "test_success"]);
    let series = df.column("series").unwrap().str().unwrap().clone();
    let grade = df.column("grade").unwrap().str().unwrap().clone();
    let seed = column_f64(&df, "seed").unwrap();
    let epoch = column_f64(&df, "epoch").unwrap();
    let success = column_f64(&df, "test_success").unwrap();
    // (series, seed) -> (grade, points)
    type Curves = std::collections::BTreeMap<(String, u64), (String, Vec<(f64, f64)>)>;
    let mut curves = Curves::new();
    for i in 0..df.height() {
        let c = curves
            .entry((series.get(i).unwrap().into(), seed[i].unwrap() as u64))
            .or_insert_with(|| (grade.get(i).unwrap().into(), Vec::new()));
        assert_eq!(c.0, grade.get(i).unwrap(), "one grade per seed");
        c.1.push((epoch[i].unwrap(), success[i].unwrap()));
    }
    let table3 = read_csv(q.out.join("table3_hierarchy.csv")).unwrap();
    let t3_series = table3.column("series").unwrap().str().unwrap().clone();
    for ((s, seed), (g, points)) in &curves {
        let e = read_csv(q.runs.join(format!("{s}-seed{seed}/epochs.csv"))).unwrap();
        let ep = column_f64(&e, "epoch").unwrap();
        let t = column_f64(&e, "test_success").unwrap();
        let tests: Vec<(f64, f64)> = ep
            .iter()
            .zip(&t)
            .filter_map(|(e, t)| Some((e.unwrap(), (*t)?)))
            .collect();
        assert_eq!(points, &tests, "{s} seed {seed}");
        if s == "lower" {
            assert_eq!(g, "not graded");
        }
    }
    for (i, s) in (0..table3.height()).map(|i| (i, t3_series.get(i).unwrap())) {
        let Some(full) = column_f64(&table3, "grade_full").unwrap()[i] else {
            continue;
        };
        let n = |want: &str| {
            curves
                .iter()
                .filter(|((k, _), (g, _))| k == s && g == want)
                .count() as f64
        };
        assert_eq!(n("full"), full, "{s}");
        let partial = column_f64(&table3, "grade_partial").unwrap()[i].unwrap();
        let none = column_f64(&table3, "grade_none").unwrap()[i].unwrap();
        assert_eq!((n("partial"), n("none")), (partial, none), "{s}");
    }
}

#[test]
fn goal_table_covers_the_lever_pairs_with_their_coordinating_goal() {
    let q = quick();
    let df = read_csv(q.out.join("goal_table.csv")).unwrap();
    let l1 = column_f64(&df, "lever_1").unwrap();
    let l2 = column_f64(&df, "lever_2").unwrap();
    let cg = column_f64(&df, "coordinating_goal").unwrap();
    let n = column_f64(&df, "trials").unwrap();
    assert!(
        df.height() >= 2 * 6,
        "most lever pairs appear in 3200 trials per seed"
    );
    for i in 0..df.height() {
        assert_eq!(cg[i].unwrap(), l1[i].unwrap().max(l2[i].unwrap()) - 1.0);
    }
    let total: f64 = n.iter().flatten().sum();
    assert_eq!(total, 2.0 * 3200.0);
}

#[test]
fn summary_has_headline_numbers_and_a_verdict() {
    let s = &quick().summary;
    assert_eq!(s["quick"], true);
    assert!(s["verdict"].as_array().unwrap().len() >= 4);
    let h = s["headline"].as_object().unwrap();
    for k in [
        "combined/final_test_success",
        "upper/final_test_success",
        "lower/final_test_success",
        "flat-dlg/final_test_success",
        "combined/nonzero_frac@100",
        "flat-dlg/nonzero_frac@100",
        "combined/goal_share_both_coordinating",
    ] {
        assert!(h.contains_key(k), "headline lacks {k}");
    }
}

/// `fixtures/regression/hierarchy-quick.json`: statistic -> {value, abs_tol}. Regenerate it with
/// `cargo run --release -- hierarchy --quick --write-baseline fixtures/regression/hierarchy-quick.json`.
#[test]
fn quick_statistics_stay_within_their_regression_tolerances() {
    common::assert_within_baseline(&quick().out, "fixtures/regression/hierarchy-quick.json", 8);
}

#[test]
fn the_command_rejects_bad_flags_with_their_name_and_exit_code_2() {
    for (args, needle) in [
        (&["hierarchy", "--schedule", "often"][..], "--schedule"),
        (&["hierarchy", "--seeds", "0"][..], "--seeds"),
        (
            &["hierarchy", "--series", "combined,middle"][..],
            "--series",
        ),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dlg-analyze"))
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn gradient_figure_data_is_the_mean_of_the_runs_checkpoints() {
    let q = quick();
    let fig = read_csv(q.out.join("upper_channel_gradients_nonzero_fraction.csv")).unwrap();
    let series = fig.column("series").unwrap().str().unwrap().clone();
    let source = fig.column("source").unwrap().str().unwrap().clone();
    let epoch = column_f64(&fig, "epoch").unwrap();
    let meanv = column_f64(&fig, "mean").unwrap();
    for (name, dir) in [("combined", "combined"), ("flat-dlg", "flat-dlg")] {
        let plotted = (0..fig.height())
            .find(|&i| {
                series.get(i) == Some(name)
                    && source.get(i) == Some("checkpoint probe")
                    && epoch[i] == Some(100.0)
            })
            .map(|i| meanv[i].unwrap())
            .unwrap_or_else(|| panic!("{name} checkpoint 100 plotted"));
        let mut per_seed = Vec::new();
        for seed in [1, 2] {
            let ck = read_csv(q.runs.join(format!("{dir}-seed{seed}/checkpoints.csv"))).unwrap();
            let e = column_f64(&ck, "epoch").unwrap();
            let f = column_f64(&ck, "grad_nonzero_frac").unwrap();
            let i = e.iter().position(|&x| x == Some(100.0)).unwrap();
            per_seed.push(f[i].unwrap());
        }
        let expect = per_seed.iter().sum::<f64>() / per_seed.len() as f64;
        assert!(
            (plotted - expect).abs() < 1e-12,
            "{name}: {plotted} vs {expect}"
        );
    }
}

/// The runs (hierarchical and flat) trained by the commands of `--emit-jobs`, then
/// `dlg-analyze report hierarchy`: the same CSVs and summary.json as the direct report.
#[test]
fn report_from_emitted_jobs_is_byte_identical() {
    let r = common::rebuild_from_emitted_jobs("hierarchy", &["--quick"], &quick().out);
    assert_eq!(r.waves, 1);
    assert!(r.compared.iter().any(|f| f == "summary.json"));
    assert!(r.compared.len() >= 4, "only {:?} compared", r.compared);
}
