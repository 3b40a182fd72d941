//! The gradient at every input (`probe.input_gradients`, `probe::inputs`): the input probes'
//! gradients scattered to the ids they stand for give the embedding table's own gradient, on
//! the fused and the tensor-op network; the message gradients and the loss are the same with
//! and without the probes; a run records and reads back the statistics.

mod common;

use candle_core::DType;
use dlg_analyze::episode::to_host;
use dlg_analyze::learn::Trainer;
use dlg_analyze::rng::rng_for;

/// A tensor's elements in f64 (`to_host` gives f32).
fn host64(t: &candle_core::Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f64>()
        .unwrap()
}

fn table_gradient_is_the_scattered_input_probes(game: &str, rnn: &str, fused: bool) {
    let mut cfg = common::small(game, rnn, 16, 4, 1);
    cfg.model.fused = fused;
    cfg.model.dropout = 0.25;
    let mut trainer = Trainer::with_dtype(&cfg, DType::F64).unwrap();
    let rng0 = rng_for(123, 9);
    let (ep, loss) = trainer.episode_loss(&mut rng0.clone(), None).unwrap();
    let grads = trainer.net.backward(&loss).unwrap();
    let table = trainer
        .params
        .names
        .iter()
        .position(|n| n == "embed")
        .map(|i| &trainer.params.vars[i])
        .expect("the embedding table is a parameter");
    let want = host64(grads.get(table.as_tensor()).unwrap());

    trainer.settings.input_probes = true;
    let (ep2, loss2) = trainer.episode_loss(&mut rng0.clone(), None).unwrap();
    let grads2 = trainer.net.backward_inputs(&loss2).unwrap();
    let scalar = |l: &candle_core::Tensor| l.to_scalar::<f64>().unwrap();
    assert_eq!(scalar(&loss), scalar(&loss2), "the probes change no number");
    assert_eq!(ep.steps.len(), ep2.steps.len());

    let h = cfg.model.hidden;
    let mut got = vec![0f64; want.len()];
    for (s1, s2) in ep.steps.iter().zip(&ep2.steps) {
        assert_eq!(s1.actions, s2.actions);
        let msg = |s: &dlg_analyze::episode::StepRecord, g: &candle_core::backprop::GradStore| {
            s.probe
                .as_ref()
                .and_then(|p| g.get(p.as_tensor()))
                .map(|t| to_host(t).unwrap())
        };
        assert_eq!(msg(s1, &grads), msg(s2, &grads2), "the message gradients");
        let probe = s2
            .input_probe
            .as_ref()
            .expect("every step has an input probe");
        let g = host64(grads2.get(probe.as_tensor()).unwrap());
        let ids = s2.ids.flatten_all().unwrap().to_vec1::<u32>().unwrap();
        let k = ids.len() / s2.delivered.len();
        for (row, row_ids) in ids.chunks(k).enumerate() {
            let dx = &g[row * k * h..(row * k + 1) * h];
            for (col, &id) in row_ids.iter().enumerate() {
                // Every column of a row sums into one input, so all get the same gradient.
                let at = (row * k + col) * h;
                assert_eq!(&g[at..at + h], dx, "step row {row} column {col}");
                for (t, &x) in got[id as usize * h..(id as usize + 1) * h]
                    .iter_mut()
                    .zip(dx)
                {
                    *t += x;
                }
            }
        }
    }
    let scale = want.iter().fold(0f64, |m, &x| m.max(x.abs()));
    assert!(scale > 1e-6, "a gradient to compare: {scale}");
    for (i, (&w, &g)) in want.iter().zip(&got).enumerate() {
        assert!(
            (w - g).abs() <= 1e-12 * scale.max(1.0),
            "table element {i}: {w} from the table, {g} from the input probes"
        );
    }
}

#[test]
fn input_probes_sum_to_the_table_gradient_fused_lstm() {
    table_gradient_is_the_scattered_input_probes("dlg", "lstm", true);
}

#[test]
fn input_probes_sum_to_the_table_gradient_fused_gru_waiting() {
    table_gradient_is_the_scattered_input_probes("waiting", "gru", true);
}

#[test]
fn input_probes_sum_to_the_table_gradient_tensor_ops() {
    table_gradient_is_the_scattered_input_probes("dlg", "gru", false);
}

#[test]
fn a_run_records_input_gradients_over_its_probe_trials_and_reads_them_back() {
    let mut cfg = common::small("dlg", "gru", 16, 4, 20);
    cfg.probe.checkpoints = vec![0, 20];
    cfg.probe.probe_trials = 6; // two batches, the second cut to 2 trials
    cfg.probe.final_trials = 0;
    let plain = dlg_analyze::run::train(&cfg, &mut |_| {}).unwrap();
    cfg.probe.input_gradients = true;
    let r = dlg_analyze::run::train(&cfg, &mut |_| {}).unwrap();
    assert!(plain.input_gradients.is_empty());
    assert_eq!(plain.probe_records, r.probe_records, "the same records");
    assert_eq!(plain.probe_summaries, r.probe_summaries);
    let epochs: Vec<usize> = r.input_gradients.iter().map(|x| x.0).collect();
    assert_eq!(epochs, [0, 20]);
    for (_, g) in &r.input_gradients {
        // Step 1: every row of the 6 trials runs, 2 agents, 16 elements each, no message.
        assert_eq!(g.steps[0].embedded.count, 6 * 2 * 16);
        assert_eq!(g.steps[0].message.count, 0);
        assert!(g.steps[0].embedded.mean_abs().unwrap() > 0.0);
        // Step 2: the DLG delivers at most one message of 2 bits per running row.
        let m = g.steps[1].message.count;
        assert!(m > 0 && m <= 6 * 2 * 2, "{m}");
    }
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    dlg_analyze::run::write_run(&run_dir, "test", &r, false).unwrap();
    let back = dlg_analyze::run::load_run(&run_dir).unwrap();
    assert_eq!(back.input_gradients, r.input_gradients);
    let csv = std::fs::read_to_string(run_dir.join(dlg_analyze::run::INPUT_GRADIENTS)).unwrap();
    assert!(
        csv.starts_with("epoch,step,input,count,mean_abs,rms\n0,1,embedded,192,"),
        "{csv}"
    );
}

#[test]
fn input_gradients_with_the_flow_probe_is_refused_naming_the_field() {
    let mut cfg = common::small("dlg", "gru", 16, 4, 20);
    cfg.probe.input_gradients = true;
    cfg.probe.flow_directions = 2;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("probe.input_gradients"), "{e}");
    assert!(e.contains("probe.flow_directions"), "{e}");
    cfg.probe.flow_directions = 0;
    cfg.validate().unwrap();
}
