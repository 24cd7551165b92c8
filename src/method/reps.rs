//! Episodic Relative Entropy Policy Search (Peters, Muelling, Altun 2010).
//!
//! Each update reweights sampled parameter vectors by exp(R / eta), where the temperature
//! eta minimises the dual so that the reweighted sample distribution stays within KL
//! epsilon of the old one; the new Gaussian policy is the weighted maximum-likelihood fit.

use crate::method::gaussian::{DensityError, Gaussian, log_sum_exp};
use nalgebra::DVector;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Temperature returned when all returns are equal: any eta gives uniform weights.
const UNIFORM_ETA: f64 = f64::MAX;

/// Search range for eta in units of the return spread (max - min); beyond it the weights are
/// numerically indistinguishable from uniform (large end) or from the arg-max (small end).
const ETA_RANGE: (f64, f64) = (1e-200, 1e200);

/// Initial temperature (in units of the return spread), as in the authors' implementation.
const ETA_START: f64 = 0.1;

/// Bisection stops when the bracket on ln eta is this narrow.
const LN_ETA_TOLERANCE: f64 = 1e-12;

#[derive(Debug, thiserror::Error)]
pub enum RepsError {
    #[error("no returns were given")]
    NoReturns,
    #[error("rollout {rollout} returned a NaN or infinite value")]
    NonFiniteReturn { rollout: usize },
    #[error("{sent} samples were sent out and {got} rollouts came back")]
    Batch { sent: usize, got: usize },
    #[error("bad REPS options: {0}")]
    BadOptions(String),
    #[error(transparent)]
    Density(#[from] DensityError),
}

/// Settings for [`optimize`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RepsOptions {
    /// KL bound between successive sample distributions.
    pub epsilon: f64,
    /// Samples per update.
    pub rollouts: usize,
    /// Maximum number of updates.
    pub updates: usize,
    /// Stop once an update's success rate reaches this fraction.
    pub success_stop: f64,
    /// Added to the policy covariance diagonal at each update.
    pub regularization: f64,
}

impl Default for RepsOptions {
    fn default() -> Self {
        RepsOptions {
            epsilon: 0.5,
            rollouts: 40,
            updates: 10,
            success_stop: 0.9,
            regularization: 1e-6,
        }
    }
}

impl RepsOptions {
    pub fn validate(&self) -> Result<(), RepsError> {
        let bad = |msg: String| Err(RepsError::BadOptions(msg));
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return bad(format!(
                "epsilon must be finite and positive, got {}",
                self.epsilon
            ));
        }
        if self.rollouts < 2 {
            return bad(format!(
                "rollouts must be at least 2, got {}",
                self.rollouts
            ));
        }
        if self.updates == 0 {
            return bad("updates must be at least 1".into());
        }
        if !(self.success_stop > 0.0 && self.success_stop <= 1.0) {
            return bad(format!(
                "success_stop must be in (0, 1], got {}",
                self.success_stop
            ));
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return bad(format!(
                "regularization must be finite and non-negative, got {}",
                self.regularization
            ));
        }
        Ok(())
    }
}

/// The REPS dual g(eta) = eta epsilon + eta ln((1/N) sum exp((R_i - R_max)/eta)) + R_max.
/// +inf outside its domain (eta not positive and finite, or no returns).
pub fn dual(returns: &[f64], eta: f64, epsilon: f64) -> f64 {
    if !(eta > 0.0 && eta.is_finite()) || returns.is_empty() {
        return f64::INFINITY;
    }
    let max = max_return(returns);
    let scaled: Vec<f64> = returns.iter().map(|r| (r - max) / eta).collect();
    eta * epsilon + eta * (log_sum_exp(&scaled) - (returns.len() as f64).ln()) + max
}

/// Minimises the dual over eta > 0.
///
/// The dual is convex with derivative epsilon - KL(p_eta || uniform), where p_eta is the
/// normalised weight vector, and that KL falls monotonically as eta grows. So the minimum is
/// the root of the derivative, found by bracketing from eta = 0.1 and bisecting on ln eta.
/// Returns are scaled by their spread first, so the search is the same for returns of any
/// magnitude. Equal returns give a huge eta (uniform weights); if even the arg-max
/// distribution is within epsilon, the smallest eta of the range (weights on the maximum).
pub fn solve_eta(returns: &[f64], epsilon: f64) -> Result<f64, RepsError> {
    check_returns(returns, 0)?;
    if !(epsilon.is_finite() && epsilon > 0.0) {
        return Err(RepsError::BadOptions(format!(
            "epsilon must be finite and positive, got {epsilon}"
        )));
    }
    let max = max_return(returns);
    let spread = max - returns.iter().copied().fold(f64::INFINITY, f64::min);
    if spread == 0.0 {
        return Ok(UNIFORM_ETA);
    }
    // u_i in [-1, 0]; derivative of the scaled dual in ln eta has the sign of epsilon - KL.
    let u: Vec<f64> = returns.iter().map(|r| (r - max) / spread).collect();
    let mut scratch = vec![0.0; u.len()];
    let mut kl_excess = |ln_eta: f64| kl_to_uniform(&u, ln_eta.exp(), &mut scratch) - epsilon;

    let (lo_limit, hi_limit) = (ETA_RANGE.0.ln(), ETA_RANGE.1.ln());
    // Bracket [lo, hi] with kl_excess(lo) > 0 >= kl_excess(hi), widening geometrically in ln eta.
    let start = ETA_START.ln();
    let (mut lo, mut hi);
    let mut step = 1.0;
    if kl_excess(start) > 0.0 {
        lo = start;
        hi = start + step;
        while kl_excess(hi) > 0.0 {
            if hi >= hi_limit {
                return Ok(scale_eta(ETA_RANGE.1, spread));
            }
            lo = hi;
            step *= 2.0;
            hi = (hi + step).min(hi_limit);
        }
    } else {
        hi = start;
        lo = start - step;
        while kl_excess(lo) <= 0.0 {
            if lo <= lo_limit {
                return Ok(scale_eta(ETA_RANGE.0, spread));
            }
            hi = lo;
            step *= 2.0;
            lo = (lo - step).max(lo_limit);
        }
    }
    while hi - lo > LN_ETA_TOLERANCE {
        let mid = 0.5 * (lo + hi);
        if kl_excess(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(scale_eta((0.5 * (lo + hi)).exp(), spread))
}

/// Unnormalised sample weights w_i = exp((R_i - R_max)/eta). For eta <= 0 this is the
/// eta -> 0 limit: 1 on the maximal returns, 0 elsewhere.
pub fn weights(returns: &[f64], eta: f64) -> Vec<f64> {
    let max = max_return(returns);
    returns
        .iter()
        .map(|r| {
            if eta > 0.0 {
                ((r - max) / eta).exp()
            } else if *r == max {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

/// What one rollout of a parameter vector gave.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    pub ret: f64,
    pub success: bool,
}

/// Statistics of one policy update.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct UpdateLog {
    pub mean_return: f64,
    pub success_rate: f64,
    pub eta: f64,
    /// KL(new || old) of the policy update.
    pub kl: f64,
}

#[derive(Clone, Debug)]
pub struct RepsOutcome {
    pub policy: Gaussian,
    /// The best sample seen: a successful one if any succeeded, the highest return among those
    /// (the first one on ties). A return is a shaped proxy; success is what a recovery is for.
    pub best: DVector<f64>,
    pub best_return: f64,
    pub best_success: bool,
    pub rollouts_run: usize,
    pub history: Vec<UpdateLog>,
}

/// Runs up to `updates` REPS updates of `rollouts` samples each from `initial`.
///
/// Samples of one update are drawn serially from `rng` and handed to `rollouts` as one batch,
/// which returns their rollouts in order (the caller runs them where it likes: rayon's threads,
/// a cluster); the result depends only on what the rollouts return. Every update is applied
/// to the policy; the run stops after the first update whose success rate reaches
/// `success_stop`.
pub fn optimize<R, F, E>(
    initial: &Gaussian,
    opts: &RepsOptions,
    rng: &mut R,
    mut rollouts: F,
) -> Result<RepsOutcome, E>
where
    R: Rng + ?Sized,
    F: FnMut(&[DVector<f64>]) -> Result<Vec<Rollout>, E>,
    E: From<RepsError>,
{
    opts.validate()?;
    let mut policy = initial.clone();
    let mut best: Option<(DVector<f64>, Rollout)> = None;
    let mut history = Vec::with_capacity(opts.updates);
    let mut rollouts_run = 0;
    for _ in 0..opts.updates {
        let thetas: Vec<DVector<f64>> = (0..opts.rollouts).map(|_| policy.sample(rng)).collect();
        let first = rollouts_run;
        let results = rollouts(&thetas)?;
        if results.len() != thetas.len() {
            return Err(RepsError::Batch {
                sent: thetas.len(),
                got: results.len(),
            }
            .into());
        }
        rollouts_run += opts.rollouts;
        let returns: Vec<f64> = results.iter().map(|r| r.ret).collect();
        check_returns(&returns, first)?;

        for (theta, result) in thetas.iter().zip(&results) {
            let better = |b: &Rollout| (result.success, result.ret) > (b.success, b.ret);
            if best.as_ref().is_none_or(|(_, b)| better(b)) {
                best = Some((theta.clone(), *result));
            }
        }
        let n = opts.rollouts as f64;
        let success_rate = results.iter().filter(|r| r.success).count() as f64 / n;
        let mean_return = returns.iter().sum::<f64>() / n;

        let eta = solve_eta(&returns, opts.epsilon)?;
        let updated = Gaussian::fit_weighted(&thetas, &weights(&returns, eta), opts.regularization)
            .map_err(RepsError::from)?;
        history.push(UpdateLog {
            mean_return,
            success_rate,
            eta,
            kl: updated.kl_divergence(&policy),
        });
        policy = updated;
        if success_rate >= opts.success_stop {
            break;
        }
    }
    // opts.rollouts >= 2 and updates >= 1, so at least one sample was evaluated.
    let (best, best_rollout) = best.ok_or(RepsError::NoReturns)?;
    Ok(RepsOutcome {
        policy,
        best,
        best_return: best_rollout.ret,
        best_success: best_rollout.success,
        rollouts_run,
        history,
    })
}

/// Non-empty and finite; `first` is the global index of `returns[0]` for the error message.
fn check_returns(returns: &[f64], first: usize) -> Result<(), RepsError> {
    if returns.is_empty() {
        return Err(RepsError::NoReturns);
    }
    match returns.iter().position(|r| !r.is_finite()) {
        Some(i) => Err(RepsError::NonFiniteReturn { rollout: first + i }),
        None => Ok(()),
    }
}

fn max_return(returns: &[f64]) -> f64 {
    returns.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

/// KL(p || uniform) = sum p_i ln(N p_i) for p proportional to exp(u_i / eta).
fn kl_to_uniform(u: &[f64], eta: f64, scratch: &mut [f64]) -> f64 {
    for (s, ui) in scratch.iter_mut().zip(u) {
        *s = ui / eta;
    }
    let total = log_sum_exp(scratch);
    let ln_n = (u.len() as f64).ln();
    scratch
        .iter()
        .map(|s| {
            let ln_p = s - total;
            let p = ln_p.exp();
            if p > 0.0 { p * (ln_p + ln_n) } else { 0.0 }
        })
        .sum()
}

/// Converts a temperature in spread units back to return units, staying positive and finite.
fn scale_eta(eta: f64, spread: f64) -> f64 {
    (eta * spread).clamp(f64::MIN_POSITIVE, f64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rayon::prelude::*;

    /// KL of the normalised weights from the uniform distribution over samples.
    fn weight_kl(w: &[f64]) -> f64 {
        let total: f64 = w.iter().sum();
        let n = w.len() as f64;
        w.iter()
            .map(|wi| wi / total)
            .filter(|p| *p > 0.0)
            .map(|p| p * (n * p).ln())
            .sum()
    }

    #[test]
    fn dual_matches_definition() {
        // R = (0, 1), eta = 1, eps = 0.5: 0.5 + ln((e^-1 + 1)/2) + 1.
        let expected = 0.5 + ((1.0 + (-1.0f64).exp()) / 2.0).ln() + 1.0;
        assert!((dual(&[0.0, 1.0], 1.0, 0.5) - expected).abs() < 1e-14);
        assert_eq!(dual(&[0.0, 1.0], 0.0, 0.5), f64::INFINITY);
        assert_eq!(dual(&[], 1.0, 0.5), f64::INFINITY);
    }

    #[test]
    fn optimum_satisfies_kl_bound_and_minimises_dual() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let cases: Vec<Vec<f64>> = vec![
            (0..40).map(|_| rng.random::<f64>() * 10.0 - 5.0).collect(),
            (0..40).map(|i| -((i as f64) * 0.37).powi(2)).collect(),
            // Returns spanning many orders of magnitude.
            (0..30).map(|i| -(10f64).powi(i - 10)).collect(),
            vec![1e9, 1e9 + 1.0, 1e9 + 3.0, 1e9 - 2.0],
        ];
        for returns in &cases {
            for epsilon in [0.1, 0.5, 1.0] {
                let eta = solve_eta(returns, epsilon).expect("solve");
                let kl = weight_kl(&weights(returns, eta));
                assert!((kl - epsilon).abs() < 1e-3, "kl {kl} eps {epsilon}");
                let g = dual(returns, eta, epsilon);
                assert!(g < dual(returns, 0.5 * eta, epsilon));
                assert!(g < dual(returns, 2.0 * eta, epsilon));
            }
        }
    }

    #[test]
    fn dual_scales_with_returns() {
        let returns = [0.0, 1.0, 2.0, 5.0];
        let eta = solve_eta(&returns, 0.5).expect("solve");
        let scaled: Vec<f64> = returns.iter().map(|r| r * 1e6).collect();
        let eta_scaled = solve_eta(&scaled, 0.5).expect("solve");
        assert!((eta_scaled / eta - 1e6).abs() < 1e-3);
    }

    #[test]
    fn equal_returns_give_uniform_weights() {
        let returns = [3.5; 10];
        let eta = solve_eta(&returns, 0.5).expect("solve");
        assert!(eta > 1e300);
        assert_eq!(weights(&returns, eta), vec![1.0; 10]);
    }

    #[test]
    fn epsilon_beyond_max_kl_concentrates_on_best() {
        // KL of the arg-max distribution over 4 samples is ln 4 < 2.
        let returns = [1.0, 2.0, 3.0, 4.0];
        let eta = solve_eta(&returns, 2.0).expect("solve");
        assert_eq!(weights(&returns, eta), vec![0.0, 0.0, 0.0, 1.0]);
        assert_eq!(weights(&returns, 0.0), vec![0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn errors_name_the_problem() {
        assert!(matches!(solve_eta(&[], 0.5), Err(RepsError::NoReturns)));
        let err = solve_eta(&[1.0, f64::NAN], 0.5).unwrap_err();
        assert_eq!(
            err.to_string(),
            "rollout 1 returned a NaN or infinite value"
        );
        assert!(matches!(
            solve_eta(&[1.0, 2.0], 0.0),
            Err(RepsError::BadOptions(_))
        ));
        let bad = [
            RepsOptions {
                epsilon: -1.0,
                ..RepsOptions::default()
            },
            RepsOptions {
                rollouts: 1,
                ..RepsOptions::default()
            },
            RepsOptions {
                updates: 0,
                ..RepsOptions::default()
            },
            RepsOptions {
                success_stop: 0.0,
                ..RepsOptions::default()
            },
            RepsOptions {
                success_stop: 1.5,
                ..RepsOptions::default()
            },
        ];
        for opts in &bad {
            assert!(matches!(opts.validate(), Err(RepsError::BadOptions(_))));
        }
        assert!(RepsOptions::default().validate().is_ok());
    }

    /// Each sample of a batch evaluated in parallel by `f(k, theta)`, k the sample's global
    /// index (0, 1, 2, ... across updates).
    fn each<F>(f: F) -> impl FnMut(&[DVector<f64>]) -> Result<Vec<Rollout>, RepsError>
    where
        F: Fn(usize, &DVector<f64>) -> Rollout + Sync,
    {
        let mut next = 0;
        move |thetas| {
            let first = next;
            next += thetas.len();
            Ok(thetas
                .par_iter()
                .enumerate()
                .map(|(i, t)| f(first + i, t))
                .collect())
        }
    }

    fn quadratic(
        target: &DVector<f64>,
    ) -> impl FnMut(&[DVector<f64>]) -> Result<Vec<Rollout>, RepsError> {
        let target = target.clone();
        each(move |_, theta| {
            let dist = (theta - &target).norm();
            Rollout {
                ret: -dist * dist,
                success: dist < 0.05,
            }
        })
    }

    fn run_quadratic(threads: usize) -> RepsOutcome {
        let target = DVector::from_column_slice(&[0.7, -0.4]);
        let initial = Gaussian::new(DVector::zeros(2), DMatrix::identity(2, 2)).expect("valid");
        crate::results::bench::on_threads(threads, || {
            let mut rng = ChaCha8Rng::seed_from_u64(17);
            optimize(
                &initial,
                &RepsOptions::default(),
                &mut rng,
                quadratic(&target),
            )
            .expect("optimize")
        })
    }

    #[test]
    fn quadratic_toy_problem_converges_deterministically() {
        let target = DVector::from_column_slice(&[0.7, -0.4]);
        let out = run_quadratic(2);
        // It stops early only once an update reached the success rate that ends a query.
        let last = out.history.last().expect("at least one update");
        assert!(
            out.history.len() == 10 || last.success_rate >= 0.9,
            "{last:?}"
        );
        assert_eq!(out.rollouts_run, 40 * out.history.len());
        let dist = (out.policy.mean() - &target).norm();
        assert!(
            dist < 0.1,
            "mean {} is {dist} from target",
            out.policy.mean()
        );
        assert!((out.best_return + (&out.best - &target).norm_squared()).abs() < 1e-15);
        let first = &out.history[0];
        // Each update respects the trust region loosely (the Gaussian fit smooths the weights).
        assert!(first.kl > 0.0 && first.kl < 2.0, "{}", first.kl);
        assert!(out.history.last().map(|h| h.mean_return) > Some(first.mean_return));

        let serial = run_quadratic(1);
        assert_eq!(serial.policy.mean(), out.policy.mean());
        assert_eq!(serial.policy.cov(), out.policy.cov());
        assert_eq!(serial.best, out.best);
        assert_eq!(serial.history.len(), out.history.len());
        for (a, b) in serial.history.iter().zip(&out.history) {
            assert_eq!((a.mean_return, a.eta, a.kl), (b.mean_return, b.eta, b.kl));
        }
    }

    #[test]
    fn rollout_indices_are_global_and_errors_name_the_rollout() {
        let initial = Gaussian::new(DVector::zeros(1), DMatrix::identity(1, 1)).expect("valid");
        let opts = RepsOptions {
            rollouts: 5,
            updates: 3,
            ..RepsOptions::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // Return = global index: the best sample is the last one evaluated.
        let out = optimize(
            &initial,
            &opts,
            &mut rng,
            each(|k, _| Rollout {
                ret: k as f64,
                success: false,
            }),
        )
        .expect("optimize");
        assert_eq!(out.rollouts_run, 15);
        assert_eq!(out.best_return, 14.0);
        assert_eq!(out.history.len(), 3);
        // A successful sample is preferred to a higher-return failure.
        let out = optimize(
            &initial,
            &opts,
            &mut rng,
            each(|k, _| Rollout {
                ret: k as f64,
                success: k == 2,
            }),
        )
        .expect("optimize");
        assert_eq!((out.best_return, out.best_success), (2.0, true));

        let err = optimize(
            &initial,
            &opts,
            &mut rng,
            each(|k, _| Rollout {
                ret: if k == 7 { f64::NAN } else { 0.0 },
                success: false,
            }),
        )
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "rollout 7 returned a NaN or infinite value"
        );

        // Every rollout succeeds: stop after the first update.
        let out = optimize(
            &initial,
            &opts,
            &mut rng,
            each(|_, _| Rollout {
                ret: 1.0,
                success: true,
            }),
        )
        .expect("optimize");
        assert_eq!(out.history.len(), 1);
        assert_eq!(out.history[0].success_rate, 1.0);
    }
}
