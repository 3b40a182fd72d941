//! The network's parts: DRU, seeded initialisation, batch norm per agent, optimisers, and the
//! late mask used by the paper's routing.

use approx::assert_relative_eq;
use candle_core::{DType, Device, Tensor, Var};
use dlg_analyze::config::OptimizerKind;
use dlg_analyze::learn::late_mask::late_mask;
use dlg_analyze::learn::optim::Optimizer;
use dlg_analyze::model::dru::{discretise, regularise, SATURATED};
use dlg_analyze::model::layers::{dropout, BatchNorm};
use dlg_analyze::model::{Init, ParamSet, ParamSource};
use dlg_analyze::rng::rng_for;

fn t(v: &[f32], shape: &[usize]) -> Tensor {
    Tensor::from_vec(v.to_vec(), shape, &Device::Cpu).unwrap()
}

fn host(x: &Tensor) -> Vec<f32> {
    x.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn dru_test_mode_discretises_on_the_logit_threshold() {
    let logits = t(&[-1.0, 0.0, 0.3, 0.5, 0.6, 5.0], &[1, 6]);
    let at0 = host(&discretise(&logits, 0.0).unwrap());
    assert_eq!(
        at0,
        vec![-SATURATED, -SATURATED, SATURATED, SATURATED, SATURATED, SATURATED]
    );
    let at05 = host(&discretise(&logits, 0.5).unwrap());
    assert_eq!(
        at05,
        vec![-SATURATED, -SATURATED, -SATURATED, -SATURATED, SATURATED, SATURATED]
    );
}

#[test]
fn dru_training_noise_has_the_configured_std_and_passes_gradients() {
    let n = 20000;
    let logits =
        Var::from_tensor(&Tensor::zeros((n, 1), DType::F32, &Device::Cpu).unwrap()).unwrap();
    let mut rng = rng_for(1, 0);
    let m = regularise(logits.as_tensor(), 3.0, &mut rng).unwrap();
    let v = host(&m);
    let mean = v.iter().sum::<f32>() / n as f32;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / (n - 1) as f32;
    assert!(mean.abs() < 0.1, "mean {mean}");
    assert!((var.sqrt() - 3.0).abs() < 0.1, "std {}", var.sqrt());
    let g = m.sum_all().unwrap().backward().unwrap();
    assert!(host(g.get(logits.as_tensor()).unwrap())
        .iter()
        .all(|&x| x == 1.0));
    // Same seed, same noise; sigma 0 is the identity.
    let again = regularise(logits.as_tensor(), 3.0, &mut rng_for(1, 0)).unwrap();
    assert_eq!(host(&again), v);
    let none = regularise(logits.as_tensor(), 0.0, &mut rng).unwrap();
    assert!(host(&none).iter().all(|&x| x == 0.0));
}

#[test]
fn seeded_initialisation_is_reproducible_and_follows_the_init() {
    let draw = |seed| {
        let mut p = ParamSet::new(rng_for(seed, 0), &Device::Cpu, DType::F32);
        let u = p.get("u", &[1000], Init::Uniform(-0.08, 0.08)).unwrap();
        let n = p.get("n", &[4000], Init::Normal).unwrap();
        (host(&u), host(&n))
    };
    let (u1, n1) = draw(1);
    let (u2, n2) = draw(1);
    let (u3, _) = draw(2);
    assert_eq!(u1, u2);
    assert_eq!(n1, n2);
    assert_ne!(u1, u3);
    assert!(u1.iter().all(|&x| (-0.08..0.08).contains(&x)));
    let var = n1.iter().map(|x| x * x).sum::<f32>() / n1.len() as f32;
    assert!((var - 1.0).abs() < 0.1, "N(0,1) variance {var}");
}

#[test]
fn batch_norm_normalises_each_agent_separately() {
    let mut p = ParamSet::new(rng_for(1, 0), &Device::Cpu, DType::F32);
    let bn = BatchNorm::new(&mut p, "bn", 1, Init::Const(1.0), Init::Const(0.0)).unwrap();
    // agent 0: 1, 3 ; agent 1: 10, 30
    let y = host(&bn.forward(&t(&[1.0, 3.0, 10.0, 30.0], &[4, 1]), 2).unwrap());
    for (got, want) in y.iter().zip([-1.0, 1.0, -1.0, 1.0]) {
        assert_relative_eq!(*got, want, epsilon = 1e-3);
    }
}

#[test]
fn dropout_is_inverted_and_seeded() {
    let x = Tensor::ones((100, 100), DType::F32, &Device::Cpu).unwrap();
    let a = host(&dropout(&x, 0.25, &mut rng_for(3, 0)).unwrap());
    let b = host(&dropout(&x, 0.25, &mut rng_for(3, 0)).unwrap());
    assert_eq!(a, b);
    let zeros = a.iter().filter(|&&v| v == 0.0).count() as f32 / a.len() as f32;
    assert!((zeros - 0.25).abs() < 0.03, "dropped {zeros}");
    assert!(a.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-6));
}

/// Each optimiser's first two steps against the formulas computed by hand.
#[test]
fn optimisers_follow_their_update_rules() {
    let g1 = [0.5f32, -2.0, 0.0];
    let g2 = [0.1f32, 1.0, -3.0];
    let run = |kind| {
        let v = Var::from_tensor(&t(&[1.0, 1.0, 1.0], &[3])).unwrap();
        let mut opt = Optimizer::new(kind, 1, 0.01, 0.99, 1e-8, 0.0);
        opt.step(std::slice::from_ref(&v), &[Some(t(&g1, &[3]))])
            .unwrap();
        let after1 = host(v.as_tensor());
        opt.step(std::slice::from_ref(&v), &[Some(t(&g2, &[3]))])
            .unwrap();
        (after1, host(v.as_tensor()))
    };
    // RMSprop (PyTorch): v = 0.99 v + 0.01 g^2; x -= lr g / (sqrt(v) + eps)
    let (a1, a2) = run(OptimizerKind::Rmsprop);
    for i in 0..3 {
        let v1 = 0.01 * (g1[i] as f64).powi(2);
        let x1 = 1.0 - 0.01 * g1[i] as f64 / (v1.sqrt() + 1e-8);
        let v2 = 0.99 * v1 + 0.01 * (g2[i] as f64).powi(2);
        let x2 = x1 - 0.01 * g2[i] as f64 / (v2.sqrt() + 1e-8);
        assert_relative_eq!(a1[i] as f64, x1, max_relative = 1e-5);
        assert_relative_eq!(a2[i] as f64, x2, max_relative = 1e-5);
    }
    // sign-SGD of the reference code: x -= lr g / (0.1 |g| + 1e-8), no memory.
    let (s1, s2) = run(OptimizerKind::SignSgd);
    for i in 0..3 {
        let x1 = 1.0 - 0.01 * g1[i] as f64 / (0.1 * (g1[i] as f64).abs() + 1e-8);
        let x2 = x1 - 0.01 * g2[i] as f64 / (0.1 * (g2[i] as f64).abs() + 1e-8);
        assert_relative_eq!(s1[i] as f64, x1, max_relative = 1e-5);
        assert_relative_eq!(s2[i] as f64, x2, max_relative = 1e-5);
    }
    // Adam with bias correction: the first step moves each element by lr * sign(g).
    let (d1, _) = run(OptimizerKind::Adam);
    for i in 0..3 {
        let want = 1.0 - 0.01 * (g1[i] as f64).signum() * if g1[i] == 0.0 { 0.0 } else { 1.0 };
        assert_relative_eq!(d1[i] as f64, want, max_relative = 1e-4);
    }
}

#[test]
fn late_mask_is_identity_forward_and_masks_backward() {
    let x = Var::from_tensor(&t(&[1.0, 2.0, 3.0, 4.0], &[2, 2])).unwrap();
    let (y, slot) = late_mask(x.as_tensor()).unwrap();
    assert_eq!(host(&y), vec![1.0, 2.0, 3.0, 4.0]);
    *slot.lock().unwrap() = Some(t(&[1.0, 0.0], &[2, 1]));
    let g = (y.sqr().unwrap().sum_all().unwrap()).backward().unwrap();
    assert_eq!(
        host(g.get(x.as_tensor()).unwrap()),
        vec![2.0, 4.0, 0.0, 0.0]
    );
}
