//! Summary statistics of evaluation outcomes: mean and standard deviation, and the paired
//! difference of two strategies run on the same episodes with its 95 % Student-t interval.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// The mean of paired differences a_i - b_i with its 95 % interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedDifference {
    pub n: usize,
    pub mean: f64,
    /// None with fewer than two pairs: one pair says nothing about the spread.
    pub ci95: Option<[f64; 2]>,
}

impl PairedDifference {
    /// Over the pairs (a_i, b_i); `a` and `b` must be the same episodes in the same order.
    pub fn of(a: &[f64], b: &[f64]) -> Self {
        let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
        let n = d.len();
        if n == 0 {
            return PairedDifference {
                n,
                mean: 0.0,
                ci95: None,
            };
        }
        let (mean, sd) = mean_sd(&d);
        let ci95 = StudentsT::new(0.0, 1.0, (n - 1) as f64).ok().map(|t| {
            let half = t.inverse_cdf(0.975) * sd / (n as f64).sqrt();
            [mean - half, mean + half]
        });
        PairedDifference { n, mean, ci95 }
    }

    /// Whether the interval lies wholly above zero.
    pub fn above_zero(&self) -> bool {
        self.ci95.is_some_and(|[lo, _]| lo > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strategy_paired_with_itself_differs_by_exactly_zero() {
        let x = [1.0, 0.0, 1.0, 1.0, 0.0, 1.0];
        let d = PairedDifference::of(&x, &x);
        assert_eq!((d.n, d.mean, d.ci95), (6, 0.0, Some([0.0, 0.0])));
        assert!(!d.above_zero());
    }

    #[test]
    fn the_interval_is_the_t_interval_of_the_differences() {
        // Differences 1, 0, 1, 0: mean 0.5, sd 0.5774, t(0.975, 3) = 3.1824.
        let d = PairedDifference::of(&[1.0, 1.0, 1.0, 0.0], &[0.0, 1.0, 0.0, 0.0]);
        let half = 3.182_446 * (1.0f64 / 3.0).sqrt() / 2.0;
        let [lo, hi] = d.ci95.unwrap();
        assert!((d.mean - 0.5).abs() < 1e-12);
        assert!((lo - (0.5 - half)).abs() < 1e-5 && (hi - (0.5 + half)).abs() < 1e-5);
        assert!(!d.above_zero(), "four pairs are too few to tell");
        // The same mean over many pairs excludes zero.
        let a: Vec<f64> = (0..400).map(|i| (i % 2) as f64).collect();
        let b = vec![0.0; 400];
        assert!(PairedDifference::of(&a, &b).above_zero());
        assert_eq!(PairedDifference::of(&[1.0], &[0.0]).ci95, None);
    }
}
