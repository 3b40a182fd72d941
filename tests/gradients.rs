//! The gradient captured at a message (through the probe Var) against central finite
//! differences of the episode loss, with the same noise, dropout masks and actions.

mod common;

use candle_core::DType;
use dlg_analyze::config::Routing;
use dlg_analyze::episode::to_host;
use dlg_analyze::learn::{Perturb, Trainer};
use dlg_analyze::rng::rng_for;

/// Check every delivered element of the step-`step` messages with a sizeable gradient.
fn check_fd(game: &str, rnn: &str, dropout: f32, layers: usize) {
    let mut cfg = common::small(game, rnn, 16, 4, 1);
    cfg.model.dropout = dropout;
    cfg.model.layers = layers;
    check_fd_config(game, &cfg);
}

fn check_fd_config(game: &str, cfg: &dlg_analyze::Config) {
    let mut trainer = Trainer::with_dtype(cfg, DType::F64).unwrap();
    let rng0 = rng_for(123, 9);
    let (ep, loss) = trainer.episode_loss(&mut rng0.clone(), None).unwrap();
    let grads = trainer.net.backward(&loss).unwrap();
    let mut checked = 0;
    for s in 1..ep.steps.len() {
        let step = &ep.steps[s];
        let Some(p) = &step.probe else { continue };
        let g = grads.get(p.as_tensor()).map(|g| to_host(g).unwrap());
        let Some(g) = g else { continue };
        let c = g.len() / step.delivered.len();
        for row in 0..step.delivered.len() {
            if !step.delivered[row] {
                assert!(g[row * c..(row + 1) * c].iter().all(|&x| x == 0.0));
                continue;
            }
            for bit in 0..c {
                let analytic = g[row * c + bit] as f64;
                let h = 1e-4;
                let mut loss_at = |delta: f64| {
                    let perturb = Perturb {
                        step: s + 1,
                        row,
                        bit,
                        delta,
                    };
                    let (ep2, l) = trainer
                        .episode_loss(&mut rng0.clone(), Some(perturb))
                        .unwrap();
                    let same_actions = ep2.steps.len() == ep.steps.len()
                        && ep2
                            .steps
                            .iter()
                            .zip(&ep.steps)
                            .all(|(a, b)| a.actions == b.actions);
                    (
                        same_actions,
                        l.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap(),
                    )
                };
                let (ok_p, lp) = loss_at(h);
                let (ok_m, lm) = loss_at(-h);
                if !(ok_p && ok_m) {
                    continue; // the perturbation changed a greedy choice: not differentiable here
                }
                let fd = (lp - lm) / (2.0 * h);
                let scale = analytic.abs().max(fd.abs());
                if scale < 1e-6 {
                    continue;
                }
                let rel = (fd - analytic).abs() / scale;
                assert!(
                    rel < 1e-3,
                    "{game}: step {} row {row} bit {bit}: probe {analytic:e} vs finite difference {fd:e} (rel {rel:e})",
                    s + 1
                );
                checked += 1;
            }
        }
    }
    assert!(
        checked >= 4,
        "{game}: only {checked} message elements could be checked"
    );
}

#[test]
fn probe_gradient_matches_finite_differences_waiting_lstm() {
    check_fd("waiting", "lstm", 0.0, 1);
}

#[test]
fn probe_gradient_matches_finite_differences_dlg_gru_dropout_two_layers() {
    check_fd("dlg", "gru", 0.3, 2);
}

#[test]
fn probe_gradient_matches_finite_differences_no_limit_lstm_dropout() {
    check_fd("no-limit", "lstm", 0.5, 1);
}

/// Paper routing (the reference code's rule, `comm_available_paper` of the DLG) keeps the
/// forward pass and multiplies every message gradient by the availability on the episode's
/// *final* positions: it survives only in trials where neither agent ever walked during the
/// rollout (agents keep acting after their trial ended). With batch norm on, as in the
/// analyses, trials are coupled, so kept gradients may change; the last step's are exact,
/// since no later message can carry a masked gradient back into them.
#[test]
fn paper_routing_zeroes_message_gradients_of_trials_where_an_agent_walked() {
    const FORWARD: usize = 1;
    let mut cfg = common::small("dlg", "lstm", 16, 16, 1);
    cfg.train.epsilon = 0.5; // walk in some trials, stay in others
    assert!(
        cfg.model.batch_norm,
        "the analyses' networks use batch norm"
    );
    let mut correct = Trainer::with_dtype(&cfg, DType::F64).unwrap();
    cfg.train.routing = Routing::Paper;
    let mut paper = Trainer::with_dtype(&cfg, DType::F64).unwrap();
    let rng0 = rng_for(5, 1);
    let (ep_c, loss_c) = correct.episode_loss(&mut rng0.clone(), None).unwrap();
    let (ep_p, loss_p) = paper.episode_loss(&mut rng0.clone(), None).unwrap();
    assert_eq!(
        loss_c.to_scalar::<f64>().unwrap(),
        loss_p.to_scalar::<f64>().unwrap(),
        "the forward pass must not change"
    );
    let g_c = correct.net.backward(&loss_c).unwrap();
    let g_p = paper.net.backward(&loss_p).unwrap();
    let (b, c) = (ep_c.batch, 2);
    // The final state's availability: both agents of the trial still on tile 1.
    let stayed: Vec<bool> = (0..b)
        .map(|trial| {
            (0..2).all(|agent| {
                ep_c.steps
                    .iter()
                    .all(|st| st.actions[agent * b + trial] != FORWARD)
            })
        })
        .collect();
    assert!(
        stayed.iter().any(|&s| s) && stayed.iter().any(|&s| !s),
        "some trials walked, some stayed: {stayed:?}"
    );
    let last = ep_c.steps.len() - 1;
    let (mut zeroed_live, mut kept_live, mut exact) = (0, 0, 0);
    for s in 1..ep_c.steps.len() {
        let grad = |g: &candle_core::backprop::GradStore, ep: &dlg_analyze::episode::Episode| {
            let p = ep.steps[s].probe.as_ref().unwrap();
            g.get(p.as_tensor()).map(|t| to_host(t).unwrap())
        };
        let (Some(gc), Some(gp)) = (grad(&g_c, &ep_c), grad(&g_p, &ep_p)) else {
            continue;
        };
        for row in 0..2 * b {
            let trial = row % b;
            for bit in 0..c {
                let (x, y) = (gc[row * c + bit], gp[row * c + bit]);
                if !stayed[trial] {
                    assert_eq!(
                        y,
                        0.0,
                        "paper routing must zero step {} trial {trial} (an agent walked)",
                        s + 1
                    );
                    zeroed_live += usize::from(x != 0.0);
                } else {
                    kept_live += usize::from(y != 0.0);
                }
                if s == last {
                    let want = if stayed[trial] { x } else { 0.0 };
                    assert!(
                        (y - want).abs() <= 1e-6 * x.abs().max(1e-12),
                        "last step, trial {trial}: paper {y:e} vs correct x mask {want:e}"
                    );
                    exact += 1;
                }
            }
        }
    }
    assert!(
        zeroed_live > 0,
        "paper routing zeroes gradients that correct routing delivers"
    );
    assert!(kept_live > 0, "paper routing keeps the trials that stayed");
    assert!(exact > 0, "the last step has message gradients");
}

/// A probe of `probe_trials` trials counts exactly those trials in its statistics, also when
/// the last batch reaches beyond them (50 trials at batch 4: 13 batches, the last one cut to 2 trials).
#[test]
fn probe_statistics_cover_exactly_the_probe_trials() {
    let mut cfg = common::small("waiting", "lstm", 16, 4, 1);
    cfg.probe.probe_trials = 50;
    let mut trainer = Trainer::new(&cfg).unwrap();
    let (records, stats) = trainer.probe().unwrap();
    assert!(records.iter().all(|r| r.trial < 50));
    assert!(
        records.iter().any(|r| r.trial >= 48),
        "the last batch is used"
    );
    assert_eq!(stats.all.count, records.len() as u64);
}

/// The switch riddle: n = 3 agents, each message routed from the previous day's visitor
/// (possibly the receiver itself) through the game's sender choice.
#[test]
fn probe_gradient_matches_finite_differences_switch_gru_two_layers() {
    for agents in [3, 4] {
        let mut cfg = common::small("switch", "gru", 16, 12, 1);
        cfg.agents = Some(agents);
        cfg.model.layers = 2;
        cfg.model.comm_bits = 1;
        cfg.train.gamma = 1.0;
        // Explore, so that greedy first-day tells of an untrained net do not end every trial.
        cfg.train.epsilon = 0.5;
        check_fd_config(&format!("switch n = {agents}"), &cfg);
    }
}

/// The message gradient split by loss step (`probe::gradflow`): the per-step contributions
/// add up to the total gradient, vanish for loss steps before the delivery, and each matches
/// a central finite difference of its own step's loss term.
fn check_flow(game: &str, rnn: &str) {
    let cfg = common::small(game, rnn, 16, 4, 1);
    let mut trainer = Trainer::with_dtype(&cfg, DType::F64).unwrap();
    let net = trainer.flow_net().unwrap();
    let rng0 = rng_for(321, 4);
    // The tensor-op network the probe runs computes the training network's loss.
    let (_, fused_loss) = trainer.episode_loss(&mut rng0.clone(), None).unwrap();
    let (ep, flow) = trainer.episode_flow(&net, &mut rng0.clone(), 0).unwrap();
    let (_, terms) = trainer
        .episode_step_terms(&net, &mut rng0.clone(), None)
        .unwrap();
    let fused_loss = fused_loss.to_scalar::<f64>().unwrap();
    let split: f64 = terms
        .iter()
        .map(|t| t.loss.to_scalar::<f64>().unwrap())
        .sum();
    assert!(
        (split - fused_loss).abs() <= 1e-9 * fused_loss.abs(),
        "{game}: summed step terms {split:e} vs the training loss {fused_loss:e}"
    );
    let (mut summed, mut checked) = (0, 0);
    for s in 1..ep.steps.len() {
        let Some(total) = &flow.total[s] else {
            continue;
        };
        let c = total.len() / ep.steps[s].delivered.len();
        for (i, &tot) in total.iter().enumerate() {
            let parts: Vec<f64> = flow
                .by_loss_step
                .iter()
                .map(|by| by[s].as_ref().unwrap()[i] as f64)
                .collect();
            for (t, &x) in parts.iter().enumerate().take(s) {
                assert_eq!(
                    x,
                    0.0,
                    "{game}: loss step {} before delivery {}",
                    t + 1,
                    s + 1
                );
            }
            let sum: f64 = parts.iter().sum();
            let tot = tot as f64;
            if tot.abs() > 1e-9 {
                assert!(
                    (sum - tot).abs() <= 1e-5 * tot.abs(),
                    "{game}: step {} element {i}: contributions sum to {sum:e}, total {tot:e}",
                    s + 1
                );
                summed += 1;
            }
        }
        // Finite differences of every step's loss term, for the first delivered row's bits.
        let Some(row) = ep.steps[s].delivered.iter().position(|&d| d) else {
            continue;
        };
        for bit in 0..c {
            let h = 1e-4;
            let mut terms_at = |delta: f64| {
                let perturb = Perturb {
                    step: s + 1,
                    row,
                    bit,
                    delta,
                };
                let (ep2, terms) = trainer
                    .episode_step_terms(&net, &mut rng0.clone(), Some(perturb))
                    .unwrap();
                let same = ep2.steps.len() == ep.steps.len()
                    && ep2
                        .steps
                        .iter()
                        .zip(&ep.steps)
                        .all(|(a, b)| a.actions == b.actions);
                let losses: Vec<f64> = terms
                    .iter()
                    .map(|t| t.loss.to_scalar::<f64>().unwrap())
                    .collect();
                (same, losses)
            };
            let (ok_p, lp) = terms_at(h);
            let (ok_m, lm) = terms_at(-h);
            if !(ok_p && ok_m) {
                continue;
            }
            for t in 0..lp.len() {
                let analytic = flow.by_loss_step[t][s].as_ref().unwrap()[row * c + bit] as f64;
                let fd = (lp[t] - lm[t]) / (2.0 * h);
                let scale = analytic.abs().max(fd.abs());
                if scale < 1e-7 {
                    continue;
                }
                let rel = (fd - analytic).abs() / scale;
                assert!(
                    rel < 1e-3,
                    "{game}: message of step {} row {row} bit {bit}, loss step {}: {analytic:e} vs finite difference {fd:e}",
                    s + 1,
                    t + 1
                );
                checked += 1;
            }
        }
    }
    assert!(summed >= 8, "{game}: only {summed} elements summed");
    assert!(checked >= 4, "{game}: only {checked} contributions checked");
}

#[test]
fn gradient_by_loss_step_sums_to_total_and_matches_finite_differences_dlg_gru() {
    check_flow("dlg", "gru");
}

#[test]
fn gradient_by_loss_step_sums_to_total_and_matches_finite_differences_waiting_lstm() {
    check_flow("waiting", "lstm");
}

/// The Jacobian-vector products behind the hidden-state Jacobian norms: d (u . h_t) / d
/// message, with `u` on one agent's rows, against finite differences of `u . h_t`.
#[test]
fn hidden_state_jacobian_products_match_finite_differences() {
    use dlg_analyze::probe::gradflow::agent_direction;
    use dlg_analyze::probe::probe_gradients;
    for (game, rnn) in [("dlg", "gru"), ("waiting", "lstm")] {
        let cfg = common::small(game, rnn, 16, 4, 1);
        let mut trainer = Trainer::with_dtype(&cfg, DType::F64).unwrap();
        let net = trainer.flow_net().unwrap();
        let rng0 = rng_for(99, 2);
        let (ep, _) = trainer
            .episode_step_terms(&net, &mut rng0.clone(), None)
            .unwrap();
        let b = ep.batch;
        let last = ep.steps.len() - 1;
        let mut urng = rng_for(1, 1);
        let mut checked = 0;
        for agent in 0..2 {
            let u = agent_direction(&net, &ep, agent, &mut urng).unwrap();
            let proj = (&ep.steps[last].hidden * &u).unwrap().sum_all().unwrap();
            let g = probe_gradients(&ep, &net.backward_inputs(&proj).unwrap()).unwrap();
            for (s, gs) in g.iter().enumerate().take(last + 1).skip(1) {
                let Some(gs) = gs else { continue };
                let c = gs.len() / (2 * b);
                // The receiver's first delivered row of this agent.
                let Some(row) = (agent * b..(agent + 1) * b).find(|&r| ep.steps[s].delivered[r])
                else {
                    continue;
                };
                for bit in 0..c {
                    let h = 1e-4;
                    let mut proj_at = |delta: f64| {
                        let perturb = Perturb {
                            step: s + 1,
                            row,
                            bit,
                            delta,
                        };
                        let (ep2, _) = trainer
                            .episode_step_terms(&net, &mut rng0.clone(), Some(perturb))
                            .unwrap();
                        let same = ep2.steps.len() == ep.steps.len()
                            && ep2
                                .steps
                                .iter()
                                .zip(&ep.steps)
                                .all(|(a, b)| a.actions == b.actions);
                        // In f64: the host copies are f32, too coarse for the difference.
                        let p = (&ep2.steps[last].hidden * &u)
                            .unwrap()
                            .sum_all()
                            .unwrap()
                            .to_scalar::<f64>()
                            .unwrap();
                        (same, p)
                    };
                    let (ok_p, pp) = proj_at(h);
                    let (ok_m, pm) = proj_at(-h);
                    if !(ok_p && ok_m) {
                        continue;
                    }
                    let fd = (pp - pm) / (2.0 * h);
                    let analytic = gs[row * c + bit] as f64;
                    let scale = analytic.abs().max(fd.abs());
                    if scale < 1e-7 {
                        continue;
                    }
                    let rel = (fd - analytic).abs() / scale;
                    assert!(
                        rel < 1e-3,
                        "{game}: d(u.h_{})/d message of step {} row {row} bit {bit}: {analytic:e} vs {fd:e}",
                        last + 1,
                        s + 1
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked >= 2, "{game}: only {checked} products checked");
    }
}
