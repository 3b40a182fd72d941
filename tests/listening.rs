//! Listening (do receivers act on the messages?) and the grades built on it: the sign test
//! against exact values, the comparison of two plays, every grade branch, and on trained
//! networks that a listening receiver loses success under shuffled messages while a receiver
//! whose message input is zeroed is graded none although its sender's messages are informative.

use dlg_analyze::config::Config;
use dlg_analyze::experiments::hypothesis4::H4Config;
use dlg_analyze::learn::Trainer;
use dlg_analyze::probe::listening::{sign_test_p, Grade, InterventionOutcome, TrialPlay};
use dlg_analyze::probe::messages::PROTOCOL_MI_ALPHA;
use dlg_analyze::run::final_evaluation;

fn close(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} vs {b}");
}

#[test]
fn sign_test_matches_exact_binomial_tails() {
    close(sign_test_p(0, 0), 1.0, 0.0);
    close(sign_test_p(5, 0), 1.0 / 32.0, 1e-12);
    // P(X >= 3 | n = 5) = (10 + 5 + 1) / 32.
    close(sign_test_p(3, 2), 0.5, 1e-12);
    close(sign_test_p(0, 7), 1.0, 1e-12);
    close(sign_test_p(10, 0), 1.0 / 1024.0, 1e-12);
    // P(X >= 60 | n = 100) = 0.028444 (binomial table).
    close(sign_test_p(60, 40), 0.028444, 1e-5);
}

fn play(won: bool, actions: &[usize]) -> TrialPlay {
    TrialPlay {
        won,
        actions: actions.to_vec(),
    }
}

#[test]
fn two_plays_are_compared_trial_by_trial() {
    let real = [
        play(true, &[0, 0, 2]),
        play(true, &[1, 0]),
        play(false, &[0, 1]),
        play(true, &[2, 2]),
    ];
    let under = [
        play(false, &[0, 1, 2]),
        play(true, &[1, 0]),
        play(true, &[0, 2]),
        play(false, &[2, 1]),
    ];
    let o = InterventionOutcome::compare(&real, &under);
    assert_eq!((o.wins, o.lost, o.gained), (2, 2, 1));
    close(o.success, 0.5, 0.0);
    close(o.action_change_share, 0.75, 0.0);
    close(o.p_drop, sign_test_p(2, 1), 0.0);
    let same = InterventionOutcome::compare(&real, &real);
    assert_eq!((same.lost, same.gained), (0, 0));
    close(same.action_change_share, 0.0, 0.0);
    close(same.p_drop, 1.0, 0.0);
}

#[test]
fn every_grade_branch_and_its_opposite() {
    let floor = 0.4375;
    assert_eq!(Grade::of(0.96, floor, true, true), Grade::Full);
    assert_eq!(
        Grade::of(0.96, floor, true, false),
        Grade::None,
        "no listening"
    );
    assert_eq!(Grade::of(0.94, floor, true, true), Grade::Partial);
    assert_eq!(
        Grade::of(0.94, floor, false, true),
        Grade::None,
        "uninformative"
    );
    assert_eq!(
        Grade::of(0.43, floor, true, true),
        Grade::None,
        "at the floor"
    );
    assert_eq!(Grade::of(0.60, floor, true, false), Grade::None);
}

/// The quick report's DLG settings: learns a partial protocol in 600 epochs.
fn quick_dlg(seed: u64) -> Config {
    let mut c = H4Config::load_default().unwrap().dlg;
    c.seed = seed;
    c.epochs = 600;
    c.model.hidden = 64;
    c.probe.checkpoints = Vec::new();
    c
}

fn trained(cfg: &Config) -> Trainer {
    let mut t = Trainer::new(cfg).unwrap();
    for _ in 0..cfg.epochs {
        t.train_epoch().unwrap();
    }
    t
}

#[test]
fn shuffled_messages_hurt_a_listener_and_a_deaf_receiver_is_graded_none() {
    let floor = 0.4375;
    let cfg = quick_dlg(1);
    let mut t = trained(&cfg);
    let e = final_evaluation(&t, &cfg).unwrap().unwrap();
    let l = e
        .listening
        .clone()
        .expect("the final evaluation measures listening");
    assert!(
        e.success > floor,
        "the seed learned something: {}",
        e.success
    );
    assert!(
        l.shuffled.success < e.success - 0.1,
        "shuffled {} vs real {}",
        l.shuffled.success,
        e.success
    );
    assert!(l.listening(), "{l:?}");
    assert!(l.shuffled.action_change_share > 0.1, "{l:?}");
    assert_ne!(e.grade(floor), Grade::None);

    // Deafen every receiver: the message input's weights and bias to zero.
    let mut zeroed = 0;
    for (name, var) in t.params.names.iter().zip(&t.params.vars) {
        if name.starts_with("msg.linear") {
            var.set(&var.as_tensor().zeros_like().unwrap()).unwrap();
            zeroed += 1;
        }
    }
    assert!(zeroed > 0, "the network has a message input");
    t.net = dlg_analyze::model::QNet::new(&t.qnet_cfg, &mut t.params.detached()).unwrap();
    let deaf = final_evaluation(&t, &cfg).unwrap().unwrap();
    let l = deaf.listening.clone().unwrap();
    assert!(
        deaf.mi_p_value.unwrap() < PROTOCOL_MI_ALPHA,
        "the senders still say which lever they have"
    );
    assert_eq!(l.shuffled.action_change_share, 0.0, "{l:?}");
    assert_eq!(l.constant.action_change_share, 0.0);
    assert_eq!(l.flipped.action_change_share, 0.0);
    assert!(!l.listening());
    assert_eq!(deaf.grade(floor), Grade::None);
}

#[test]
fn batch_coupling_widens_the_success_interval() {
    use dlg_analyze::probe::messages::message_eval_of_counts;
    let mut rng = dlg_analyze::rng::rng_for(1, 0);
    let mut e = message_eval_of_counts(0, 16, 8, vec![Default::default(); 2], 0, &mut rng);
    e.batch_size = 4;
    // Whole batches won or lost: the batch means vary as much as they can.
    e.batch_wins = vec![4, 0, 4, 0];
    // Batch means 1, 0, 1, 0: sample variance 1/3 against p (1 - p) / 4 = 1/16.
    close(e.design_effect().unwrap(), 16.0 / 3.0, 1e-12);
    let ci = e.batch_interval().unwrap();
    close(ci.lo, 0.0, 0.0);
    close(ci.hi, 1.0, 0.0);
    assert!(e.success_lo() <= e.success_interval().unwrap().lo);
    // Every batch like the whole: no spread between batches.
    e.batch_wins = vec![2, 2, 2, 2];
    close(e.design_effect().unwrap(), 0.0, 0.0);
    let ci = e.batch_interval().unwrap();
    close(ci.lo, 0.5, 1e-12);
    close(e.success_lo(), e.success_interval().unwrap().lo, 0.0);
}
