//! A seeded training run learns: flat DIAL with a small network (LSTM-96) solves the long-term
//! communication test (paper Table 1 c), which needs a protocol for the lever positions.

use dlg_analyze::{run, Config};

const WAITING_96: &str = r#"
game = "waiting"
seed = 1
epochs = 1000
batch = 32
[model]
rnn = "lstm"
hidden = 96
layers = 1
dropout = 0.0
comm_bits = 3
[dru]
sigma = 2.0
[train]
gamma = 0.6
epsilon = 0.05
learning_rate = 1e-3
"#;

#[test]
fn dial_learns_the_long_term_communication_test() {
    let cfg = Config::from_toml(WAITING_96, "training test").unwrap();
    let r = run::train(&cfg, &mut |_| {}).unwrap();
    let tests: Vec<f64> = r.epochs.iter().filter_map(|e| e.test_success).collect();
    let first = run::first_epoch_reaching(&r, 0.9);
    let last10 = tests[tests.len() - 10..].iter().sum::<f64>() / 10.0;
    assert!(
        first.is_some(),
        "never reached 0.9 test success; last tests {:?}",
        &tests[tests.len() - 10..]
    );
    assert!(last10 >= 0.85, "mean of the last 10 tests {last10}");
    // Without a protocol the best policy is 'pull on arrival' (0.375): the messages carry the lever.
    let early = tests[..5].iter().sum::<f64>() / 5.0;
    assert!(
        early < 0.6,
        "the untrained network should not already solve the game ({early})"
    );
}

/// `train.stop_at_success` ends the run `stop_patience` epochs after the first test reaching the
/// level, and the epochs it ran are those of the full run (stopping changes nothing before it).
#[test]
fn early_stop_ends_the_run_after_patience_and_keeps_the_trajectory() {
    let mut cfg = Config::from_toml(WAITING_96, "training test").unwrap();
    let full = run::train(&cfg, &mut |_| {}).unwrap();
    let first = run::first_epoch_reaching(&full, 0.9).expect("reaches 0.9 within 1000 epochs");
    assert!(first + 30 < cfg.epochs, "first reached 0.9 at {first}");
    cfg.train.stop_at_success = Some(0.9);
    cfg.train.stop_patience = 30;
    let stopped = run::train(&cfg, &mut |_| {}).unwrap();
    assert_eq!(stopped.epochs.len(), first + 30);
    for (a, b) in stopped.epochs.iter().zip(&full.epochs) {
        assert_eq!(
            a.stats.td_loss.to_bits(),
            b.stats.td_loss.to_bits(),
            "epoch {}",
            a.stats.epoch
        );
        assert_eq!(a.test_success, b.test_success);
    }
}
