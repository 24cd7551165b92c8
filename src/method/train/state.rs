//! The training state: everything training has learned and decided so far, the model in the
//! making, and the log of its allocation rounds.

use super::config::TrainConfig;
use crate::method::allocate::{AllocationState, RecoveryId};
use crate::method::cluster::FailureModes;
use crate::method::discovery::Discovery;
use crate::method::graph::SkillGraph;
use crate::method::precondition::Chain;
use crate::method::recovery::RecoveryPolicy;
use serde::{Deserialize, Serialize};

/// One round of allocation: what was trained and what it gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundLog {
    pub query: usize,
    pub failure_mode: usize,
    pub target: usize,
    pub q_before: f64,
    pub q: f64,
    pub q_upper: f64,
    pub vof: f64,
    /// Highest REPS return of the query (None when the failure mode had no sample).
    pub best_return: Option<f64>,
    /// Success rate of the query's last REPS update.
    pub reps_success: Option<f64>,
    pub rollouts: usize,
}

/// Everything training has learned and decided so far: the model in the making.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainingState {
    pub config: TrainConfig,
    pub chain: Chain,
    pub discovery: Discovery,
    pub failure_modes: FailureModes,
    /// The failure mode of each discovered failure.
    pub labels: Vec<usize>,
    /// pi_mj for every failure mode m and target j (row-major).
    pub recoveries: Vec<RecoveryPolicy>,
    pub graph: SkillGraph,
    pub allocation: AllocationState,
    /// VoF before the first query.
    pub initial_vof: f64,
    pub log: Vec<RoundLog>,
}

impl TrainingState {
    pub fn recovery(&self, r: RecoveryId) -> &RecoveryPolicy {
        &self.recoveries[self.index(r)]
    }

    /// What training ended with, as `reskill train --json` prints it.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "queries": self.log.len(),
            "failure_modes": self.failure_modes.len(),
            "failures": self.discovery.failures.len(),
            "precondition_accuracy": self.chain.holdout_accuracy,
            "initial_vof": self.initial_vof,
            "vof": self.log.last().map_or(self.initial_vof, |l| l.vof),
        })
    }

    /// Where recovery `r` is in `recoveries` (row-major).
    pub(super) fn index(&self, r: RecoveryId) -> usize {
        r.0 * self.targets() + r.1
    }

    /// The discovered failures of mode `m`.
    pub fn members(&self, m: usize) -> Vec<usize> {
        (0..self.labels.len())
            .filter(|&i| self.labels[i] == m)
            .collect()
    }

    /// Targets of a recovery: every precondition and the goal.
    pub fn targets(&self) -> usize {
        self.chain.preconditions.len()
    }

    /// The graph the allocator plans over: the hand-engineered edges in it only when the
    /// configuration says so.
    pub fn allocation_graph(&self) -> SkillGraph {
        if self.config.graph.heuristic_edges {
            self.graph.clone()
        } else {
            self.graph.without_heuristics()
        }
    }
}
