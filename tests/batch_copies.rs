//! The reference code's batch-copy gradient diagnostic (docs/reference-code.md §5.1, §9.3): its
//! rules on a rollout, the factor by which batch normalisation scales the message gradient of
//! a batch of copies (a hand-sized known answer), and on trained networks that this factor,
//! not the copies themselves, separates the paper's Figure 6 magnitudes from ours.

use candle_core::{DType, Device, Tensor, Var};
use dlg_analyze::config::Config;
use dlg_analyze::episode::Mode;
use dlg_analyze::experiments::hypothesis4::{H4Config, H4Settings};
use dlg_analyze::game::GameKind;
use dlg_analyze::learn::{rollout, Trainer};
use dlg_analyze::model::layers::BatchNorm;
use dlg_analyze::probe::step1::{step1_magnitudes, MagnitudeStats, PAPER_DIRECTION};
use dlg_analyze::rng::rng_for;
use dlg_analyze::run::{load_run, train, write_run};

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// d/dm_0 of `sum_i w_i * BN(sigmoid(m))_i` by autograd through the network's own layer.
fn bn_gradient(m: &[f64], w: &[f64], gamma: f64) -> f64 {
    let dev = Device::Cpu;
    let x = Var::from_vec(m.to_vec(), (m.len(), 1), &dev).unwrap();
    let bn = BatchNorm {
        gamma: Tensor::new(&[gamma], &dev).unwrap(),
        beta: Tensor::new(&[0f64], &dev).unwrap(),
        eps: 1e-5,
    };
    let y = bn.forward_sigmoid(x.as_tensor(), 1).unwrap();
    let w = Tensor::from_vec(w.to_vec(), (w.len(), 1), &dev).unwrap();
    let loss = (y * w).unwrap().sum_all().unwrap();
    let g = loss.backward().unwrap();
    g.get(x.as_tensor()).unwrap().to_vec2::<f64>().unwrap()[0][0]
}

/// The same derivative by hand: gamma / sqrt(var + eps) * (w_0 - mean w - xhat_0 mean(w xhat))
/// * sigmoid'(m_0), with the batch's biased variance of sigmoid(m).
fn bn_gradient_by_hand(m: &[f64], w: &[f64], gamma: f64) -> f64 {
    let n = m.len() as f64;
    let s: Vec<f64> = m.iter().map(|&x| sigmoid(x)).collect();
    let mu = s.iter().sum::<f64>() / n;
    let var = s.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / n;
    let xhat: Vec<f64> = s.iter().map(|x| (x - mu) / (var + 1e-5).sqrt()).collect();
    let w_mean = w.iter().sum::<f64>() / n;
    let wx_mean = w.iter().zip(&xhat).map(|(a, b)| a * b).sum::<f64>() / n;
    gamma / (var + 1e-5).sqrt() * (w[0] - w_mean - xhat[0] * wx_mean) * s[0] * (1.0 - s[0])
}

#[test]
fn a_batch_of_copies_divides_the_message_gradient_by_sqrt_eps() {
    // Trial 0's loss only (the reference records trial 0), a batch of four.
    let w = [1.0, 0.0, 0.0, 0.0];
    let gamma = 0.5;
    let ordinary = [0.3, -1.2, 2.0, 0.7];
    let copies = [0.3; 4];
    let (g_ord, g_copy) = (
        bn_gradient(&ordinary, &w, gamma),
        bn_gradient(&copies, &w, gamma),
    );
    let close = |a: f64, b: f64| assert!((a - b).abs() <= 1e-9 * b.abs(), "{a} vs {b}");
    close(g_ord, bn_gradient_by_hand(&ordinary, &w, gamma));
    close(g_copy, bn_gradient_by_hand(&copies, &w, gamma));
    // Copies: no variance, xhat = 0, so the gradient is gamma (1 - 1/4) sigmoid'(0.3) / sqrt(1e-5).
    let s = sigmoid(0.3);
    close(g_copy, gamma * 0.75 * s * (1.0 - s) / 1e-5f64.sqrt());
    // Our value turned into the reference's: the factor is sqrt(var + eps) / sqrt(eps) (the
    // batch's spread against the copies' none) times the ratio of the centred upstream terms.
    let sig: Vec<f64> = ordinary.iter().map(|&x| sigmoid(x)).collect();
    let mu = sig.iter().sum::<f64>() / 4.0;
    let var = sig.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / 4.0;
    let xhat0 = (sig[0] - mu) / (var + 1e-5).sqrt();
    let centred = 0.75 - xhat0 * xhat0 / 4.0;
    let factor = (var + 1e-5).sqrt() / 1e-5f64.sqrt() * (0.75 / centred);
    close(g_copy, g_ord * factor);
    assert!(factor > 50.0, "factor {factor}");
}

fn small_dlg() -> Config {
    let mut c = H4Config::load_default().unwrap().dlg;
    c.model.hidden = 16;
    c.batch = 8;
    c
}

#[test]
fn batch_copies_follow_trial_zero_without_noise() {
    let cfg = small_dlg();
    let trainer = Trainer::new(&cfg).unwrap();
    let mut game = cfg.make_game();
    let settings = dlg_analyze::learn::RolloutSettings {
        batch_copies: true,
        ..trainer.settings
    };
    let dev = Device::Cpu;
    let mut rng = rng_for(5, 99);
    for _ in 0..20 {
        let ep = rollout(
            &trainer.net,
            game.as_mut(),
            &settings,
            Mode::Train,
            &mut rng,
            &dev,
        )
        .unwrap();
        let b = ep.batch;
        for t in 0..b {
            assert_eq!(
                ep.levers[t * 2..t * 2 + 2],
                ep.levers[0..2],
                "levers of trial {t}"
            );
        }
        for step in &ep.steps {
            for row in 0..2 * b {
                assert_eq!(step.actions[row], step.actions[(row / b) * b], "row {row}");
            }
            if let Some(r) = &step.received {
                let r = r.to_dtype(DType::F32).unwrap().to_vec2::<f32>().unwrap();
                for row in 0..2 * b {
                    assert_eq!(r[row], r[(row / b) * b], "message of row {row}");
                }
            }
        }
    }
    // Ordinary batches differ across trials (the opposite, so the checks above can fail).
    let plain = rollout(
        &trainer.net,
        game.as_mut(),
        &trainer.settings,
        Mode::Train,
        &mut rng,
        &dev,
    )
    .unwrap();
    let r = plain.steps[1]
        .received
        .as_ref()
        .unwrap()
        .to_vec2::<f32>()
        .unwrap();
    assert!((1..plain.batch).any(|row| r[row] != r[0]));

    let mut other = small_dlg();
    other.game = GameKind::Memory;
    other.probe.batch_copy_episodes = 10;
    let err = other.validate().unwrap_err().to_string();
    assert!(err.contains("probe.batch_copy_episodes"), "{err}");
}

/// The long-term test of the paper's settings, 64 wide, to epoch 100, probed both ways there.
fn waiting(batch_norm: bool) -> (f64, f64) {
    let h = H4Config::load_builtin(H4Settings::Paper).unwrap();
    let mut c = h.waiting.clone();
    c.model.hidden = 64;
    c.model.batch_norm = batch_norm;
    c.epochs = 100;
    c.probe.checkpoints = vec![100];
    c.probe.at_test_success = None;
    c.probe.probe_trials = 500;
    c.probe.final_trials = 0;
    c.probe.batch_copy_episodes = 300;
    let r = train(&c, &mut |_| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    write_run(&run, "waiting", &r, false).unwrap();
    let back = load_run(&run).unwrap();
    assert_eq!(
        back.batch_copies, r.batch_copies,
        "batch_copies.csv read back"
    );
    assert_eq!(
        r.batch_copies.len(),
        2 * c.model.comm_bits * 300,
        "trial 0's step-1 messages: one record per copy episode, receiver and bit"
    );
    let mean = |records| {
        MagnitudeStats::of(&step1_magnitudes(records, 100, PAPER_DIRECTION, None))
            .unwrap()
            .mean_abs_nonzero
            .unwrap()
    };
    (mean(&r.probe_records), mean(&r.batch_copies))
}

#[test]
fn batch_normalisation_not_the_copies_makes_the_papers_magnitudes() {
    let (ordinary, copies) = waiting(true);
    assert!(
        copies / ordinary > 100.0,
        "with batch norm: ordinary {ordinary}, copies {copies}"
    );
    let (ordinary, copies) = waiting(false);
    let f = copies / ordinary;
    assert!(
        (0.2..5.0).contains(&f),
        "without batch norm: ordinary {ordinary}, copies {copies}"
    );
}
