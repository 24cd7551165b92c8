//! Many episodes in parallel, and what they add up to: the success rate with its 95 % interval,
//! failures by kind and the mean cost.

use crate::config::{HandleVariant, SceneConfig};
use crate::robot::episode::{Episode, FailureKind, run_open_loop};
use crate::robot::sim::SimError;
use crate::robot::skills::SkillSet;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

/// What a set of episodes adds up to.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// Wilson score interval of the success rate at 95 %.
    pub success_ci95: [f64; 2],
    /// Failures by kind (every kind listed, zero or not).
    pub failures: BTreeMap<&'static str, usize>,
    pub mean_cost_m: f64,
}

/// The Wilson score interval for `k` successes in `n` trials at 95 %.
pub fn wilson_interval(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

impl Summary {
    pub fn of(episodes: &[Episode]) -> Self {
        let n = episodes.len();
        let successes = episodes.iter().filter(|e| e.success).count();
        let mut failures: BTreeMap<&'static str, usize> =
            FailureKind::ALL.iter().map(|k| (k.name(), 0)).collect();
        for f in episodes.iter().filter_map(|e| e.failure.as_ref()) {
            *failures.entry(f.kind.name()).or_default() += 1;
        }
        let mean_cost_m = if n == 0 {
            0.0
        } else {
            episodes.iter().map(|e| e.cost_m).sum::<f64>() / n as f64
        };
        Summary {
            episodes: n,
            successes,
            success_rate: if n == 0 {
                0.0
            } else {
                successes as f64 / n as f64
            },
            success_ci95: wilson_interval(successes, n),
            failures,
            mean_cost_m,
        }
    }
}

/// Runs episodes `0..episodes` of the open-loop nominal strategy on the current rayon pool.
/// Episode `i` uses its own random stream, so the result is the same whatever the thread count.
pub fn open_loop(
    scene: &SceneConfig,
    skills: &SkillSet,
    handle: &HandleVariant,
    sigma: f64,
    seed: u64,
    episodes: u64,
    on_done: &(dyn Fn() + Sync),
) -> Result<Vec<Episode>, SimError> {
    (0..episodes)
        .into_par_iter()
        .map(|i| {
            let e = run_open_loop(scene, skills, handle, sigma, seed, i);
            on_done();
            e
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        // 50 of 100: 0.4038 .. 0.5962; 0 of 10: 0 .. 0.2775.
        let [lo, hi] = wilson_interval(50, 100);
        assert!(
            (lo - 0.4038).abs() < 1e-4 && (hi - 0.5962).abs() < 1e-4,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson_interval(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-4, "{hi}");
    }
}
