//! Which recovery gets the next REPS query. MetaReSkill looks ahead one step: it bounds how much
//! each recovery's success probability may still rise (a Student-t upper confidence limit on its
//! recent improvements) and trains the one whose optimistic improvement raises the value of
//! failures (VoF) of the skill graph the most. Round-robin and UCB1 are the baselines.

use crate::method::graph::{GraphError, SkillGraph};
use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

/// How closely the graph's q must match the latest recorded q of a recovery.
const SYNC_TOLERANCE: f64 = 1e-12;

/// A recovery: (failure mode m, target precondition j; j == k is the goal).
pub type RecoveryId = (usize, usize);

/// Why no recovery could be chosen or recorded.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum AllocateError {
    #[error("`{name}` = {value}: {reason}")]
    Parameter {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("{recoveries} recoveries but {initial_q} initial success probabilities")]
    LengthMismatch { recoveries: usize, initial_q: usize },
    #[error("recovery {0:?} is listed twice")]
    Duplicate(RecoveryId),
    #[error("recovery {0:?} is not tracked by the allocator")]
    Unknown(RecoveryId),
    #[error("recovery {recovery:?}: q = {q} is not a probability within [0, 1]")]
    Probability { recovery: RecoveryId, q: f64 },
    #[error("recovery {recovery:?}: VoF before {before} / after {after} must be finite")]
    Vof {
        recovery: RecoveryId,
        before: f64,
        after: f64,
    },
    #[error("recovery {recovery:?} has no q history")]
    EmptyHistory { recovery: RecoveryId },
    #[error(
        "recovery {recovery:?}: the graph has q = {graph:?} but the latest recorded q is {recorded}; keep the graph in sync"
    )]
    OutOfSync {
        recovery: RecoveryId,
        graph: Option<f64>,
        recorded: f64,
    },
    #[error("skill graph: {0}")]
    Graph(#[from] GraphError),
}

/// How to spend the REPS budget (built from the profile's `allocation` section).
#[derive(Clone, Debug, PartialEq)]
pub enum Allocator {
    /// Round-robin for `warmup_rounds` rounds (so each recovery has a trend), then the largest
    /// optimistic VoF J^U using the last `window` improvements at confidence `alpha`.
    MetaReSkill {
        warmup_rounds: usize,
        alpha: f64,
        window: usize,
    },
    /// Cycle over the recoveries in row-major order.
    RoundRobin,
    /// UCB1 on the VoF gain of each pull, after `initial_pulls` round-robin pulls of every arm.
    Ucb1 { c: f64, initial_pulls: usize },
}

/// One recovery's training record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Record {
    recovery: RecoveryId,
    /// Validated q before any training, then after each REPS query.
    q_history: Vec<f64>,
    /// VoF after minus VoF before, per REPS query.
    gains: Vec<f64>,
}

impl Record {
    fn q(&self) -> Result<f64, AllocateError> {
        self.q_history
            .last()
            .copied()
            .ok_or(AllocateError::EmptyHistory {
                recovery: self.recovery,
            })
    }

    fn pulls(&self) -> usize {
        self.gains.len()
    }
}

/// What the allocator knows: per recovery (kept in row-major order) the q history and the VoF
/// gains of its pulls.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AllocationState {
    records: Vec<Record>,
}

/// The choice and why (for the training log).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    pub recovery: RecoveryId,
    /// Its current q.
    pub q: f64,
    /// The optimistic q used by MetaReSkill (equal to `q` for the other rules).
    pub q_upper: f64,
    /// What was maximised: J^U for MetaReSkill, the UCB1 index for UCB1, and minus the number
    /// of pulls for round-robin picks (including warm-up and initial pulls).
    pub score: f64,
}

fn check_q(recovery: RecoveryId, q: f64) -> Result<(), AllocateError> {
    if (0.0..=1.0).contains(&q) {
        Ok(())
    } else {
        Err(AllocateError::Probability { recovery, q })
    }
}

impl AllocationState {
    /// Tracks `recoveries` with their validated q before training (same order).
    pub fn new(recoveries: &[RecoveryId], initial_q: &[f64]) -> Result<Self, AllocateError> {
        if recoveries.len() != initial_q.len() {
            return Err(AllocateError::LengthMismatch {
                recoveries: recoveries.len(),
                initial_q: initial_q.len(),
            });
        }
        let mut records = Vec::with_capacity(recoveries.len());
        for (&recovery, &q) in recoveries.iter().zip(initial_q) {
            check_q(recovery, q)?;
            records.push(Record {
                recovery,
                q_history: vec![q],
                gains: Vec::new(),
            });
        }
        records.sort_by_key(|r| r.recovery);
        if let Some(w) = records.windows(2).find(|w| w[0].recovery == w[1].recovery) {
            return Err(AllocateError::Duplicate(w[0].recovery));
        }
        Ok(Self { records })
    }

    fn record_mut(&mut self, r: RecoveryId) -> Result<&mut Record, AllocateError> {
        self.records
            .iter_mut()
            .find(|x| x.recovery == r)
            .ok_or(AllocateError::Unknown(r))
    }

    /// Records that `r` was trained for one REPS query: its new validated q and the VoF before
    /// and after (their difference is the UCB1 reward).
    pub fn record(
        &mut self,
        r: RecoveryId,
        q: f64,
        vof_before: f64,
        vof_after: f64,
    ) -> Result<(), AllocateError> {
        check_q(r, q)?;
        if !vof_before.is_finite() || !vof_after.is_finite() {
            return Err(AllocateError::Vof {
                recovery: r,
                before: vof_before,
                after: vof_after,
            });
        }
        let record = self.record_mut(r)?;
        record.q_history.push(q);
        record.gains.push(vof_after - vof_before);
        Ok(())
    }

    /// REPS queries spent so far.
    pub fn queries(&self) -> usize {
        self.records.iter().map(Record::pulls).sum()
    }

    /// The q history of `r` (initial q first); empty if `r` is not tracked.
    pub fn q_history(&self, r: RecoveryId) -> &[f64] {
        self.records
            .iter()
            .find(|x| x.recovery == r)
            .map_or(&[], |x| &x.q_history)
    }
}

/// One-sided upper confidence limit of the mean improvement: mean + t_{alpha, n-1} s / sqrt(n)
/// with s the sample standard deviation; the mean alone for n = 1 (no spread to estimate) and 0
/// for no improvements at all (no evidence of progress).
pub fn student_t_upper(diffs: &[f64], alpha: f64) -> Result<f64, AllocateError> {
    check_alpha(alpha)?;
    let n = diffs.len();
    if n == 0 {
        return Ok(0.0);
    }
    let mean = diffs.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return Ok(mean);
    }
    let var = diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
        .map_err(|_| AllocateError::Parameter {
            name: "degrees of freedom",
            value: (n - 1) as f64,
            reason: "Student-t needs a positive number of degrees of freedom",
        })?
        .inverse_cdf(alpha);
    Ok(mean + t * var.sqrt() / (n as f64).sqrt())
}

fn check_alpha(alpha: f64) -> Result<(), AllocateError> {
    if alpha > 0.0 && alpha < 1.0 {
        Ok(())
    } else {
        Err(AllocateError::Parameter {
            name: "alpha",
            value: alpha,
            reason: "confidence level must be within (0, 1)",
        })
    }
}

/// MetaReSkill scores closer than this are equal (VoF sums carry rounding error).
const SCORE_TIE: f64 = 1e-12;

/// The candidate with the highest score; ties go to the lowest recovery in row-major order.
fn best(candidates: Vec<Choice>) -> Option<Choice> {
    candidates.into_iter().reduce(|a, b| {
        if b.score > a.score || (b.score == a.score && b.recovery < a.recovery) {
            b
        } else {
            a
        }
    })
}

/// Round-robin as a rule on the state: the least-trained recovery, lowest first.
fn least_trained(active: &[(&Record, f64)]) -> Option<Choice> {
    best(
        active
            .iter()
            .map(|&(r, q)| Choice {
                recovery: r.recovery,
                q,
                q_upper: q,
                score: -(r.pulls() as f64),
            })
            .collect(),
    )
}

impl Allocator {
    /// Checks the parameters: alpha in (0, 1), window >= 1, warm-up >= 1 (MetaReSkill needs an
    /// improvement to extrapolate), c finite and >= 0, initial pulls >= 1 (UCB1 divides by them).
    pub fn validate(&self) -> Result<(), AllocateError> {
        match *self {
            Allocator::MetaReSkill {
                warmup_rounds,
                alpha,
                window,
            } => {
                check_alpha(alpha)?;
                if window < 1 {
                    return Err(AllocateError::Parameter {
                        name: "window",
                        value: window as f64,
                        reason: "must be at least 1 improvement",
                    });
                }
                if warmup_rounds < 1 {
                    return Err(AllocateError::Parameter {
                        name: "warmup_rounds",
                        value: warmup_rounds as f64,
                        reason: "must be at least 1 round so every recovery has an improvement",
                    });
                }
                Ok(())
            }
            Allocator::RoundRobin => Ok(()),
            Allocator::Ucb1 { c, initial_pulls } => {
                if !(c.is_finite() && c >= 0.0) {
                    return Err(AllocateError::Parameter {
                        name: "c",
                        value: c,
                        reason: "exploration weight must be a finite number >= 0",
                    });
                }
                if initial_pulls < 1 {
                    return Err(AllocateError::Parameter {
                        name: "initial_pulls",
                        value: initial_pulls as f64,
                        reason: "must be at least 1 pull per arm",
                    });
                }
                Ok(())
            }
        }
    }

    /// The next recovery to train, or `None` when every recovery is retired (q >= retire_at).
    /// The graph must hold each tracked recovery's latest q.
    pub fn choose(
        &self,
        graph: &SkillGraph,
        state: &AllocationState,
        retire_at: f64,
    ) -> Result<Option<Choice>, AllocateError> {
        self.validate()?;
        if retire_at.is_nan() {
            return Err(AllocateError::Parameter {
                name: "retire_at",
                value: retire_at,
                reason: "must be a number",
            });
        }
        let mut active = Vec::new();
        for record in &state.records {
            let q = record.q()?;
            let (m, j) = record.recovery;
            let in_graph = graph
                .recovery_success
                .get(m)
                .and_then(|row| row.get(j))
                .copied()
                .flatten();
            if in_graph.is_none_or(|g| (g - q).abs() > SYNC_TOLERANCE) {
                return Err(AllocateError::OutOfSync {
                    recovery: record.recovery,
                    graph: in_graph,
                    recorded: q,
                });
            }
            // A failure mode a hand-engineered edge of the graph already recovers from needs no
            // learning.
            if q < retire_at && graph.best_heuristic_q(m) < retire_at {
                active.push((record, q));
            }
        }
        let under = |pulls: usize| active.iter().any(|(r, _)| r.pulls() < pulls);
        match *self {
            Allocator::RoundRobin => Ok(least_trained(&active)),
            Allocator::MetaReSkill {
                warmup_rounds,
                alpha,
                window,
            } => {
                if under(warmup_rounds) {
                    return Ok(least_trained(&active));
                }
                let mut candidates: Vec<(Choice, usize)> = Vec::with_capacity(active.len());
                for &(r, q) in &active {
                    let recent = &r.q_history[r.q_history.len().saturating_sub(window + 1)..];
                    let diffs: Vec<f64> = recent.windows(2).map(|w| w[1] - w[0]).collect();
                    let ucl = student_t_upper(&diffs, alpha)?;
                    let q_upper = (q + ucl.max(0.0)).clamp(0.0, 1.0);
                    let (m, j) = r.recovery;
                    // An optimistic q can close a loop that never reaches the goal: such a bound
                    // promises nothing.
                    let score = match graph
                        .with_recovery_success(m, j, q_upper)?
                        .value_of_failures()
                    {
                        Ok(v) => v,
                        Err(GraphError::NotConverged { .. }) => f64::NEG_INFINITY,
                        Err(e) => return Err(e.into()),
                    };
                    let choice = Choice {
                        recovery: r.recovery,
                        q,
                        q_upper,
                        score,
                    };
                    candidates.push((choice, r.pulls()));
                }
                // When no bound promises more than another (e.g. every q is flat), the least
                // trained goes first rather than the first in row-major order forever.
                Ok(candidates
                    .into_iter()
                    .reduce(|a, b| {
                        let tie = (b.0.score - a.0.score).abs() <= SCORE_TIE;
                        let better = if tie {
                            (b.1, b.0.recovery) < (a.1, a.0.recovery)
                        } else {
                            b.0.score > a.0.score
                        };
                        if better { b } else { a }
                    })
                    .map(|(c, _)| c))
            }
            Allocator::Ucb1 { c, initial_pulls } => {
                if under(initial_pulls) {
                    return Ok(least_trained(&active));
                }
                let total = state.queries() as f64;
                Ok(best(
                    active
                        .iter()
                        .map(|&(r, q)| {
                            let n = r.pulls() as f64;
                            let mean = r.gains.iter().sum::<f64>() / n;
                            Choice {
                                recovery: r.recovery,
                                q,
                                q_upper: q,
                                score: mean + c * (2.0 * total.ln() / n).sqrt(),
                            }
                        })
                        .collect(),
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::graph::HeuristicEdge;
    use crate::method::heuristics::Heuristic;

    const EPS: f64 = 1e-9;
    const META: Allocator = Allocator::MetaReSkill {
        warmup_rounds: 2,
        alpha: 0.95,
        window: 3,
    };

    /// k = 1, p = [[0.5, 0.5]], c_step = 1, c_fail = 10; `q[m]` are the recoveries of f_m to
    /// rho_0 and to the goal. A recovery to the goal is worth V(f) = -1 - (1 - q) 10 = 10 q - 11.
    fn graph(q: [[Option<f64>; 2]; 2], sizes: [f64; 2]) -> SkillGraph {
        SkillGraph {
            nominal_success: vec![0.5],
            failure_given_nominal: vec![vec![0.5, 0.5]],
            recovery_success: q.iter().map(|row| row.to_vec()).collect(),
            failure_sizes: sizes.to_vec(),
            step_cost: 1.0,
            fail_cost: 10.0,
            heuristics: vec![],
        }
    }

    /// A state whose recoveries went through the given q histories (gains 0), and the graph
    /// with their latest q.
    fn trained(
        histories: &[(RecoveryId, &[f64])],
        mut g: SkillGraph,
    ) -> (AllocationState, SkillGraph) {
        let ids: Vec<_> = histories.iter().map(|h| h.0).collect();
        let first: Vec<_> = histories.iter().map(|h| h.1[0]).collect();
        let mut s = AllocationState::new(&ids, &first).unwrap();
        for &(r, h) in histories {
            for &q in &h[1..] {
                s.record(r, q, 0.0, 0.0).unwrap();
            }
            g = g
                .with_recovery_success(r.0, r.1, *h.last().unwrap())
                .unwrap();
        }
        (s, g)
    }

    /// Runs `n` choices, recording each with unchanged q and the given gain.
    fn run(
        a: &Allocator,
        g: &SkillGraph,
        s: &mut AllocationState,
        n: usize,
        gain: impl Fn(RecoveryId) -> f64,
    ) -> Vec<RecoveryId> {
        (0..n)
            .map(|_| {
                let c = a.choose(g, s, 0.99).unwrap().unwrap();
                s.record(c.recovery, c.q, 0.0, gain(c.recovery)).unwrap();
                c.recovery
            })
            .collect()
    }

    #[test]
    fn flat_bounds_go_to_the_least_trained_recovery() {
        // No recovery is improving, so every J^U equals the VoF: the one trained least goes next,
        // not the first in row-major order again and again.
        let g = graph([[Some(0.0), Some(0.0)], [Some(0.0), Some(0.0)]], [1.0, 1.0]);
        let (mut s, g) = trained(
            &[
                ((0, 0), &[0.0, 0.0, 0.0, 0.0]),
                ((0, 1), &[0.0, 0.0, 0.0]),
                ((1, 0), &[0.0, 0.0, 0.0]),
                ((1, 1), &[0.0, 0.0, 0.0]),
            ],
            g,
        );
        let picks = run(&META, &g, &mut s, 4, |_| 0.0);
        assert_eq!(picks, vec![(0, 1), (1, 0), (1, 1), (0, 0)]);
    }

    #[test]
    fn a_failure_mode_a_hand_engineered_edge_recovers_from_gets_no_query() {
        let mut g = graph([[Some(0.0), Some(0.0)], [Some(0.0), Some(0.0)]], [1.0, 1.0]);
        let retry = |q| HeuristicEdge {
            heuristic: Heuristic::Retry,
            target: 1,
            q,
        };
        g.heuristics = vec![vec![retry(1.0)], vec![retry(0.5)]];
        let (mut s, g) = trained(
            &[
                ((0, 0), &[0.0]),
                ((0, 1), &[0.0]),
                ((1, 0), &[0.0]),
                ((1, 1), &[0.0]),
            ],
            g,
        );
        let picks = run(&META, &g, &mut s, 6, |_| 0.0);
        assert!(picks.iter().all(|r| r.0 == 1), "{picks:?}");
        // Without the edge f_0's recoveries are trained too.
        let mut g = g.without_heuristics();
        g.heuristics = vec![vec![retry(0.98)], vec![retry(0.5)]];
        let picks = run(&META, &g, &mut s, 6, |_| 0.0);
        assert!(picks.iter().any(|r| r.0 == 0), "{picks:?}");
    }

    #[test]
    fn student_t_upper_matches_tables() {
        // [0, 0.1, 0.2]: mean 0.1, s 0.1, n 3, t_{0.95,2} = 2.919986.
        let u = student_t_upper(&[0.0, 0.1, 0.2], 0.95).unwrap();
        assert!(
            (u - (0.1 + 2.919986 * 0.1 / 3f64.sqrt())).abs() < 1e-6,
            "{u}"
        );
        // [0.1 x4, 0.2]: mean 0.12, s^2 = (4 * 0.0004 + 0.0064) / 4 = 0.002, t_{0.95,4} = 2.131847.
        let u = student_t_upper(&[0.1, 0.1, 0.1, 0.1, 0.2], 0.95).unwrap();
        let expected = 0.12 + 2.131847 * 0.002f64.sqrt() / 5f64.sqrt();
        assert!((u - expected).abs() < 1e-6, "{u}");
        assert_eq!(student_t_upper(&[0.3], 0.95).unwrap(), 0.3);
        assert_eq!(student_t_upper(&[], 0.95).unwrap(), 0.0);
        assert!(matches!(
            student_t_upper(&[0.1, 0.2], 1.5),
            Err(AllocateError::Parameter { name: "alpha", .. })
        ));
    }

    #[test]
    fn meta_reskill_warms_up_round_robin_then_scores_vof() {
        let g = graph([[Some(0.5), Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]);
        // Given out of order: round-robin still goes row-major.
        let mut s = AllocationState::new(&[(1, 1), (0, 1), (0, 0)], &[0.5; 3]).unwrap();
        let order = run(&META, &g, &mut s, 6, |_| 0.0);
        let round = [(0, 0), (0, 1), (1, 1)];
        assert_eq!(order, [round, round].concat());
        assert_eq!(s.queries(), 6);
        assert_eq!(s.q_history((0, 1)), &[0.5, 0.5, 0.5]);
        // After warm-up nothing rises, so J^U is the current VoF: f1 = 10 * 0.5 - 11 = -6, and
        // f0 = -6 too (to goal: -6; to rho0: -1 + 0.5 V(rho0) - 5 with V(rho0) = -1 + 0.5 * -6
        // = -4 gives -8). VoF = -6; the tie goes to (0, 0).
        let c = META.choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (0, 0));
        assert!((c.score + 6.0).abs() < EPS);
        assert_eq!(c.q_upper, 0.5);
    }

    #[test]
    fn meta_reskill_prefers_the_rising_recovery() {
        // Both at q = 0.7 (V = -4). (0, 1) is flat: J^U = (-4 - 4) / 2 = -4. (1, 1) rose by 0.1
        // twice (s = 0): q^U = 0.8, V = -3, J^U = (-4 - 3) / 2 = -3.5.
        let (s, g) = trained(
            &[((0, 1), &[0.7, 0.7, 0.7]), ((1, 1), &[0.5, 0.6, 0.7])],
            graph([[None, Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]),
        );
        let c = META.choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (1, 1));
        assert!((c.q_upper - 0.8).abs() < 1e-9);
        assert!((c.score + 3.5).abs() < 1e-8);
    }

    #[test]
    fn meta_reskill_prefers_the_larger_failure_mode() {
        // Same histories; sizes [1, 3]. Raising f1 to 0.8: (1 * -4 + 3 * -3) / 4 = -3.25;
        // raising f0: (1 * -3 + 3 * -4) / 4 = -3.75.
        let h: &[f64] = &[0.5, 0.6, 0.7];
        let (s, g) = trained(
            &[((0, 1), h), ((1, 1), h)],
            graph([[None, Some(0.5)], [None, Some(0.5)]], [1.0, 3.0]),
        );
        let c = META.choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (1, 1));
        assert!((c.score + 3.25).abs() < 1e-8);
    }

    #[test]
    fn meta_reskill_upper_bound_is_clamped() {
        // (0, 1): diffs [0.1, 0.2], mean 0.15, s = 0.0707107, t_{0.95,1} = 6.313752:
        // UCL = 0.15 + 6.313752 * 0.05 = 0.466, q^U = clamp(0.8 + 0.466) = 1, V = -1;
        // J^U = (-1 - 6) / 2 = -3.5. (1, 1) flat at 0.5: J^U = (-3 - 6) / 2 = -4.5.
        let (s, g) = trained(
            &[((0, 1), &[0.5, 0.6, 0.8]), ((1, 1), &[0.5, 0.5, 0.5])],
            graph([[None, Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]),
        );
        let c = META.choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (0, 1));
        assert_eq!(c.q_upper, 1.0);
        assert!((c.score + 3.5).abs() < 1e-8);
    }

    #[test]
    fn meta_reskill_looks_only_at_the_window() {
        let (s, g) = trained(
            &[((0, 1), &[0.0, 0.5, 0.5, 0.5, 0.5])],
            graph([[None, Some(0.5)], [None, None]], [1.0, 1.0]),
        );
        // Window 3: diffs [0, 0, 0], no rise.
        let c = META.choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.q_upper, 0.5);
        // Window 4: diffs [0.5, 0, 0, 0], mean 0.125, s = 0.25, t_{0.95,3} = 2.353363:
        // UCL = 0.125 + 2.353363 * 0.25 / 2.
        let wide = Allocator::MetaReSkill {
            warmup_rounds: 2,
            alpha: 0.95,
            window: 4,
        };
        let c = wide.choose(&g, &s, 0.99).unwrap().unwrap();
        assert!(
            (c.q_upper - (0.625 + 2.353363 * 0.125)).abs() < 1e-6,
            "{c:?}"
        );
    }

    #[test]
    fn retired_recoveries_are_never_chosen() {
        // (0, 1) rose most but reached 0.995 >= 0.99.
        let g0 = graph([[None, Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]);
        let (s, g) = trained(
            &[((0, 1), &[0.5, 0.7, 0.995]), ((1, 1), &[0.5, 0.5, 0.5])],
            g0.clone(),
        );
        for a in [&META, &Allocator::RoundRobin] {
            assert_eq!(a.choose(&g, &s, 0.99).unwrap().unwrap().recovery, (1, 1));
        }
        let (s, g) = trained(
            &[((0, 1), &[0.5, 0.7, 0.995]), ((1, 1), &[0.5, 0.5, 0.99])],
            g0,
        );
        for a in [&META, &Allocator::RoundRobin] {
            assert_eq!(a.choose(&g, &s, 0.99).unwrap(), None);
        }
    }

    #[test]
    fn round_robin_cycles_row_major_and_skips_retired() {
        let g = graph([[Some(0.5), Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]);
        let mut s = AllocationState::new(&[(0, 1), (1, 1), (0, 0)], &[0.5; 3]).unwrap();
        let order = run(&Allocator::RoundRobin, &g, &mut s, 4, |_| 0.0);
        assert_eq!(order, [(0, 0), (0, 1), (1, 1), (0, 0)]);
        // (0, 1) now retires; the cycle goes on without it.
        s.record((0, 1), 0.99, 0.0, 0.0).unwrap();
        let g = g.with_recovery_success(0, 1, 0.99).unwrap();
        let order = run(&Allocator::RoundRobin, &g, &mut s, 4, |_| 0.0);
        assert_eq!(order, [(1, 1), (0, 0), (1, 1), (0, 0)]);
    }

    #[test]
    fn ucb1_pulls_each_arm_first_then_exploits() {
        let g = graph([[None, Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]);
        let greedy = Allocator::Ucb1 {
            c: 0.0,
            initial_pulls: 2,
        };
        let mut s = AllocationState::new(&[(0, 1), (1, 1)], &[0.5, 0.5]).unwrap();
        let gain = |r: RecoveryId| if r == (0, 1) { 0.1 } else { 0.3 };
        let order = run(&greedy, &g, &mut s, 4, gain);
        assert_eq!(order, [(0, 1), (1, 1), (0, 1), (1, 1)]);
        let c = greedy.choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (1, 1));
        assert!((c.score - 0.3).abs() < EPS);
    }

    #[test]
    fn ucb1_explores_the_under_pulled_arm_for_large_c() {
        // (0, 1): 5 pulls of gain 0.1; (1, 1): 1 pull of gain 0.05; N = 6.
        let g = graph([[None, Some(0.5)], [None, Some(0.5)]], [1.0, 1.0]);
        let mut s = AllocationState::new(&[(0, 1), (1, 1)], &[0.5, 0.5]).unwrap();
        for _ in 0..5 {
            s.record((0, 1), 0.5, 1.0, 1.1).unwrap();
        }
        s.record((1, 1), 0.5, 1.0, 1.05).unwrap();
        let ucb = |c| Allocator::Ucb1 {
            c,
            initial_pulls: 1,
        };
        let c = ucb(0.0).choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (0, 1));
        assert!((c.score - 0.1).abs() < 1e-9);
        // c = 10: (0, 1) scores 0.1 + 10 sqrt(2 ln 6 / 5) = 8.566, (1, 1) 0.05 + 10 sqrt(2 ln 6)
        // = 18.980.
        let c = ucb(10.0).choose(&g, &s, 0.99).unwrap().unwrap();
        assert_eq!(c.recovery, (1, 1));
        assert!((c.score - 18.98018).abs() < 1e-4, "{c:?}");
    }

    #[test]
    fn bad_input_is_reported() {
        assert_eq!(
            AllocationState::new(&[(0, 1)], &[0.5, 0.5]),
            Err(AllocateError::LengthMismatch {
                recoveries: 1,
                initial_q: 2
            })
        );
        assert_eq!(
            AllocationState::new(&[(0, 1), (0, 1)], &[0.5, 0.5]),
            Err(AllocateError::Duplicate((0, 1)))
        );
        let mut s = AllocationState::new(&[(0, 1)], &[0.5]).unwrap();
        assert_eq!(
            s.record((1, 1), 0.5, 0.0, 0.0),
            Err(AllocateError::Unknown((1, 1)))
        );
        assert!(matches!(
            s.record((0, 1), f64::NAN, 0.0, 0.0),
            Err(AllocateError::Probability {
                recovery: (0, 1),
                ..
            })
        ));
        assert_eq!(s.queries(), 0);
        // The graph still says 0.5 after (0, 1) was trained to 0.6.
        let g = graph([[None, Some(0.5)], [None, None]], [1.0, 1.0]);
        s.record((0, 1), 0.6, 0.0, 0.0).unwrap();
        let e = Allocator::RoundRobin.choose(&g, &s, 0.99).unwrap_err();
        assert_eq!(
            e,
            AllocateError::OutOfSync {
                recovery: (0, 1),
                graph: Some(0.5),
                recorded: 0.6
            }
        );
        for (a, name) in [
            (
                Allocator::MetaReSkill {
                    warmup_rounds: 2,
                    alpha: 1.0,
                    window: 3,
                },
                "alpha",
            ),
            (
                Allocator::MetaReSkill {
                    warmup_rounds: 2,
                    alpha: 0.95,
                    window: 0,
                },
                "window",
            ),
            (
                Allocator::Ucb1 {
                    c: -0.1,
                    initial_pulls: 4,
                },
                "c",
            ),
        ] {
            let e = a.validate().unwrap_err();
            assert!(
                matches!(e, AllocateError::Parameter { name: n, .. } if n == name),
                "{e}"
            );
        }
    }
}
