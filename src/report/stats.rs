//! Small statistics for reports: mean/std over seeds, Welch's t-test between two conditions,
//! binomial intervals (Wilson for a success rate, Clopper-Pearson for a count of seeds),
//! geometric mean and std for magnitudes on log axes, and the 1-std covariance ellipse drawn
//! around a point cloud.

use statrs::distribution::{Beta, ContinuousCDF, StudentsT};

/// Arithmetic mean; NaN for an empty slice. NaN inputs propagate.
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample standard deviation (ddof 1); 0 for fewer than two values. NaN inputs propagate.
pub fn std(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    // Two passes: subtracting the mean first avoids the cancellation of the sum-of-squares form.
    let m = mean(x);
    let ss: f64 = x.iter().map(|v| (v - m) * (v - m)).sum();
    (ss / (x.len() - 1) as f64).sqrt()
}

/// Mean and sample std over seeds of the values that exist.
#[derive(Debug, Clone, Copy, serde::Serialize, PartialEq)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

/// [`MeanStd`] of the finite values among `values` (a seed without a value is left out);
/// None when there are none.
pub fn mean_std(values: &[Option<f64>]) -> Option<MeanStd> {
    let v: Vec<f64> = values
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    (!v.is_empty()).then(|| MeanStd {
        mean: mean(&v),
        std: std(&v),
        n: v.len(),
    })
}

/// `mean ± std` (3 significant digits), the mean alone for one value, `n/a` for none.
pub fn fmt_mean_std(v: Option<MeanStd>) -> String {
    match v {
        Some(m) if m.n > 1 => format!("{} ± {}", super::sig(m.mean), super::sig(m.std)),
        Some(m) => super::sig(m.mean),
        None => "n/a".into(),
    }
}

/// Per-position mean and sample std over runs (e.g. one curve per seed). Runs may differ in
/// length; the result is as long as the longest. NaN values are ignored; a position without any
/// value has mean NaN and std 0.
pub fn mean_std_by_index(runs: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let len = runs.iter().map(Vec::len).max().unwrap_or(0);
    let mut means = Vec::with_capacity(len);
    let mut stds = Vec::with_capacity(len);
    let mut vals = Vec::with_capacity(runs.len());
    for i in 0..len {
        vals.clear();
        vals.extend(runs.iter().filter_map(|r| r.get(i)).filter(|v| !v.is_nan()));
        means.push(mean(&vals));
        stds.push(std(&vals));
    }
    (means, stds)
}

/// Result of [`welch_t_test`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TTest {
    /// (mean(a) - mean(b)) / standard error.
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    pub p_two_sided: f64,
}

/// Welch's unequal-variance t-test of mean(a) = mean(b). NaN values are dropped first.
/// `None` when a side has fewer than two values or both variances are zero (t undefined).
pub fn welch_t_test(a: &[f64], b: &[f64]) -> Option<TTest> {
    let a: Vec<f64> = a.iter().copied().filter(|v| !v.is_nan()).collect();
    let b: Vec<f64> = b.iter().copied().filter(|v| !v.is_nan()).collect();
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (qa, qb) = (std(&a).powi(2) / na, std(&b).powi(2) / nb);
    let se2 = qa + qb;
    if se2 <= 0.0 || !se2.is_finite() {
        return None;
    }
    let t = (mean(&a) - mean(&b)) / se2.sqrt();
    let df = se2 * se2 / (qa * qa / (na - 1.0) + qb * qb / (nb - 1.0));
    let dist = StudentsT::new(0.0, 1.0, df).ok()?;
    // sf rather than 1 - cdf keeps precision for tiny p-values.
    let p = (2.0 * dist.sf(t.abs())).min(1.0);
    Some(TTest {
        t,
        df,
        p_two_sided: p,
    })
}

/// A two-sided interval `[lo, hi]` around an estimate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

/// The 95 % Wilson score interval of a success rate `k / n` (`None` for `n == 0`). Unlike the
/// normal approximation it stays inside [0, 1] and is not degenerate at 0 or n successes.
pub fn wilson_interval(k: u64, n: u64) -> Option<Interval> {
    if n == 0 || k > n {
        return None;
    }
    const Z: f64 = 1.959_963_984_540_054;
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z * Z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 or n successes the bound is exactly 0 or 1; rounding must not move it inside.
    Some(Interval {
        lo: if k == 0.0 {
            0.0
        } else {
            (centre - half).max(0.0)
        },
        hi: if k == n {
            1.0
        } else {
            (centre + half).min(1.0)
        },
    })
}

/// The exact (Clopper-Pearson) two-sided interval of a binomial proportion `k / n` at
/// confidence `1 - alpha` (`None` for `n == 0`); used for "k of n seeds", where n is small.
pub fn clopper_pearson(k: u64, n: u64, alpha: f64) -> Option<Interval> {
    if n == 0 || k > n || !(0.0..1.0).contains(&alpha) {
        return None;
    }
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 {
        0.0
    } else {
        Beta::new(kf, nf - kf + 1.0).ok()?.inverse_cdf(alpha / 2.0)
    };
    let hi = if k == n {
        1.0
    } else {
        Beta::new(kf + 1.0, nf - kf)
            .ok()?
            .inverse_cdf(1.0 - alpha / 2.0)
    };
    Some(Interval { lo, hi })
}

/// Geometric mean and geometric std (a factor >= 1) of the positive finite values; `None`
/// without any. Bands drawn as mean x/÷ std stay positive on a log axis.
pub fn geometric_mean_std(values: &[f64]) -> Option<(f64, f64)> {
    let logs: Vec<f64> = values
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .map(f64::ln)
        .collect();
    (!logs.is_empty()).then(|| (mean(&logs).exp(), std(&logs).exp()))
}

/// The `q`-quantile (0..=1, linear interpolation between order statistics) of the finite
/// values; `None` without any.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    Some(match v.get(i + 1) {
        Some(next) => v[i] + frac * (next - v[i]),
        None => v[i],
    })
}

/// The 1-std covariance ellipse of a 2-d point cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct Ellipse {
    pub mean: (f64, f64),
    /// Sample covariance (ddof 1): `[[var_x, cov_xy], [cov_xy, var_y]]`.
    pub cov: [[f64; 2]; 2],
    /// Semi-axis lengths (square roots of the covariance eigenvalues), major first.
    pub semi_axes: (f64, f64),
    /// Angle of the major axis from the x axis, radians in (-pi/2, pi/2].
    pub angle: f64,
}

impl Ellipse {
    /// The ellipse of the finite points; `None` with fewer than two of them.
    pub fn from_points(points: &[(f64, f64)]) -> Option<Ellipse> {
        let pts: Vec<(f64, f64)> = points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        if pts.len() < 2 {
            return None;
        }
        let n = pts.len() as f64;
        let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for &(x, y) in &pts {
            let (dx, dy) = (x - mx, y - my);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        let (a, b, c) = (sxx / (n - 1.0), sxy / (n - 1.0), syy / (n - 1.0));
        // Closed-form eigen-decomposition of the symmetric 2x2 matrix [[a, b], [b, c]].
        let mid = 0.5 * (a + c);
        let rad = (0.25 * (a - c) * (a - c) + b * b).sqrt();
        let (l1, l2) = (mid + rad, (mid - rad).max(0.0));
        let angle = 0.5 * (2.0 * b).atan2(a - c);
        Some(Ellipse {
            mean: (mx, my),
            cov: [[a, b], [b, c]],
            semi_axes: (l1.sqrt(), l2.sqrt()),
            angle,
        })
    }

    /// `n` points on the ellipse outline (closed: the first point is not repeated).
    pub fn polygon(&self, n: usize) -> Vec<(f64, f64)> {
        let (s, c) = self.angle.sin_cos();
        let (ra, rb) = self.semi_axes;
        (0..n)
            .map(|i| {
                let phi = std::f64::consts::TAU * i as f64 / n as f64;
                let (u, v) = (ra * phi.cos(), rb * phi.sin());
                (self.mean.0 + c * u - s * v, self.mean.1 + s * u + c * v)
            })
            .collect()
    }

    /// Axis-aligned bounding box `(x_min, x_max, y_min, y_max)` of the ellipse.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        // Half-widths of the box of an ellipse are sqrt of the covariance diagonal.
        let hx = self.cov[0][0].max(0.0).sqrt();
        let hy = self.cov[1][1].max(0.0).sqrt();
        (
            self.mean.0 - hx,
            self.mean.0 + hx,
            self.mean.1 - hy,
            self.mean.1 + hy,
        )
    }
}

/// Resamples of [`bootstrap_log_ratio`]: enough for a 95 % percentile interval to settle to
/// about a percent of its width.
pub const BOOTSTRAP_RESAMPLES: usize = 4000;

/// The ratio 10^(mean(a) - mean(b)) of two groups of log10 values (e.g. per-seed log
/// magnitudes: the ratio of their geometric means) with a 95 % percentile bootstrap interval,
/// seeds resampled with replacement within each group from a fixed stream (so a report is
/// reproducible). None when a group is empty.
pub fn bootstrap_log_ratio(a: &[f64], b: &[f64]) -> Option<(f64, Interval)> {
    use rand::Rng as _;
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let point = 10f64.powf(mean(a) - mean(b));
    let mut rng = crate::rng::rng_for(0, 0);
    let resample = |v: &[f64], rng: &mut crate::rng::Rng| {
        (0..v.len())
            .map(|_| v[rng.random_range(0..v.len())])
            .sum::<f64>()
            / v.len() as f64
    };
    let mut draws: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            let d = resample(a, &mut rng) - resample(b, &mut rng);
            10f64.powf(d)
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    let at = |q: f64| draws[((q * (draws.len() - 1) as f64).round()) as usize];
    Some((
        point,
        Interval {
            lo: at(0.025),
            hi: at(0.975),
        },
    ))
}

/// Fisher's exact test of a 2 x 2 table [[a, b], [c, d]] (e.g. full-grade and other seeds of
/// two settings): the two-sided p-value, summing the probabilities of every table with the
/// same margins that is no more likely than the observed one.
pub fn fisher_exact(a: u64, b: u64, c: u64, d: u64) -> f64 {
    use statrs::function::gamma::ln_gamma;
    let lnf = |x: u64| ln_gamma(x as f64 + 1.0);
    let (row1, row2, col1) = (a + b, c + d, a + c);
    let n = row1 + row2;
    let ln_p = |x: u64| {
        lnf(row1) + lnf(row2) + lnf(col1) + lnf(n - col1)
            - lnf(n)
            - lnf(x)
            - lnf(row1 - x)
            - lnf(col1 - x)
            - lnf(row2 + x - col1)
    };
    let lo = col1.saturating_sub(row2);
    let hi = row1.min(col1);
    let observed = ln_p(a);
    (lo..=hi)
        .map(ln_p)
        .filter(|&l| l <= observed + 1e-7)
        .map(f64::exp)
        .sum::<f64>()
        .min(1.0)
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom (a 95 % two-sided interval).
pub fn t_quantile_975(df: usize) -> f64 {
    StudentsT::new(0.0, 1.0, df.max(1) as f64)
        .expect("t distribution with df >= 1")
        .inverse_cdf(0.975)
}
