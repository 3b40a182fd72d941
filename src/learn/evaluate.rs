//! The message evaluation of a flat trainer: greedy test trials with its current weights,
//! summarised by the statistics of [`crate::probe::messages`].

use std::collections::BTreeMap;

use candle_core::Device;

use super::rollout::rollout;
use super::Trainer;
use crate::episode::{to_host, Mode};
use crate::error::Result;
use crate::game::Game;
use crate::model::QNet;
use crate::probe::messages::{message_eval_of_counts, message_symbol, MessageEval};
use crate::rng::Rng;

/// Play at least `trials` greedy test trials (whole batches of the config's size) of `game`
/// with the trainer's current weights and summarise the step-1 messages; with
/// `permutations > 0` also test their lever information by permutation. None if the game
/// has no channel or not two agents.
pub fn evaluate_messages(
    trainer: &Trainer,
    game: &mut dyn Game,
    trials: usize,
    permutations: usize,
    rng: &mut Rng,
) -> Result<Option<MessageEval>> {
    let c = trainer.qnet_cfg.comm_bits;
    let n = game.info().n_agents;
    if c == 0 || n != 2 {
        return Ok(None);
    }
    let pull = game.info().pull_action;
    let device = Device::Cpu;
    let net = QNet::new(&trainer.qnet_cfg, &mut trainer.params.detached())?;
    let mut counts = vec![BTreeMap::new(); n];
    let (mut played, mut wins) = (0usize, 0usize);
    let (mut eq_n, mut eq_win, mut ne_n, mut ne_win, mut early) = (0, 0, 0, 0, 0);
    while played < trials {
        let ep = rollout(&net, game, &trainer.settings, Mode::Test, rng, &device)?;
        let b = ep.batch;
        let sent = to_host(ep.steps[0].sent.as_ref().expect("a channel has messages"))?;
        for trial in 0..b {
            let levers = [ep.levers[trial * n], ep.levers[trial * n + 1]];
            for (agent, table) in counts.iter_mut().enumerate() {
                let symbol =
                    message_symbol(&sent[(agent * b + trial) * c..(agent * b + trial + 1) * c]);
                *table.entry((levers[agent], symbol)).or_insert(0u64) += 1;
            }
            let win = ep.returns[trial] > 0.0;
            wins += usize::from(win);
            if levers[0] == levers[1] {
                eq_n += 1;
                eq_win += usize::from(win);
            } else {
                ne_n += 1;
                ne_win += usize::from(win);
                let near = if levers[0] < levers[1] { 0 } else { 1 };
                // Step L + 1 is ep.steps[L] (steps are 1-based, the vector 0-based).
                let at = levers[near] as usize;
                let pulled = ep
                    .steps
                    .get(at)
                    .is_some_and(|s| s.alive[trial] && Some(s.actions[near * b + trial]) == pull);
                early += usize::from(pulled);
            }
        }
        played += b;
    }
    let frac = |k: usize, m: usize| (m > 0).then(|| k as f64 / m as f64);
    let mut eval = message_eval_of_counts(trainer.epoch, played, wins, counts, permutations, rng);
    eval.success_equal = frac(eq_win, eq_n);
    eval.success_unequal = frac(ne_win, ne_n);
    eval.early_pull_rate = if pull.is_some() {
        frac(early, ne_n)
    } else {
        None
    };
    Ok(Some(eval))
}
