//! Small, exact statistics for evaluation tables.
//!
//! Quantiles use linear interpolation between order statistics (Hyndman and
//! Fan type 7, numpy's default): for sorted `x` of length n, the p-quantile is
//! at position `h = (n - 1) p`, `x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h])`.
//! Intervals are Student-t 95 % intervals of the mean.

use serde::Serialize;

/// Minimum, quartiles and maximum (the paper's table shape).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct FiveNumber {
    /// Smallest value.
    pub min: f64,
    /// First quartile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Largest value.
    pub max: f64,
}

/// Mean with a 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct MeanCi {
    /// Sample mean.
    pub mean: f64,
    /// Sample standard deviation (n - 1).
    pub sd: f64,
    /// Lower end of the 95 % interval.
    pub lo: f64,
    /// Upper end of the 95 % interval.
    pub hi: f64,
    /// Sample size.
    pub n: usize,
}

/// p-quantile (0 <= p <= 1) of already sorted data; NaN for no data.
pub(crate) fn quantile_sorted(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = xs.to_vec();
    v.sort_by_key(|&x| ordered_float::OrderedFloat(x));
    v
}

/// p-quantile of unsorted data.
pub fn quantile(xs: &[f64], p: f64) -> f64 {
    quantile_sorted(&sorted(xs), p)
}

/// Five-number summary.
pub fn five_number(xs: &[f64]) -> FiveNumber {
    let v = sorted(xs);
    FiveNumber {
        min: quantile_sorted(&v, 0.0),
        q1: quantile_sorted(&v, 0.25),
        median: quantile_sorted(&v, 0.5),
        q3: quantile_sorted(&v, 0.75),
        max: quantile_sorted(&v, 1.0),
    }
}

/// Two-sided 97.5 % quantile of Student's t with `df` degrees of freedom.
/// Exact table for df <= 10, a Cornish-Fisher expansion beyond (error < 1e-4).
pub fn t975(df: usize) -> f64 {
    const TABLE: [f64; 10] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    ];
    if df == 0 {
        return f64::INFINITY;
    }
    if df <= 10 {
        return TABLE[df - 1];
    }
    let z: f64 = 1.959_963_984_540_054;
    let d = df as f64;
    let z3 = z.powi(3);
    let z5 = z.powi(5);
    let z7 = z.powi(7);
    z + (z3 + z) / (4.0 * d)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * d * d)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * d * d * d)
}

/// Mean, standard deviation and Student-t 95 % interval.
pub fn mean_ci(xs: &[f64]) -> MeanCi {
    let n = xs.len();
    if n == 0 {
        return MeanCi {
            mean: f64::NAN,
            sd: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
            n,
        };
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return MeanCi {
            mean,
            sd: 0.0,
            lo: mean,
            hi: mean,
            n,
        };
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let sd = var.sqrt();
    let half = t975(n - 1) * sd / (n as f64).sqrt();
    MeanCi {
        mean,
        sd,
        lo: mean - half,
        hi: mean + half,
        n,
    }
}

/// A policy compared with a baseline on the same seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Paired {
    /// Per-seed % improvement `100 (x - b) / b`, mean and 95 % interval.
    pub pct: MeanCi,
    /// % improvement of the medians, `100 (median x / median b - 1)` (the
    /// paper's figure).
    pub median_pct: f64,
    /// Seeds on which the policy beat the baseline.
    pub wins: usize,
    /// Seeds on which it lost.
    pub losses: usize,
}

/// Paired comparison of `xs` against `base` (same seeds, same order).
pub fn paired(xs: &[f64], base: &[f64]) -> Paired {
    let n = xs.len().min(base.len());
    let pct: Vec<f64> = (0..n)
        .filter(|&i| base[i] != 0.0)
        .map(|i| 100.0 * (xs[i] - base[i]) / base[i])
        .collect();
    let mb = quantile(&base[..n], 0.5);
    Paired {
        pct: mean_ci(&pct),
        median_pct: if mb != 0.0 {
            100.0 * (quantile(&xs[..n], 0.5) / mb - 1.0)
        } else {
            f64::NAN
        },
        wins: (0..n).filter(|&i| xs[i] > base[i]).count(),
        losses: (0..n).filter(|&i| xs[i] < base[i]).count(),
    }
}
