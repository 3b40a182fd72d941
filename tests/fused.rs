//! Every fused kernel (`model::fused`) against the plain tensor-op version of the same
//! computation, forward values and gradients, to 1e-5 relative error: each kernel alone, and
//! the whole Q-network unrolled over several steps (LSTM with and without batch norm, two
//! layers, GRU) in f32 and f64.

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use dlg_analyze::model::layers::{BatchNorm, Linear};
use dlg_analyze::model::{Init, ParamSet, QNet, QNetConfig, RnnKind};
use dlg_analyze::rng::rng_for;
use rand::Rng as _;

const TOL: f64 = 1e-5;

fn host(x: &Tensor) -> Vec<f64> {
    x.flatten_all()
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap()
        .to_vec1()
        .unwrap()
}

/// max |a - b| / max(max |b|, 1e-12): relative to the scale of the reference.
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-12);
    a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

fn random(seed: u64, shape: &[usize], dtype: DType) -> Tensor {
    let mut rng = rng_for(seed, 7);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap()
}

/// A scalar loss with a gradient that differs per element.
fn weighted_sum(y: &Tensor, seed: u64) -> Tensor {
    let w = random(seed, y.dims(), y.dtype());
    (y * w).unwrap().sum_all().unwrap()
}

fn assert_close(what: &str, fused: &Tensor, reference: &Tensor) {
    let e = rel_err(&host(fused), &host(reference));
    assert!(e <= TOL, "{what}: relative error {e:e}");
}

fn grad(g: &GradStore, v: &Var) -> Tensor {
    g.get(v.as_tensor())
        .cloned()
        .unwrap_or_else(|| v.as_tensor().zeros_like().unwrap())
}

#[test]
fn fused_batch_norm_matches_tensor_ops() {
    for dtype in [DType::F32, DType::F64] {
        for (rows, f, groups) in [(64, 8, 2), (10, 3, 1), (96, 33, 3)] {
            let x = Var::from_tensor(&random(1, &[rows, f], dtype)).unwrap();
            let mut p = ParamSet::new(rng_for(2, 0), &Device::Cpu, dtype);
            let mut bn = BatchNorm::new(
                &mut p,
                "bn",
                f,
                Init::Uniform(0.5, 1.5),
                Init::Uniform(-1.0, 1.0),
            )
            .unwrap();
            let run = |bn: &BatchNorm| {
                let y = bn.forward(x.as_tensor(), groups).unwrap();
                let g = weighted_sum(&y, 3).backward().unwrap();
                (y, grad(&g, &x), grad(&g, &p.vars[0]), grad(&g, &p.vars[1]))
            };
            bn.fused = true;
            let a = run(&bn);
            bn.fused = false;
            let b = run(&bn);
            let case = format!("{dtype:?} rows {rows} f {f} groups {groups}");
            assert_close(&format!("{case} y"), &a.0, &b.0);
            assert_close(&format!("{case} dx"), &a.1, &b.1);
            assert_close(&format!("{case} dgamma"), &a.2, &b.2);
            assert_close(&format!("{case} dbeta"), &a.3, &b.3);
        }
    }
}

#[test]
fn fused_bias_add_matches_tensor_ops() {
    for dtype in [DType::F32, DType::F64] {
        let x = Var::from_tensor(&random(4, &[40, 7], dtype)).unwrap();
        let mut p = ParamSet::new(rng_for(5, 0), &Device::Cpu, dtype);
        let mut lin = Linear::new(&mut p, "l", 7, 5, true, Init::Uniform(-1.0, 1.0)).unwrap();
        let mut run = |fused| {
            lin.fused = fused;
            let y = lin.forward(x.as_tensor()).unwrap();
            let g = weighted_sum(&y, 6).backward().unwrap();
            (y, grad(&g, &x), grad(&g, &p.vars[0]), grad(&g, &p.vars[1]))
        };
        let a = run(true);
        let b = run(false);
        assert_close("y", &a.0, &b.0);
        assert_close("dx", &a.1, &b.1);
        assert_close("dw", &a.2, &b.2);
        assert_close("db", &a.3, &b.3);
    }
}

fn qnet_config(rnn: RnnKind, layers: usize, batch_norm: bool, fused: bool) -> QNetConfig {
    QNetConfig {
        n_agents: 2,
        n_actions: 3,
        comm_bits: 2,
        state_rows: vec![5, 5],
        action_aware: true,
        rnn,
        hidden: 24,
        layers,
        dropout: 0.0,
        batch_norm,
        fused,
    }
}

/// Unroll the network 4 steps over 2 agents x 16 trials with random inputs and messages and
/// return the outputs of every step, the final state and the gradient of every parameter.
fn unroll(cfg: &QNetConfig, dtype: DType) -> (Vec<Tensor>, Vec<Tensor>) {
    let dev = Device::Cpu;
    let mut params = ParamSet::new(rng_for(11, 0), &dev, dtype);
    let net = QNet::new(cfg, &mut params).unwrap();
    let rows = 32;
    let mut state = net.zero_state(rows, &dev).unwrap();
    let mut rng = rng_for(12, 0);
    let mut outs = Vec::new();
    let mut loss = Tensor::zeros((), dtype, &dev).unwrap();
    for step in 0..4 {
        let raw: Vec<u32> = (0..rows)
            .flat_map(|r| {
                [
                    rng.random_range(0..5),
                    rng.random_range(0..5),
                    (r / 16) as u32,
                    rng.random_range(0..4),
                ]
            })
            .collect();
        let ids = net.input_ids(&raw, &dev).unwrap();
        let msg = random(20 + step, &[rows, 2], dtype);
        let (s, out) = net.forward(&ids, Some(&msg), &state, None).unwrap();
        state = s;
        loss = (loss + weighted_sum(&out, 30 + step)).unwrap();
        outs.push(out);
    }
    for (i, h) in state.h.iter().chain(&state.c).enumerate() {
        loss = (loss + weighted_sum(h, 40 + i as u64)).unwrap();
        outs.push(h.clone());
    }
    let g = loss.backward().unwrap();
    let grads = params.vars.iter().map(|v| grad(&g, v)).collect();
    (outs, grads)
}

#[test]
fn fused_qnet_matches_tensor_ops_over_an_unrolled_episode() {
    let cases = [
        (RnnKind::Lstm, 1, true),
        (RnnKind::Lstm, 2, true),
        (RnnKind::Lstm, 1, false),
        (RnnKind::Gru, 2, true),
    ];
    for dtype in [DType::F64, DType::F32] {
        for (rnn, layers, bn) in cases {
            let (a_out, a_grad) = unroll(&qnet_config(rnn, layers, bn, true), dtype);
            let (b_out, b_grad) = unroll(&qnet_config(rnn, layers, bn, false), dtype);
            let case = format!("{dtype:?} {rnn:?} x{layers} bn {bn}");
            for (i, (a, b)) in a_out.iter().zip(&b_out).enumerate() {
                assert_close(&format!("{case} output {i}"), a, b);
            }
            // Gradients relative to the largest gradient of the network: a bias in front of a
            // batch norm has the exact gradient 0, which both versions only approximate.
            assert_eq!(a_grad.len(), b_grad.len());
            let scale = b_grad
                .iter()
                .flat_map(host)
                .fold(0f64, |m, v| m.max(v.abs()));
            for (i, (a, b)) in a_grad.iter().zip(&b_grad).enumerate() {
                let (a, b) = (host(a), host(b));
                let e = a
                    .iter()
                    .zip(&b)
                    .fold(0f64, |m, (x, y)| m.max((x - y).abs()))
                    / scale;
                assert!(
                    e <= TOL,
                    "{case} gradient of parameter {i}: relative error {e:e}"
                );
            }
        }
    }
}
