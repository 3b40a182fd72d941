//! The message evaluation of a flat trainer: greedy test trials with its current weights,
//! summarised by the statistics of [`crate::probe::messages`].

use std::collections::BTreeMap;

use candle_core::Device;

use super::rollout::{rollout, Intervention, RolloutSettings};
use super::Trainer;
use crate::episode::{to_host, Episode, Mode};
use crate::error::Result;
use crate::game::Game;
use crate::model::QNet;
use crate::probe::listening::{InterventionOutcome, Listening, TrialPlay};
use crate::probe::messages::{message_eval_of_counts, message_symbol, MessageEval};
use crate::rng::Rng;

/// Play at least `trials` greedy test trials (whole batches of the config's size) of `game`
/// with the trainer's current weights and summarise the step-1 messages; with
/// `permutations > 0` also test their lever information by permutation, and with `listen`
/// play the same trials again under each [`Intervention`] ([`Listening`]). None if the game
/// has no channel or not two agents.
pub fn evaluate_messages(
    trainer: &Trainer,
    game: &mut dyn Game,
    trials: usize,
    permutations: usize,
    rng: &mut Rng,
    listen: bool,
) -> Result<Option<MessageEval>> {
    let c = trainer.qnet_cfg.comm_bits;
    let n = game.info().n_agents;
    if c == 0 || n != 2 {
        return Ok(None);
    }
    let pull = game.info().pull_action;
    let net = QNet::new(&trainer.qnet_cfg, &mut trainer.params.detached())?;
    // The interventions replay the same trials from the same random state; the real play's
    // stream goes on to the permutation test as before.
    let replay = rng.clone();
    let mut counts = vec![BTreeMap::new(); n];
    let (mut eq_n, mut eq_win, mut ne_n, mut ne_win, mut early) = (0, 0, 0, 0, 0);
    let real = play(&net, game, &trainer.settings, trials, rng, |ep| {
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
        Ok(())
    })?;
    let wins = real.iter().filter(|p| p.won).count();
    let frac = |k: usize, m: usize| (m > 0).then(|| k as f64 / m as f64);
    let mut eval =
        message_eval_of_counts(trainer.epoch, real.len(), wins, counts, permutations, rng);
    eval.success_equal = frac(eq_win, eq_n);
    eval.success_unequal = frac(ne_win, ne_n);
    eval.early_pull_rate = if pull.is_some() {
        frac(early, ne_n)
    } else {
        None
    };
    let b = trainer.settings.batch;
    eval.batch_size = b;
    eval.batch_wins = real
        .chunks(b)
        .map(|c| c.iter().filter(|p| p.won).count() as u32)
        .collect();
    if listen {
        let symbol = most_sent_symbol(&eval.counts);
        let mut under = |i: Intervention| -> Result<InterventionOutcome> {
            let settings = RolloutSettings {
                intervention: Some(i),
                ..trainer.settings
            };
            let played = play(&net, game, &settings, trials, &mut replay.clone(), |_| {
                Ok(())
            })?;
            Ok(InterventionOutcome::compare(&real, &played))
        };
        eval.listening = Some(Listening {
            trials: real.len(),
            shuffled: under(Intervention::Shuffled)?,
            constant: under(Intervention::Constant(symbol))?,
            constant_symbol: symbol,
            flipped: under(Intervention::Flipped)?,
        });
    }
    Ok(Some(eval))
}

/// Play whole test batches until at least `trials` trials are played; `each` sees every
/// episode. Returns every trial as played.
fn play(
    net: &QNet,
    game: &mut dyn Game,
    settings: &RolloutSettings,
    trials: usize,
    rng: &mut Rng,
    mut each: impl FnMut(&Episode) -> Result<()>,
) -> Result<Vec<TrialPlay>> {
    let device = Device::Cpu;
    let mut plays = Vec::with_capacity(trials);
    while plays.len() < trials {
        let ep = rollout(net, game, settings, Mode::Test, rng, &device)?;
        each(&ep)?;
        plays.extend(trial_plays(&ep, |trial| ep.returns[trial] > 0.0));
    }
    Ok(plays)
}

/// Every trial of `ep` as played: `won`, and every agent's action at each step it was alive.
pub(crate) fn trial_plays(ep: &Episode, won: impl Fn(usize) -> bool) -> Vec<TrialPlay> {
    let rows = ep.n_agents * ep.batch;
    (0..ep.batch)
        .map(|trial| TrialPlay {
            won: won(trial),
            actions: ep
                .steps
                .iter()
                .filter(|s| s.alive[trial])
                .flat_map(|s| (trial..rows).step_by(ep.batch).map(|row| s.actions[row]))
                .collect(),
        })
        .collect()
}

/// The step-1 message pattern sent most often, over both senders (the smallest on a tie).
pub(crate) fn most_sent_symbol(counts: &[BTreeMap<(u32, u32), u64>]) -> u32 {
    let mut by_symbol: BTreeMap<u32, u64> = BTreeMap::new();
    for table in counts {
        for (&(_, symbol), &k) in table {
            *by_symbol.entry(symbol).or_insert(0) += k;
        }
    }
    by_symbol
        .into_iter()
        .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
        .map_or(0, |(symbol, _)| symbol)
}
