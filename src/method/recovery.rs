//! Recovery skills: for a failure mode m and a target precondition j, a kNN regression from the
//! (standardised) state features to the 21-D recovery parameters, trained on the (state,
//! parameters) pairs that REPS queries found; or, configured so, to the residuals of those
//! parameters from the template REPS starts at for each state.

use crate::method::features::{Standardizer, features};
use crate::robot::kinematics;
use crate::robot::skills::RECOVERY_DIM;
use crate::robot::world::WorldState;
use nalgebra::{DVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// Settings of the recoveries' kNN and their validation.
pub struct RecoveryConfig {
    /// k of the kNN regression (paper and authors: 3).
    pub neighbours: usize,
    /// Validation rollouts that estimate q after each query.
    pub validation_rollouts: usize,
    /// Whether the kNN regresses each REPS solution's residual from the template REPS started
    /// at for its state (and adds it to the new state's template) rather than the parameters
    /// themselves (the paper). The template follows the believed handle; a residual carries over
    /// to states the solutions' start TCP poses did not.
    #[serde(default)]
    pub residuals: bool,
}

/// One REPS query's result: a start state and the parameters that recover from it (or their
/// residual from the state's template).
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

    /// Learns that `theta` recovers from `s`.
    pub fn learn(&mut self, s: WorldState, theta: [f64; RECOVERY_DIM], cfg: &RecoveryConfig) {
        let theta = if cfg.residuals {
            let template = initial_theta(&s, self.target);
            std::array::from_fn::<f64, RECOVERY_DIM, _>(|i| theta[i] - template[i])
        } else {
            theta
        };
        self.data.push(RecoveryDatum {
            state: s,
            theta: theta.to_vec(),
        });
    }

    /// The parameters from `s`: the kNN's estimate, added to the template of `s` when it
    /// regresses residuals; None without data.
    pub fn predict(
        &self,
        s: &WorldState,
        standardizer: &Standardizer,
        cfg: &RecoveryConfig,
    ) -> Option<[f64; RECOVERY_DIM]> {
        let mut theta = self.nearest(s, standardizer, cfg.neighbours)?;
        if cfg.residuals {
            for (t, base) in theta.iter_mut().zip(initial_theta(s, self.target)) {
                *t += base;
            }
        }
        Some(theta)
    }

    /// Distance-weighted mean of the data of the `k` nearest training states, or None without
    /// data.
    fn nearest(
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

/// Where REPS starts when a recovery has no data yet, by target: back to the start (0, gripper
/// open, level, 20 cm in front of the handle), a fresh level grasp (1), holding still (2: the
/// handle is already in hand and turned), or pulling back along the door normal (3, the goal).
/// Poses are built in the door frame from the (believed) state and expressed relative to the
/// TCP pose the recovery starts from, as the 21 parameters are.
pub fn initial_theta(s: &WorldState, target: usize) -> [f64; RECOVERY_DIM] {
    let start = kinematics::tcp_pose(&s.joints());
    let door = crate::method::features::door_rotation(s.0[crate::robot::world::DOOR_YAW]);
    let handle = Vector3::from(s.handle());
    let level = start.rotation.inverse() * door;
    let keep = UnitQuaternion::identity();
    // A waypoint at `offset` (door frame) from the handle, or from the start TCP when `from_tcp`.
    let at = |offset: Vector3<f64>, from_tcp: bool| {
        let origin = if from_tcp {
            Vector3::from(s.tcp())
        } else {
            handle
        };
        start.inverse_transform_vector(&(origin + door * offset - Vector3::from(s.tcp())))
    };
    let back = start.inverse_transform_vector(&(start.rotation * Vector3::new(0.0, 0.0, -0.08)));
    let plan: [(Vector3<f64>, UnitQuaternion<f64>, f64); 3] = match target {
        0 => [
            (back, keep, 0.0),
            (at(Vector3::new(0.0, 0.0, -0.12), false), level, 0.0),
            (at(Vector3::new(0.0, 0.0, -0.2), false), level, 0.0),
        ],
        1 => [
            (back, keep, 0.0),
            (at(Vector3::new(0.0, 0.0, -0.06), false), level, 0.0),
            (at(Vector3::new(0.0, 0.0, 0.01), false), level, 1.0),
        ],
        2 => [(Vector3::zeros(), keep, 1.0); 3],
        _ => [
            (at(Vector3::new(0.0, 0.0, -0.05), true), keep, 1.0),
            (at(Vector3::new(0.0, 0.0, -0.10), true), keep, 1.0),
            (at(Vector3::new(0.0, 0.0, -0.15), true), keep, 1.0),
        ],
    };
    let mut theta = [0.0; RECOVERY_DIM];
    for (k, (p, r, closed)) in plan.iter().enumerate() {
        theta[6 * k..6 * k + 3].copy_from_slice(p.as_slice());
        theta[6 * k + 3..6 * k + 6].copy_from_slice(r.scaled_axis().as_slice());
        theta[18 + k] = *closed;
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
    use crate::robot::world;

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
        let t = p.nearest(&state(0.5), &st, 3).unwrap();
        let (w0, w1, w3) = (1.0 / 0.5, 1.0 / 0.5, 1.0 / 2.5);
        let expect = (w1 * 1.0 + w3 * 3.0) / (w0 + w1 + w3);
        assert!((t[0] - expect).abs() < 1e-12, "{} vs {expect}", t[0]);
        // An exact match returns its parameters.
        assert_eq!(p.nearest(&state(3.0), &st, 3).unwrap()[5], 3.0);
        assert!(
            RecoveryPolicy::new(0, 0)
                .nearest(&state(0.0), &st, 3)
                .is_none()
        );
    }

    #[test]
    fn residuals_are_learned_from_the_template_and_added_to_the_new_states() {
        let st = Standardizer {
            mean: vec![0.0; 7],
            scale: vec![1.0; 7],
        };
        let mut cfg = RecoveryConfig {
            neighbours: 3,
            validation_rollouts: 1,
            residuals: true,
        };
        let mut s = state(0.0);
        s.0[world::HANDLE..world::HANDLE + 3].copy_from_slice(&[0.6, 0.0, 0.8]);
        let mut p = RecoveryPolicy::new(0, 1);
        let mut theta = initial_theta(&s, 1);
        theta[0] += 0.01;
        p.learn(s, theta, &cfg);
        assert!((p.data[0].theta[0] - 0.01).abs() < 1e-12);
        assert!(p.data[0].theta[1..].iter().all(|x| x.abs() < 1e-12));
        // The handle 5 cm further: the template moves with it, the residual stays.
        let mut moved = s;
        moved.0[world::HANDLE + 1] += 0.05;
        let at = p.predict(&moved, &st, &cfg).unwrap();
        let template = initial_theta(&moved, 1);
        assert!((at[0] - template[0] - 0.01).abs() < 1e-12);
        assert_ne!(template, initial_theta(&s, 1));
        // The paper's parameters are copied as they are.
        cfg.residuals = false;
        let mut q = RecoveryPolicy::new(0, 1);
        q.learn(s, theta, &cfg);
        assert_eq!(q.predict(&moved, &st, &cfg).unwrap(), theta);
    }
}
