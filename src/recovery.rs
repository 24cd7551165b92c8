//! Recovery skills: for a failure mode m and a target precondition j, a kNN regression from the
//! (standardised) state features to the 21-D recovery parameters, trained on the (state,
//! parameters) pairs that REPS queries found.

use crate::features::{Standardizer, features};
use crate::kinematics;
use crate::skills::RECOVERY_DIM;
use crate::world::WorldState;
use nalgebra::{DVector, Vector3};
use serde::{Deserialize, Serialize};

/// One REPS query's result: a start state and the parameters that recover from it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecoveryDatum {
    pub state: WorldState,
    pub theta: Vec<f64>,
}

/// The recovery pi_mj.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecoveryPolicy {
    pub failure_mode: usize,
    pub target: usize,
    pub data: Vec<RecoveryDatum>,
    /// Validated success probability q_mj.
    pub q: f64,
}

impl RecoveryPolicy {
    pub fn new(failure_mode: usize, target: usize) -> Self {
        RecoveryPolicy {
            failure_mode,
            target,
            data: vec![],
            q: 0.0,
        }
    }

    /// Distance-weighted mean of the parameters of the `k` nearest training states, or None
    /// without data.
    pub fn predict(
        &self,
        s: &WorldState,
        standardizer: &Standardizer,
        k: usize,
    ) -> Option<[f64; RECOVERY_DIM]> {
        let x = standardizer.apply(&features(s));
        let mut near: Vec<(f64, &RecoveryDatum)> = self
            .data
            .iter()
            .map(|d| ((standardizer.apply(&features(&d.state)) - &x).norm(), d))
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near.truncate(k.min(near.len()));
        if near.is_empty() {
            return None;
        }
        let mut theta = [0.0; RECOVERY_DIM];
        if near[0].0 < 1e-12 {
            theta.copy_from_slice(&near[0].1.theta);
            return Some(theta);
        }
        let mut total = 0.0;
        for (dist, d) in &near {
            let w = 1.0 / dist;
            total += w;
            for (t, v) in theta.iter_mut().zip(&d.theta) {
                *t += w * v;
            }
        }
        for t in &mut theta {
            *t /= total;
        }
        Some(theta)
    }
}

/// Where REPS starts when a recovery has no data yet: open the gripper and back off; for a target
/// that needs the handle in hand, come back in front of the (believed) handle and close on it.
pub fn initial_theta(s: &WorldState, target_grasps: bool) -> [f64; RECOVERY_DIM] {
    let tcp = kinematics::tcp_pose(&s.joints());
    let handle =
        tcp.inverse_transform_vector(&(Vector3::from(s.handle()) - Vector3::from(s.tcp())));
    let mut theta = [0.0; RECOVERY_DIM];
    let mut set = |k: usize, p: Vector3<f64>, closed: f64| {
        theta[6 * k..6 * k + 3].copy_from_slice(p.as_slice());
        theta[18 + k] = closed;
    };
    let back = Vector3::new(0.0, 0.0, -0.08);
    if target_grasps {
        set(0, back, 0.0);
        set(1, handle + back, 0.0);
        set(2, handle + Vector3::new(0.0, 0.0, 0.01), 1.0);
    } else {
        set(0, back, 0.0);
        set(1, 2.0 * back, 0.0);
        set(2, 3.0 * back, 0.0);
    }
    theta
}

/// Exploration of the initial REPS policy: 3 cm, 0.15 rad, 0.3 on the gripper states.
pub fn initial_std() -> [f64; RECOVERY_DIM] {
    let mut s = [0.0; RECOVERY_DIM];
    for k in 0..3 {
        s[6 * k..6 * k + 3].fill(0.03);
        s[6 * k + 3..6 * k + 6].fill(0.15);
        s[18 + k] = 0.3;
    }
    s
}

/// The parameters as a vector (REPS works on vectors).
pub fn to_vector(theta: &[f64; RECOVERY_DIM]) -> DVector<f64> {
    DVector::from_column_slice(theta)
}

/// A REPS sample as recovery parameters.
pub fn from_vector(v: &DVector<f64>) -> [f64; RECOVERY_DIM] {
    let mut t = [0.0; RECOVERY_DIM];
    t.copy_from_slice(v.as_slice());
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world;

    fn state(x: f64) -> WorldState {
        let mut s = WorldState([0.0; world::DIM]);
        s.0[world::TCP] = x;
        s
    }

    #[test]
    fn knn_is_distance_weighted_over_k_neighbours() {
        let mut p = RecoveryPolicy::new(0, 1);
        for (x, v) in [(0.0, 0.0), (1.0, 1.0), (3.0, 3.0), (10.0, 100.0)] {
            p.data.push(RecoveryDatum {
                state: state(x),
                theta: vec![v; RECOVERY_DIM],
            });
        }
        let st = Standardizer {
            mean: vec![0.0; 7],
            scale: vec![1.0; 7],
        };
        // Query at 0.5 (the feature is tcp - handle, so x maps to itself): neighbours 0 and 1
        // at distance 0.5, 3 at 2.5; the far one is not among the k = 3.
        let t = p.predict(&state(0.5), &st, 3).unwrap();
        let (w0, w1, w3) = (1.0 / 0.5, 1.0 / 0.5, 1.0 / 2.5);
        let expect = (w1 * 1.0 + w3 * 3.0) / (w0 + w1 + w3);
        assert!((t[0] - expect).abs() < 1e-12, "{} vs {expect}", t[0]);
        // An exact match returns its parameters.
        assert_eq!(p.predict(&state(3.0), &st, 3).unwrap()[5], 3.0);
        assert!(
            RecoveryPolicy::new(0, 0)
                .predict(&state(0.0), &st, 3)
                .is_none()
        );
    }
}
