//! The symbolic skill graph of MetaReSkill: preconditions, failure modes and recoveries, solved by
//! value iteration for the value of each state and the value of failures (VoF) that the allocator
//! tries to raise.
//!
//! States: preconditions rho_0..rho_{k-1} and the goal rho_k (value 0), failure modes
//! f_0..f_{m-1}, and an absorbing Fail state (value -c_fail). Nominal skill i runs from rho_i and
//! on success reaches rho_{i+1}; on failure the world lands in failure mode m with probability
//! p[i][m]. A recovery (m, j) runs from f_m towards rho_j and is validated through the nominal
//! skill j after it (a precondition reached where that skill fails again is no recovery): with
//! probability q it is in rho_{j+1} two skills later (for the goal, j = k, in the goal after
//! one), otherwise in Fail. Besides the learned recoveries, a failure mode can have
//! hand-engineered ones as edges (each aimed at one precondition, with its own validated q):
//! value iteration then chooses among all of them.

use crate::method::heuristics::Heuristic;
use serde::{Deserialize, Serialize};

/// Value iteration stops once no value changes by more than this in one sweep.
const TOLERANCE: f64 = 1e-10;
/// Sweeps before giving up: a cycle that can never reach the goal or Fail diverges.
const MAX_SWEEPS: usize = 1_000_000;
/// How far a row of p may be from summing to 1 (rounding in configured numbers).
const ROW_SUM_TOLERANCE: f64 = 1e-9;

/// Why a skill graph cannot be solved.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GraphError {
    #[error("`{field}` has {len} entries, expected {expected} (one per {per})")]
    Shape {
        field: String,
        len: usize,
        expected: usize,
        per: &'static str,
    },
    #[error("`{entry}` = {value}: a probability must be a number within [0, 1]")]
    Probability { entry: String, value: f64 },
    #[error(
        "`failure_given_nominal[{row}]` sums to {sum}: a row must sum to 1 (or be all zeros: straight to Fail)"
    )]
    RowSum { row: usize, sum: f64 },
    #[error("`{field}` = {value}: must be a finite number >= 0")]
    Negative { field: String, value: f64 },
    #[error(
        "the failure modes have total size {total}: the value of failures needs a positive total"
    )]
    NoFailureMass { total: f64 },
    #[error("recovery ({m}, {j}) does not exist in the skill graph")]
    NoSuchRecovery { m: usize, j: usize },
    #[error(
        "`heuristics[{m}]` aims {heuristic} at precondition {target}: the graph has {targets} (the goal included)"
    )]
    NoSuchTarget {
        m: usize,
        heuristic: &'static str,
        target: usize,
        targets: usize,
    },
    #[error(
        "`heuristics[{m}]` lists {heuristic} after {before}: each hand-engineered recovery at most once, in the order recover-to-start, recover-to-prev, retry"
    )]
    HeuristicOrder {
        m: usize,
        heuristic: &'static str,
        before: &'static str,
    },
    #[error(
        "value iteration did not converge after {sweeps} sweeps (last change {change}): a cycle of recoveries never reaches the goal or Fail"
    )]
    NotConverged { sweeps: usize, change: f64 },
}

/// The symbolic skill graph with the current success probabilities.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkillGraph {
    /// q_nom[i]: probability that nominal skill i succeeds (len k).
    pub nominal_success: Vec<f64>,
    /// p[i][m]: probability of landing in failure mode m when skill i fails (k x m).
    pub failure_given_nominal: Vec<Vec<f64>>,
    /// q[m][j]: success probability of the recovery from f_m to rho_j and, short of the goal,
    /// of nominal skill j after it (m x (k+1), j == k is the goal); `None` when there is no such
    /// recovery.
    pub recovery_success: Vec<Vec<Option<f64>>>,
    /// |f_m|: how many failure states each failure mode clusters (weights of the VoF).
    pub failure_sizes: Vec<f64>,
    /// Cost of one skill execution.
    pub step_cost: f64,
    /// Penalty of ending in Fail.
    pub fail_cost: f64,
    /// The hand-engineered recoveries out of each failure mode: one list per failure mode, or
    /// none at all (a graph of learned recoveries only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub heuristics: Vec<Vec<HeuristicEdge>>,
}

/// A hand-engineered recovery as an edge: from its failure mode towards precondition `target`,
/// with success q validated on the discovered failures as a learned recovery's is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeuristicEdge {
    pub heuristic: Heuristic,
    pub target: usize,
    pub q: f64,
}

/// An edge out of a failure mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Edge {
    /// The learned recovery to precondition j.
    Learned(usize),
    /// A hand-engineered recovery.
    Heuristic(Heuristic),
}

/// The solved values and the high-level policy at failure modes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Values {
    /// V(rho_i) for i in 0..=k; the last entry is the goal (0).
    pub precondition: Vec<f64>,
    /// V(f_m).
    pub failure_mode: Vec<f64>,
    /// The best recovery from each failure mode (ties: a hand-engineered one, then the lowest
    /// j); `None` when the failure mode has no recovery.
    pub best_recovery: Vec<Option<Edge>>,
}

fn check_probability(entry: impl FnOnce() -> String, value: f64) -> Result<(), GraphError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(GraphError::Probability {
            entry: entry(),
            value,
        })
    }
}

fn check_nonnegative(field: &str, value: f64) -> Result<(), GraphError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(GraphError::Negative {
            field: field.to_string(),
            value,
        })
    }
}

fn check_len(
    field: String,
    len: usize,
    expected: usize,
    per: &'static str,
) -> Result<(), GraphError> {
    if len == expected {
        Ok(())
    } else {
        Err(GraphError::Shape {
            field,
            len,
            expected,
            per,
        })
    }
}

impl SkillGraph {
    /// Number of preconditions k (the goal rho_k not counted).
    pub fn preconditions(&self) -> usize {
        self.nominal_success.len()
    }

    /// Number of failure modes m (one size per failure mode defines it).
    pub fn failure_modes(&self) -> usize {
        self.failure_sizes.len()
    }

    /// Checks shapes, probabilities, row sums, sizes and costs; the first problem is reported.
    pub fn validate(&self) -> Result<(), GraphError> {
        let k = self.preconditions();
        let m = self.failure_modes();
        for (i, &q) in self.nominal_success.iter().enumerate() {
            check_probability(|| format!("nominal_success[{i}]"), q)?;
        }
        check_len(
            "failure_given_nominal".into(),
            self.failure_given_nominal.len(),
            k,
            "precondition",
        )?;
        for (i, row) in self.failure_given_nominal.iter().enumerate() {
            check_len(
                format!("failure_given_nominal[{i}]"),
                row.len(),
                m,
                "failure mode",
            )?;
            for (f, &p) in row.iter().enumerate() {
                check_probability(|| format!("failure_given_nominal[{i}][{f}]"), p)?;
            }
            let sum: f64 = row.iter().sum();
            if sum != 0.0 && (sum - 1.0).abs() > ROW_SUM_TOLERANCE {
                return Err(GraphError::RowSum { row: i, sum });
            }
        }
        check_len(
            "recovery_success".into(),
            self.recovery_success.len(),
            m,
            "failure mode",
        )?;
        for (f, row) in self.recovery_success.iter().enumerate() {
            check_len(
                format!("recovery_success[{f}]"),
                row.len(),
                k + 1,
                "precondition or the goal",
            )?;
            for (j, q) in row.iter().enumerate() {
                if let Some(q) = *q {
                    check_probability(|| format!("recovery_success[{f}][{j}]"), q)?;
                }
            }
        }
        if !self.heuristics.is_empty() {
            check_len(
                "heuristics".into(),
                self.heuristics.len(),
                m,
                "failure mode",
            )?;
        }
        for (f, edges) in self.heuristics.iter().enumerate() {
            for (e, edge) in edges.iter().enumerate() {
                if edge.target > k {
                    return Err(GraphError::NoSuchTarget {
                        m: f,
                        heuristic: edge.heuristic.name(),
                        target: edge.target,
                        targets: k + 1,
                    });
                }
                check_probability(|| format!("heuristics[{f}][{e}].q"), edge.q)?;
            }
            // The order is the tie order of value iteration's choice.
            if let Some(w) = edges.windows(2).find(|w| w[0].heuristic >= w[1].heuristic) {
                return Err(GraphError::HeuristicOrder {
                    m: f,
                    heuristic: w[1].heuristic.name(),
                    before: w[0].heuristic.name(),
                });
            }
        }
        for (f, &size) in self.failure_sizes.iter().enumerate() {
            check_nonnegative(&format!("failure_sizes[{f}]"), size)?;
        }
        check_nonnegative("step_cost", self.step_cost)?;
        check_nonnegative("fail_cost", self.fail_cost)
    }

    /// Bellman backup of a precondition: run nominal skill i.
    fn precondition_backup(&self, i: usize, pre: &[f64], fm: &[f64]) -> f64 {
        let q = self.nominal_success[i];
        let row = &self.failure_given_nominal[i];
        let failed = if row.iter().all(|&p| p == 0.0) {
            -self.fail_cost
        } else {
            row.iter().zip(fm).map(|(p, v)| p * v).sum()
        };
        -self.step_cost + q * pre[i + 1] + (1.0 - q) * failed
    }

    /// The edges out of failure mode `f`: its hand-engineered recoveries first, in their order
    /// (a known motion wins a tie; `validate` holds them to it), then the learned ones by
    /// target.
    pub fn edges(&self, f: usize) -> impl Iterator<Item = (Edge, usize, f64)> + '_ {
        self.heuristics
            .get(f)
            .into_iter()
            .flatten()
            .map(|h| (Edge::Heuristic(h.heuristic), h.target, h.q))
            .chain(
                self.recovery_success[f]
                    .iter()
                    .enumerate()
                    .filter_map(|(j, q)| q.map(|q| (Edge::Learned(j), j, q))),
            )
    }

    /// Value of having recovered to rho_j: the goal, or nominal skill j run from there and
    /// succeeded (q counts both).
    fn recovered_value(&self, j: usize, pre: &[f64]) -> f64 {
        if j == self.preconditions() {
            pre[j]
        } else {
            -self.step_cost + pre[j + 1]
        }
    }

    /// Bellman backup of a failure mode: the best recovery (the first of `edges` on ties), or
    /// Fail if none.
    fn failure_backup(&self, f: usize, pre: &[f64]) -> (f64, Option<Edge>) {
        let mut best: Option<(f64, Edge)> = None;
        for (edge, j, q) in self.edges(f) {
            let v = -self.step_cost + q * self.recovered_value(j, pre) - (1.0 - q) * self.fail_cost;
            if best.is_none_or(|(b, _)| v > b) {
                best = Some((v, edge));
            }
        }
        match best {
            Some((v, edge)) => (v, Some(edge)),
            None => (-self.fail_cost, None),
        }
    }

    /// The highest q of a hand-engineered recovery from failure mode `f` (0 without one).
    pub fn best_heuristic_q(&self, f: usize) -> f64 {
        self.heuristics
            .get(f)
            .into_iter()
            .flatten()
            .map(|h| h.q)
            .fold(0.0, f64::max)
    }

    /// The graph of the learned recoveries alone.
    pub fn without_heuristics(&self) -> SkillGraph {
        SkillGraph {
            heuristics: vec![],
            ..self.clone()
        }
    }

    /// Gauss-Seidel value iteration from all-zero values (an upper bound, since every reward is
    /// a cost), so values fall monotonically to the fixed point even through recovery cycles.
    pub fn value_iteration(&self) -> Result<Values, GraphError> {
        self.validate()?;
        let k = self.preconditions();
        let m = self.failure_modes();
        let mut pre = vec![0.0; k + 1];
        let mut fm = vec![0.0; m];
        let mut change = f64::INFINITY;
        for _ in 0..MAX_SWEEPS {
            change = 0.0_f64;
            for (f, slot) in fm.iter_mut().enumerate() {
                let (v, _) = self.failure_backup(f, &pre);
                change = change.max((v - *slot).abs());
                *slot = v;
            }
            // Backwards, so a chain is solved in one sweep.
            for i in (0..k).rev() {
                let v = self.precondition_backup(i, &pre, &fm);
                change = change.max((v - pre[i]).abs());
                pre[i] = v;
            }
            if !change.is_finite() {
                break;
            }
            if change <= TOLERANCE {
                let best_recovery = (0..m).map(|f| self.failure_backup(f, &pre).1).collect();
                return Ok(Values {
                    precondition: pre,
                    failure_mode: fm,
                    best_recovery,
                });
            }
        }
        Err(GraphError::NotConverged {
            sweeps: MAX_SWEEPS,
            change,
        })
    }

    /// VoF = sum_m |f_m| / sum_m' |f_m'| * V(f_m): how good the robot is at coming back from its
    /// failures, weighted by how often each failure mode is seen.
    pub fn value_of_failures(&self) -> Result<f64, GraphError> {
        let values = self.value_iteration()?;
        let total: f64 = self.failure_sizes.iter().sum();
        if total <= 0.0 {
            return Err(GraphError::NoFailureMass { total });
        }
        Ok(self
            .failure_sizes
            .iter()
            .zip(&values.failure_mode)
            .map(|(size, v)| size / total * v)
            .sum())
    }

    /// A copy with q[m][j] replaced; the recovery must exist and q must be a probability.
    pub fn with_recovery_success(&self, m: usize, j: usize, q: f64) -> Result<Self, GraphError> {
        check_probability(|| format!("recovery_success[{m}][{j}]"), q)?;
        let mut graph = self.clone();
        match graph
            .recovery_success
            .get_mut(m)
            .and_then(|row| row.get_mut(j))
        {
            Some(slot @ Some(_)) => {
                *slot = Some(q);
                Ok(graph)
            }
            _ => Err(GraphError::NoSuchRecovery { m, j }),
        }
    }

    /// Takes a recovery out of failure mode `m` (what the executor does once it has seen that
    /// recovery fail in an episode); one that is not there leaves the graph as it is.
    pub fn remove_recovery(&mut self, m: usize, edge: Edge) {
        match edge {
            Edge::Learned(j) => {
                if let Some(slot) = self
                    .recovery_success
                    .get_mut(m)
                    .and_then(|row| row.get_mut(j))
                {
                    *slot = None;
                }
            }
            Edge::Heuristic(h) => {
                if let Some(edges) = self.heuristics.get_mut(m) {
                    edges.retain(|e| e.heuristic != h);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-9;

    /// k = 2, one failure mode reached from both skills; recoveries from f_0 as given.
    /// q_nom = [0.8, 0.5], p = [[1], [1]], c_step = 1, c_fail = 10, |f_0| = 1.
    fn chain(recoveries: Vec<Option<f64>>) -> SkillGraph {
        SkillGraph {
            nominal_success: vec![0.8, 0.5],
            failure_given_nominal: vec![vec![1.0], vec![1.0]],
            recovery_success: vec![recoveries],
            failure_sizes: vec![1.0],
            step_cost: 1.0,
            fail_cost: 10.0,
            heuristics: vec![],
        }
    }

    #[test]
    fn chain_with_recovery_to_goal() {
        // V(f0)   = -1 + 0.5 * 0 - 0.5 * 10          = -6
        // V(rho1) = -1 + 0.5 * 0 + 0.5 * V(f0)        = -4
        // V(rho0) = -1 + 0.8 * V(rho1) + 0.2 * V(f0)  = -1 - 3.2 - 1.2 = -5.4
        let v = chain(vec![None, None, Some(0.5)])
            .value_iteration()
            .unwrap();
        assert!((v.failure_mode[0] + 6.0).abs() < EPS);
        assert!((v.precondition[1] + 4.0).abs() < EPS);
        assert!((v.precondition[0] + 5.4).abs() < EPS);
        assert_eq!(v.precondition[2], 0.0);
        assert_eq!(v.best_recovery, vec![Some(Edge::Learned(2))]);
    }

    #[test]
    fn a_removed_recovery_hands_the_failure_mode_to_the_next_best() {
        // From the hand-solved chain above: the recovery to the goal (q 0.5) is best at -6; once
        // it is removed only f0 -> rho1 (q 0.4, through skill 1 to the goal) is left:
        //   f = -1 + 0.4 * (-1 + 0) - 0.6 * 10 = -7.4.
        let mut g = chain(vec![None, Some(0.4), Some(0.5)]);
        assert_eq!(
            g.value_iteration().unwrap().best_recovery,
            vec![Some(Edge::Learned(2))]
        );
        g.remove_recovery(0, Edge::Learned(2));
        let v = g.value_iteration().unwrap();
        assert_eq!(v.best_recovery, vec![Some(Edge::Learned(1))]);
        assert!((v.failure_mode[0] + 7.4).abs() < EPS);
        g.remove_recovery(0, Edge::Learned(1));
        g.remove_recovery(0, Edge::Learned(7));
        assert_eq!(g.value_iteration().unwrap().best_recovery, vec![None]);
    }

    #[test]
    fn a_hand_engineered_edge_competes_with_the_learned_ones_and_wins_ties() {
        // Learned f0 -> goal at q 0.5 (-6, as above) against recover-to-start to rho0.
        let mut g = chain(vec![None, None, Some(0.5)]);
        let start = |q| HeuristicEdge {
            heuristic: Heuristic::RecoverToStart,
            target: 0,
            q,
        };
        g.heuristics = vec![vec![start(0.1)]];
        assert_eq!(
            g.value_iteration().unwrap().best_recovery,
            vec![Some(Edge::Learned(2))]
        );
        // At q 0.9 the cycle through rho0 is worth -3.8 / 0.55 = -6.91 < -6, so the learned
        // edge still wins; a retry to the goal at q 0.5 ties with it and wins the tie.
        g.heuristics = vec![vec![start(0.9)]];
        assert_eq!(
            g.value_iteration().unwrap().best_recovery,
            vec![Some(Edge::Learned(2))]
        );
        let retry = HeuristicEdge {
            heuristic: Heuristic::Retry,
            target: 2,
            q: 0.5,
        };
        g.heuristics = vec![vec![start(0.9), retry]];
        let v = g.value_iteration().unwrap();
        assert_eq!(
            v.best_recovery,
            vec![Some(Edge::Heuristic(Heuristic::Retry))]
        );
        assert!((v.failure_mode[0] + 6.0).abs() < EPS);
        assert_eq!(g.best_heuristic_q(0), 0.9);
        // Without the retry, the learned edge; without the learned edge too, recover-to-start.
        g.remove_recovery(0, Edge::Heuristic(Heuristic::Retry));
        assert_eq!(
            g.value_iteration().unwrap().best_recovery,
            vec![Some(Edge::Learned(2))]
        );
        g.remove_recovery(0, Edge::Learned(2));
        let v = g.value_iteration().unwrap();
        assert_eq!(
            v.best_recovery,
            vec![Some(Edge::Heuristic(Heuristic::RecoverToStart))]
        );
        assert!((v.failure_mode[0] + 3.8 / 0.55).abs() < 1e-8);
        assert!(g.without_heuristics().heuristics.is_empty());
        // An edge aimed past the goal is named.
        g.heuristics = vec![vec![HeuristicEdge {
            heuristic: Heuristic::Retry,
            target: 3,
            q: 0.5,
        }]];
        let e = g.validate().unwrap_err().to_string();
        assert!(e.contains("heuristics[0]") && e.contains("retry"), "{e}");
        // So is one out of the tie order.
        g.heuristics = vec![vec![retry, start(0.9)]];
        let e = g.validate().unwrap_err().to_string();
        assert!(
            e.contains("heuristics[0]") && e.contains("recover-to-start after retry"),
            "{e}"
        );
    }

    #[test]
    fn chain_with_recovery_cycle_back_to_start() {
        // Only f0 -> rho0 with q = 0.9, through skill 0 to rho1. With a = V(rho0), b = V(rho1),
        // f = V(f0):
        //   f = -1 + 0.9 (-1 + b) - 0.1 * 10 = -2.9 + 0.9 b
        //   b = -1 + 0.5 * 0 + 0.5 f
        //   a = -1 + 0.8 b + 0.2 f = -1.8 + 0.6 f
        //   f = -2.9 + 0.9 (-1 + 0.5 f) = -3.8 + 0.45 f  =>  f = -3.8 / 0.55
        let f = -3.8 / 0.55;
        let v = chain(vec![Some(0.9), None, None])
            .value_iteration()
            .unwrap();
        assert!((v.failure_mode[0] - f).abs() < 1e-8, "{v:?}");
        assert!((v.precondition[0] - (-1.8 + 0.6 * f)).abs() < 1e-8);
        assert!((v.precondition[1] - (-1.0 + 0.5 * f)).abs() < 1e-8);
        assert_eq!(v.best_recovery, vec![Some(Edge::Learned(0))]);
    }

    #[test]
    fn best_recovery_picks_the_better_target() {
        // Goal with q = 0.5 gives -6; the cycle via rho0 would give -2 + 0.9 * (-1 + V(rho1)),
        // V(rho1) = -1 + 0.5 * -6 = -4, so -6.5 under that policy, and the goal wins.
        let v = chain(vec![Some(0.9), None, Some(0.5)])
            .value_iteration()
            .unwrap();
        assert_eq!(v.best_recovery, vec![Some(Edge::Learned(2))]);
        assert!((v.failure_mode[0] + 6.0).abs() < EPS);
        // Goal with q = 0.1 gives -1 - 9 = -10 < -3.8 / 0.55 of the cycle, so the cycle wins.
        let v = chain(vec![Some(0.9), None, Some(0.1)])
            .value_iteration()
            .unwrap();
        assert_eq!(v.best_recovery, vec![Some(Edge::Learned(0))]);
        assert!((v.failure_mode[0] + 3.8 / 0.55).abs() < 1e-8);
    }

    #[test]
    fn value_of_failures_weights_by_size() {
        // k = 1, p = [[0.5, 0.5]]. f0 -> goal with q = 0.8: -1 - 0.2 * 10 = -3; f1 has no
        // recovery: -10. Sizes [3, 1]: VoF = 0.75 * -3 + 0.25 * -10 = -4.75.
        // V(rho0) = -1 + 0.5 * 0 + 0.5 * (0.5 * -3 + 0.5 * -10) = -4.25.
        let g = SkillGraph {
            nominal_success: vec![0.5],
            failure_given_nominal: vec![vec![0.5, 0.5]],
            recovery_success: vec![vec![None, Some(0.8)], vec![None, None]],
            failure_sizes: vec![3.0, 1.0],
            step_cost: 1.0,
            fail_cost: 10.0,
            heuristics: vec![],
        };
        assert!((g.value_of_failures().unwrap() + 4.75).abs() < EPS);
        let v = g.value_iteration().unwrap();
        assert!((v.precondition[0] + 4.25).abs() < EPS);
        assert_eq!(v.best_recovery, vec![Some(Edge::Learned(1)), None]);
        // Replacing q[0][1] by 1.0: V(f0) = -1, VoF = 0.75 * -1 + 0.25 * -10 = -3.25.
        let better = g.with_recovery_success(0, 1, 1.0).unwrap();
        assert!((better.value_of_failures().unwrap() + 3.25).abs() < EPS);
        assert_eq!(
            g.with_recovery_success(1, 1, 0.5),
            Err(GraphError::NoSuchRecovery { m: 1, j: 1 })
        );
    }

    #[test]
    fn empty_failure_row_goes_straight_to_fail() {
        // V(rho0) = -1 + 0.5 * 0 + 0.5 * -10 = -6, whatever f0 is worth.
        let mut g = chain(vec![None, None, Some(1.0)]);
        g.nominal_success = vec![0.5];
        g.failure_given_nominal = vec![vec![0.0]];
        g.recovery_success = vec![vec![None, Some(1.0)]];
        let v = g.value_iteration().unwrap();
        assert!((v.precondition[0] + 6.0).abs() < EPS);
    }

    #[test]
    fn zero_step_cost_is_the_paper_formula() {
        // V(f0) = q V(rho_goal) - (1 - q) c_fail = 0.7 * 0 - 0.3 * 10 = -3.
        let mut g = chain(vec![None, None, Some(0.7)]);
        g.step_cost = 0.0;
        let v = g.value_iteration().unwrap();
        assert!((v.failure_mode[0] + 3.0).abs() < EPS);
    }

    #[test]
    fn certain_cycle_with_costs_does_not_converge() {
        // rho1 always fails into f0, whose only recovery always returns to rho0 and skill 0
        // from there always reaches rho1 again: -3 per lap.
        let mut g = chain(vec![Some(1.0), None, None]);
        g.nominal_success = vec![1.0, 0.0];
        assert!(matches!(
            g.value_iteration(),
            Err(GraphError::NotConverged { .. })
        ));
    }

    #[test]
    fn validation_names_the_bad_entry() {
        let mut g = chain(vec![None, Some(1.2), None]);
        let e = g.validate().unwrap_err();
        assert_eq!(
            e,
            GraphError::Probability {
                entry: "recovery_success[0][1]".into(),
                value: 1.2
            }
        );
        assert!(e.to_string().contains("recovery_success[0][1]"));

        g = chain(vec![None, None, Some(0.5)]);
        g.nominal_success[1] = f64::NAN;
        let e = g.validate().unwrap_err();
        assert!(
            matches!(&e, GraphError::Probability { entry, value } if entry == "nominal_success[1]" && value.is_nan())
        );
        assert!(e.to_string().contains("`nominal_success[1]` = NaN"), "{e}");

        g = chain(vec![None, Some(0.5)]);
        let e = g.validate().unwrap_err();
        assert_eq!(
            e,
            GraphError::Shape {
                field: "recovery_success[0]".into(),
                len: 2,
                expected: 3,
                per: "precondition or the goal"
            }
        );
        assert_eq!(
            e.to_string(),
            "`recovery_success[0]` has 2 entries, expected 3 (one per precondition or the goal)"
        );

        g = chain(vec![None, None, Some(0.5)]);
        g.failure_given_nominal[0] = vec![0.5, 0.5];
        assert!(
            g.validate()
                .unwrap_err()
                .to_string()
                .contains("failure_given_nominal[0]")
        );

        g = chain(vec![None, None, Some(0.5)]);
        g.failure_given_nominal = vec![vec![1.0], vec![0.6]];
        assert_eq!(g.validate(), Err(GraphError::RowSum { row: 1, sum: 0.6 }));

        g = chain(vec![None, None, Some(0.5)]);
        g.fail_cost = -1.0;
        assert!(g.validate().unwrap_err().to_string().contains("fail_cost"));

        g = chain(vec![None, None, Some(0.5)]);
        g.failure_sizes = vec![0.0];
        assert_eq!(
            g.value_of_failures(),
            Err(GraphError::NoFailureMass { total: 0.0 })
        );
    }
}
