//! Shared helpers of the integration tests.
#![allow(dead_code)]

use dlg_analyze::Config;

/// A small, fast configuration of `game` (all other values as in the analyses).
pub fn small(game: &str, rnn: &str, hidden: usize, batch: usize, epochs: usize) -> Config {
    let text = format!(
        r#"
game = "{game}"
seed = 7
epochs = {epochs}
batch = {batch}

[model]
rnn = "{rnn}"
hidden = {hidden}
layers = 1
dropout = 0.0
comm_bits = 2

[dru]
sigma = 2.0

[train]
gamma = 0.9
epsilon = 0.05
learning_rate = 5e-4
"#
    );
    Config::from_toml(&text, "test config").expect("valid test config")
}
