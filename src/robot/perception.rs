//! State estimation. The simulated estimator reports the handle's position corrupted by
//! N(0, sigma^2) per axis, and its sigma halves after every robot action, as in the paper's
//! evaluation protocol.

use nalgebra::{Isometry3, Translation3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The handle frame a skill refers to: the door's orientation with its origin at the
/// (estimated) grasp point.
pub fn handle_frame(door_frame: &Isometry3<f64>, grasp_point: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*grasp_point), door_frame.rotation)
}

/// Noisy handle perception whose noise halves after each action.
#[derive(Clone, Debug)]
pub struct SimulatedEstimator {
    sigma: f64,
}

impl SimulatedEstimator {
    pub fn new(sigma: f64) -> Self {
        Self { sigma }
    }

    /// Current standard deviation per axis (m).
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// An estimate of `truth` with the current noise.
    pub fn estimate<R: Rng + ?Sized>(&self, truth: &Vector3<f64>, rng: &mut R) -> Vector3<f64> {
        if self.sigma == 0.0 {
            return *truth;
        }
        let n = Normal::new(0.0, self.sigma).expect("sigma is finite and non-negative");
        truth + Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng))
    }

    /// The robot acted: the next observation is twice as precise.
    pub fn after_action(&mut self) {
        self.sigma /= 2.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_has_the_configured_spread_and_halves() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut est = SimulatedEstimator::new(0.02);
        let truth = Vector3::new(0.5, 0.0, 0.8);
        let spread = |est: &SimulatedEstimator, rng: &mut rand_chacha::ChaCha8Rng| {
            let n = 20_000;
            let ss: f64 = (0..n)
                .map(|_| (est.estimate(&truth, rng) - truth).norm_squared())
                .sum();
            (ss / (3 * n) as f64).sqrt()
        };
        let s0 = spread(&est, &mut rng);
        assert!((s0 - 0.02).abs() < 0.0005, "sigma {s0}");
        est.after_action();
        let s1 = spread(&est, &mut rng);
        assert!((s1 - 0.01).abs() < 0.0003, "sigma {s1}");
    }
}
