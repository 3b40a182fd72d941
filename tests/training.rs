//! A seeded training run learns: flat DIAL with a small network (LSTM-96) solves the long-term
//! communication test (paper Table 1 c), which needs a protocol for the lever positions.

use dlg_analyze::{run, Config};

#[test]
fn dial_learns_the_long_term_communication_test() {
    let cfg = Config::from_toml(
        r#"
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
"#,
        "training test",
    )
    .unwrap();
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
