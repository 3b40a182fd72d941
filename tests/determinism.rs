//! Same seed and config: byte-identical tables. Probes use their own random stream, so adding
//! checkpoints does not change the training trajectory.

mod common;

use dlg_analyze::run::{self, epochs_table, probe_table};

fn csv_bytes(t: dlg_analyze::report::table::Table) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    t.write_csv(&p).unwrap();
    std::fs::read(p).unwrap()
}

#[test]
fn same_seed_same_bytes_and_checkpoints_do_not_perturb_training() {
    let mut cfg = common::small("dlg", "gru", 16, 8, 25);
    cfg.model.dropout = 0.3;
    cfg.train.test_every = 5;
    let a = run::train(&cfg, &mut |_| {}).unwrap();
    let b = run::train(&cfg, &mut |_| {}).unwrap();
    assert_eq!(csv_bytes(epochs_table(&a)), csv_bytes(epochs_table(&b)));

    let mut probed = cfg.clone();
    probed.probe.checkpoints = vec![0, 10, 25];
    probed.probe.probe_trials = 20;
    let c = run::train(&probed, &mut |_| {}).unwrap();
    assert_eq!(csv_bytes(epochs_table(&a)), csv_bytes(epochs_table(&c)));
    let d = run::train(&probed, &mut |_| {}).unwrap();
    assert_eq!(
        csv_bytes(probe_table(&c.probe_records)),
        csv_bytes(probe_table(&d.probe_records))
    );
    // 3 checkpoints x 20 trials x 2 receivers x 2 bits, at least the step-2 messages.
    assert!(
        c.probe_records.len() >= 3 * 20 * 2 * 2,
        "{}",
        c.probe_records.len()
    );

    let mut other = cfg.clone();
    other.seed += 1;
    let e = run::train(&other, &mut |_| {}).unwrap();
    assert_ne!(csv_bytes(epochs_table(&a)), csv_bytes(epochs_table(&e)));
}
