//! RIAL (docs/reference-code.md §3.2) and imitation learning (docs/reference-code.md §4.2): message Q-values get exactly their own TD
//! errors and nothing from other agents; imitation episodes take exactly the expert's actions
//! and messages; the lever-message mutual information and the naive baseline on hand cases.

use std::collections::BTreeMap;

use candle_core::DType;
use dlg_analyze::config::{Algorithm, Imitation};
use dlg_analyze::episode::Mode;
use dlg_analyze::game::{dlg_lever_distribution, Dlg, Game};
use dlg_analyze::learn::dial::td_targets;
use dlg_analyze::learn::rial::target_values;
use dlg_analyze::learn::rollout::{rollout, target_max_q};
use dlg_analyze::learn::Trainer;
use dlg_analyze::model::QNet;
use dlg_analyze::probe::messages::{mi_bias_bits, mutual_information_bits};
use dlg_analyze::rng::rng_for;
use dlg_analyze::{run, Config};

fn dlg(algorithm: &str, imitation: &str) -> Config {
    let text = format!(
        r#"
game = "dlg"
seed = 3
epochs = 20
batch = 16
[model]
rnn = "lstm"
hidden = 24
layers = 1
dropout = 0.0
comm_bits = 3
[dru]
sigma = 2.0
[train]
gamma = 0.6
epsilon = 0.3
learning_rate = 1e-3
algorithm = "{algorithm}"
imitation = "{imitation}"
"#
    );
    Config::from_toml(&text, "rial test").unwrap()
}

/// The gradient of the summed TD loss w.r.t. the bias of the output layer, split into the
/// environment-action part and the message part, against the TD errors computed by hand from
/// the episode's records: d loss / d bias_k = sum of (Q - y) over the terms whose output is k.
fn bias_grad_and_td_sums(cfg: &Config) -> (Vec<f64>, Vec<f64>) {
    let mut trainer = Trainer::with_dtype(cfg, DType::F64).unwrap();
    let (ep, loss) = trainer
        .episode_loss(&mut rng_for(11, 9), None)
        .expect("episode");
    let grads = trainer.net.backward(&loss).unwrap();
    let i = trainer
        .params
        .names
        .iter()
        .position(|n| n == "head.2.bias")
        .unwrap();
    let g: Vec<f64> = grads
        .get(trainer.params.vars[i].as_tensor())
        .unwrap()
        .to_vec1()
        .unwrap();
    // Before the first update the target network equals the online one.
    let target = QNet::new(&trainer.qnet_cfg, &mut trainer.params.snapshot().unwrap()).unwrap();
    let v = target_values(&target, &ep, &candle_core::Device::Cpu).unwrap();
    let (a_n, c) = (trainer.qnet_cfg.n_actions, trainer.qnet_cfg.comm_bits);
    let b = ep.batch;
    let mut sums = vec![0f64; a_n + c];
    for (s, step) in ep.steps.iter().enumerate() {
        #[allow(clippy::needless_range_loop)] // `row` indexes several per-row arrays
        for row in 0..ep.n_agents * b {
            let trial = row % b;
            if !step.alive[trial] {
                continue;
            }
            let y = step.rewards[row] as f64
                + if step.terminal[trial] {
                    0.0
                } else {
                    cfg.train.gamma as f64 * v[s + 1][row] as f64
                };
            let a = step.actions[row];
            sums[a] += step.q_host[row * a_n + a] as f64 - y;
            if let Some(r) = &step.rial {
                if r.sends[row] {
                    let m = r.symbols[row];
                    sums[a_n + m] += r.q_host[row * c + m] as f64 - y;
                }
            }
        }
    }
    (g, sums)
}

#[test]
fn rial_message_q_values_get_exactly_their_own_td_errors() {
    let (g, sums) = bias_grad_and_td_sums(&dlg("rial", "none"));
    for (k, (x, y)) in g.iter().zip(&sums).enumerate() {
        assert!(
            // The episode's Q-values and targets are kept on the host as f32.
            (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
            "output {k}: gradient {x} vs TD sum {y}"
        );
    }
    // The message outputs do get TD updates.
    assert!(g[3..].iter().any(|x| x.abs() > 1e-6), "{g:?}");
}

/// DIAL's message outputs have no TD error of their own: all their gradient comes from the
/// receivers through the channel. The noise is additive and the channel a permutation of the
/// senders, so the bias gradient of message bit k is exactly the sum, over every delivered
/// message of the episode, of the gradient at the receiver's probe for bit k.
#[test]
fn dial_message_logits_get_exactly_the_gradients_at_their_receivers() {
    let cfg = dlg("dial", "none");
    let mut trainer = Trainer::with_dtype(&cfg, DType::F64).unwrap();
    let (ep, loss) = trainer.episode_loss(&mut rng_for(11, 9), None).unwrap();
    let grads = trainer.net.backward(&loss).unwrap();
    let i = trainer
        .params
        .names
        .iter()
        .position(|n| n == "head.2.bias")
        .unwrap();
    let g: Vec<f64> = grads
        .get(trainer.params.vars[i].as_tensor())
        .unwrap()
        .to_vec1()
        .unwrap();
    let (a_n, c) = (trainer.qnet_cfg.n_actions, trainer.qnet_cfg.comm_bits);
    let mut at_receivers = vec![0f64; c];
    for step in &ep.steps {
        let Some(p) = &step.probe else { continue };
        let Some(pg) = grads.get(p.as_tensor()) else {
            continue;
        };
        let pg: Vec<f64> = pg.flatten_all().unwrap().to_vec1().unwrap();
        for (k, sum) in at_receivers.iter_mut().enumerate() {
            *sum += pg.iter().skip(k).step_by(c).sum::<f64>();
        }
    }
    assert!(
        at_receivers.iter().any(|x| x.abs() > 1e-5),
        "{at_receivers:?}"
    );
    for k in 0..c {
        let (x, y) = (g[a_n + k], at_receivers[k]);
        assert!(
            (x - y).abs() <= 1e-9 * (1.0 + y.abs()),
            "message bit {k}: bias gradient {x} vs sum at the receivers {y}"
        );
    }
}

#[test]
fn no_gradient_crosses_agents_in_rial() {
    let mut cfg = dlg("rial", "none");
    cfg.epochs = 3;
    let r = run::train(&cfg, &mut |_| {}).unwrap();
    for e in &r.epochs {
        let g = &e.stats.grads.all;
        assert!(g.count > 0, "messages are delivered");
        assert_eq!(
            g.nonzero, 0,
            "epoch {}: a gradient reached a sender",
            e.stats.epoch
        );
    }
    let d = run::train(&dlg("dial", "none"), &mut |_| {}).unwrap();
    assert!(d.epochs.iter().any(|e| e.stats.grads.all.nonzero > 0));
}

/// DIAL's TD targets on a hand case: trial 0 runs on (bootstrap), trial 1 ends at this step
/// (its reward only), trial 2 had ended before (no target, no loss). Two agents, rows
/// `agent * 3 + trial`.
#[test]
fn dial_td_targets_bootstrap_only_running_trials_and_drop_ended_ones() {
    let rewards = [0.5, 1.0, 0.0, -0.25, 1.0, 0.0];
    let alive = [true, true, false];
    let terminal = [false, true, true];
    let next_max = [2.0, 7.0, 9.0, -1.5, 7.0, 9.0];
    let (y, w) = td_targets(&rewards, &alive, &terminal, Some(&next_max), 0.6);
    let want_y = [0.5 + 0.6 * 2.0, 1.0, 0.0, -0.25 - 0.6 * 1.5, 1.0, 0.0];
    for (row, (&got, want)) in y.iter().zip(want_y).enumerate() {
        assert!(
            (got - want).abs() < 1e-6,
            "row {row}: target {got}, want {want}"
        );
    }
    assert_eq!(w, [1.0, 1.0, 0.0, 1.0, 1.0, 0.0]);
    // The last step of an episode ends every running trial: no next step is needed.
    let (y, w) = td_targets(&[1.0, 0.0], &[true], &[true], None, 0.9);
    assert_eq!((y, w), (vec![1.0, 0.0], vec![1.0, 1.0]));
}

/// DIAL's environment-action outputs: the gradient of the summed TD loss w.r.t. their biases is
/// the sum of (Q - y) over the transitions that took each action, with y computed here by hand
/// (r + gamma * max Q_target(next) while a trial runs on, r at its terminal step, nothing from
/// the steps after a trial has ended) from the same episode. Noise-free channel, so that the
/// target network's bootstrap values can be recomputed exactly.
#[test]
fn dial_action_outputs_get_exactly_their_hand_computed_td_errors() {
    let mut cfg = dlg("dial", "none");
    cfg.dru.sigma = 0.0;
    let mut trainer = Trainer::with_dtype(&cfg, DType::F64).unwrap();
    let (ep, loss) = trainer.episode_loss(&mut rng_for(11, 9), None).unwrap();
    let grads = trainer.net.backward(&loss).unwrap();
    let i = trainer
        .params
        .names
        .iter()
        .position(|n| n == "head.2.bias")
        .unwrap();
    let g: Vec<f64> = grads
        .get(trainer.params.vars[i].as_tensor())
        .unwrap()
        .to_vec1()
        .unwrap();
    // Before the first update the target network equals the online one.
    let target = QNet::new(&trainer.qnet_cfg, &mut trainer.params.snapshot().unwrap()).unwrap();
    let v = target_max_q(
        &target,
        &ep,
        0.0,
        &mut rng_for(0, 0),
        &candle_core::Device::Cpu,
    )
    .unwrap();
    let a_n = trainer.qnet_cfg.n_actions;
    let b = ep.batch;
    let mut sums = vec![0f64; a_n];
    let (mut bootstrapped, mut ended_here, mut after_end) = (0, 0, 0);
    for (s, step) in ep.steps.iter().enumerate() {
        #[allow(clippy::needless_range_loop)] // `row` indexes several per-row arrays
        for row in 0..ep.n_agents * b {
            let trial = row % b;
            if !step.alive[trial] {
                after_end += 1;
                continue;
            }
            let y = if step.terminal[trial] {
                ended_here += 1;
                step.rewards[row] as f64
            } else {
                bootstrapped += 1;
                step.rewards[row] as f64 + cfg.train.gamma as f64 * v[s + 1][row] as f64
            };
            let a = step.actions[row];
            sums[a] += step.q_host[row * a_n + a] as f64 - y;
        }
    }
    assert!(
        bootstrapped > 0 && ended_here > 0 && after_end > 0,
        "the episode exercises every case: {bootstrapped} bootstrapped, {ended_here} terminal, \
         {after_end} after their trial's end"
    );
    for (k, (x, y)) in g.iter().zip(&sums).enumerate() {
        assert!(
            (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
            "action {k}: bias gradient {x} vs hand TD sum {y}"
        );
    }
}

/// Replay an episode's actions on a fresh game with its levers and check each against the
/// expert in the state where it was taken.
fn check_expert(ep: &dlg_analyze::episode::Episode, messages: bool) -> (usize, usize) {
    let b = ep.batch;
    let levers: Vec<[u32; 2]> = (0..b)
        .map(|t| [ep.levers[2 * t], ep.levers[2 * t + 1]])
        .collect();
    let mut game = Dlg::from_levers(8, true, &levers);
    let (mut msg_same, mut msg_total) = (0, 0);
    let mut rewards = vec![0f32; 2 * b];
    let mut terminal = vec![false; b];
    for step in &ep.steps {
        let mut joint = vec![0usize; 2 * b];
        for row in 0..2 * b {
            let (trial, agent) = (row % b, row / b);
            assert_eq!(
                Some(step.actions[row]),
                game.expert_action(trial, agent),
                "step {} trial {trial} agent {agent}",
                game.step_count()
            );
            let r = step.rial.as_ref().unwrap();
            msg_total += 1;
            msg_same += usize::from(r.symbols[row] == (levers[trial][agent] - 2) as usize);
            if messages {
                assert_eq!(r.symbols[row], (levers[trial][agent] - 2) as usize);
            }
            joint[trial * 2 + agent] = step.actions[row];
        }
        game.step(&joint, &mut rewards, &mut terminal);
    }
    (msg_same, msg_total)
}

#[test]
fn imitation_episodes_take_exactly_the_expert_actions_and_messages() {
    let mut cfg = dlg("rial", "actions+messages");
    cfg.train.epsilon = 1.0; // every own choice would be random
    let trainer = Trainer::new(&cfg).unwrap();
    let mut game = dlg_analyze::game::make_game(cfg.game, 8);
    let mut settings = trainer.settings;
    settings.imitate = Imitation::ActionsMessages;
    let mut rng = rng_for(5, 0);
    let ep = rollout(
        &trainer.net,
        game.as_mut(),
        &settings,
        Mode::Train,
        &mut rng,
        &candle_core::Device::Cpu,
    )
    .unwrap();
    check_expert(&ep, true);
    // The expert is optimal: every trial is won.
    assert!(ep.returns.iter().all(|&r| r == 1.0), "{:?}", ep.returns);

    // Imitating actions only: the expert's actions, the agents' own (here random) messages.
    settings.imitate = Imitation::Actions;
    let ep = rollout(
        &trainer.net,
        game.as_mut(),
        &settings,
        Mode::Train,
        &mut rng,
        &candle_core::Device::Cpu,
    )
    .unwrap();
    let (same, total) = check_expert(&ep, false);
    assert!(
        same < total,
        "random messages should differ from the expert's"
    );
}

#[test]
fn every_other_training_episode_imitates() {
    let cfg = dlg("dial", "actions");
    let mut trainer = Trainer::new(&cfg).unwrap();
    let mut pattern = Vec::new();
    for _ in 0..4 {
        pattern.push(trainer.imitation_now());
        let s = trainer.train_epoch().unwrap();
        // Imitation episodes are expert episodes: all won.
        if *pattern.last().unwrap() == Imitation::Actions {
            assert_eq!(s.train_success, 1.0);
        }
    }
    use Imitation::{Actions, None};
    assert_eq!(pattern, vec![None, Actions, None, Actions]);
}

#[test]
fn test_episodes_never_imitate() {
    let mut cfg = dlg("rial", "actions+messages");
    cfg.train.imitation_every = 1;
    cfg.epochs = 1;
    let mut trainer = Trainer::new(&cfg).unwrap();
    // An untrained greedy network does not play the expert's optimum in every trial.
    let s: f64 = (0..5).map(|_| trainer.test().unwrap()).sum::<f64>() / 5.0;
    assert!(s < 0.9, "test success {s}");
}

#[test]
fn mutual_information_on_hand_cases() {
    let table = |cells: &[((u32, u32), u64)]| cells.iter().copied().collect::<BTreeMap<_, _>>();
    // A perfect code of three equally likely levers: log2 3 bits.
    let perfect = table(&[((2, 1), 100), ((3, 2), 100), ((4, 4), 100)]);
    assert!((mutual_information_bits(&perfect) - 3f64.log2()).abs() < 1e-12);
    // The DLG's levers (1/2, 1/4, 1/4) with a perfect code: H(L) = 1.5 bits.
    let dlg_code = table(&[((2, 0), 200), ((3, 1), 100), ((4, 2), 100)]);
    assert!((mutual_information_bits(&dlg_code) - 1.5).abs() < 1e-12);
    // A constant message, or a message independent of the lever: 0.
    let constant = table(&[((2, 5), 200), ((3, 5), 100), ((4, 5), 100)]);
    assert_eq!(mutual_information_bits(&constant), 0.0);
    let independent = table(&[((2, 0), 50), ((2, 1), 50), ((3, 0), 25), ((3, 1), 25)]);
    assert!(mutual_information_bits(&independent).abs() < 1e-12);
    // Bias (3 - 1)(2 - 1) / (2 N ln 2) with N = 1000.
    let b = mi_bias_bits(&table(&[((2, 0), 500), ((3, 1), 250), ((4, 1), 250)]));
    assert!((b - 2.0 / (2000.0 * std::f64::consts::LN_2)).abs() < 1e-15);
}

#[test]
fn naive_baseline_is_the_chance_of_equal_levers_and_pull_on_arrival_gets_it() {
    let p = dlg_lever_distribution();
    assert_eq!(p, vec![(2, 0.5), (3, 0.25), (4, 0.25)]);
    let naive: f64 = p.iter().map(|(_, q)| q * q).sum();
    assert_eq!(naive, 0.375);
    // Play "walk and pull on arrival" on all 9 lever pairs: won iff the levers are equal.
    for l0 in 2..=4u32 {
        for l1 in 2..=4u32 {
            let mut g = Dlg::from_levers(8, true, &[[l0, l1]]);
            let (mut r, mut term) = (vec![0f32; 2], vec![false; 1]);
            let mut won = false;
            while !g.is_terminal(0) {
                let a: Vec<usize> = (0..2)
                    .map(|i| {
                        if g.step_count() == 1 {
                            0
                        } else if g.position(0, i) < g.lever(0, i) {
                            1
                        } else {
                            2
                        }
                    })
                    .collect();
                g.step(&a, &mut r, &mut term);
                won |= r[0] > 0.0;
            }
            assert_eq!(won, l0 == l1, "levers {l0}, {l1}");
        }
    }
}

#[test]
fn rial_and_imitation_settings_are_checked_with_their_names() {
    let err = |text: &str| Config::from_toml(text, "t").unwrap_err().to_string();
    let base = "game = \"dlg\"\nseed = 1\nepochs = 5\nbatch = 4\n";
    let e = err(&format!(
        "{base}[train]\nalgorithm = \"rial\"\nrouting = \"paper\"\n"
    ));
    assert!(e.contains("train.routing"), "{e}");
    let e = err(&format!(
        "{base}[train]\nimitation = \"actions+messages\"\n"
    ));
    assert!(e.contains("train.imitation"), "{e}");
    let e = err(&format!(
        "{base}[model]\ncomm_bits = 2\n[train]\nalgorithm = \"rial\"\nimitation = \"actions+messages\"\n"
    ));
    assert!(
        e.contains("model.comm_bits") && e.contains("at least 3"),
        "{e}"
    );
    let e = err(
        "game = \"waiting\"\nseed = 1\nepochs = 5\nbatch = 4\n[train]\nimitation = \"actions\"\n",
    );
    assert!(
        e.contains("train.imitation") && e.contains("waiting"),
        "{e}"
    );
    let e = err(&format!("{base}[train]\nalgorithm = \"rail\"\n"));
    assert!(e.contains("dial") && e.contains("rial"), "{e}");
    let e = err(&format!("{base}[train]\nimitation = \"all\"\n"));
    assert!(e.contains("actions+messages"), "{e}");
    // Defaults keep the old configuration text (run directories' config.toml unchanged).
    let text = Config::from_toml(base, "t").unwrap().to_toml();
    for key in ["algorithm", "imitation", "message_every", "message_trials"] {
        assert!(!text.contains(key), "{key} in\n{text}");
    }
    let c = dlg("rial", "actions+messages");
    assert_eq!(c.train.algorithm, Algorithm::Rial);
    let back = Config::from_toml(&c.to_toml(), "round trip").unwrap();
    assert_eq!(back, c);
}

#[test]
fn message_evaluations_do_not_change_the_training_trajectory() {
    let mut cfg = dlg("rial", "actions+messages");
    cfg.epochs = 12;
    let plain = run::train(&cfg, &mut |_| {}).unwrap();
    cfg.probe.message_every = 5;
    cfg.probe.message_trials = 40;
    let with = run::train(&cfg, &mut |_| {}).unwrap();
    let csv = |r: &run::RunResult| run::epochs_table(r).to_csv_bytes().unwrap();
    assert_eq!(csv(&plain), csv(&with));
    let epochs: Vec<usize> = with.message_evals.iter().map(|e| e.epoch).collect();
    assert_eq!(epochs, vec![0, 5, 10, 12]);
    for e in &with.message_evals {
        assert_eq!(e.trials, 48); // three whole batches of 16
        let per_sender: u64 = e.counts[0].values().sum();
        assert_eq!(per_sender, 48);
        assert!(e
            .mi_bits
            .iter()
            .all(|&m| (0.0..=3f64.log2() + 1e-9).contains(&m)));
    }
}
