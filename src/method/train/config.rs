//! The training profile (`config/train.yaml`, `config/train-paper.yaml`): every size and
//! setting of a training run, checked on load.

use crate::config::{Check, ConfigError, read_yaml};
use crate::method::allocate::Allocator;
use crate::method::cluster::ClusteringConfig;
use crate::method::discovery::DiscoveryConfig;
use crate::method::precondition::ChainingConfig;
use crate::method::recovery::RecoveryConfig;
use crate::method::reps::RepsOptions;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What may be changed of a training profile when it is run.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub allocator: Option<AllocatorName>,
    pub budget: Option<usize>,
    pub seed: Option<u64>,
    pub heuristic_edges: bool,
}

/// Which allocator spends the budget.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AllocatorName {
    Metareskill,
    RoundRobin,
    Ucb,
}

impl std::str::FromStr for AllocatorName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "metareskill" => Ok(AllocatorName::Metareskill),
            "round-robin" => Ok(AllocatorName::RoundRobin),
            "ucb" => Ok(AllocatorName::Ucb),
            _ => Err(format!(
                "unknown allocator `{s}` (expected metareskill, round-robin or ucb)"
            )),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AllocationConfig {
    pub allocator: AllocatorName,
    /// Budget B in REPS queries.
    pub budget: usize,
    /// MetaReSkill: round-robin rounds before the confidence bounds take over (paper: 2).
    pub warmup_rounds: usize,
    /// MetaReSkill: confidence of the Student-t upper limit (paper: 0.95).
    pub alpha: f64,
    /// MetaReSkill: forward differences of q in the window (paper 3, authors 5).
    pub window: usize,
    /// UCB1 exploration constant and initial pulls per recovery (authors: 0.02, 4).
    pub ucb_c: f64,
    pub ucb_initial_pulls: usize,
    /// A recovery with validated q at least this is not trained further (authors: 0.99).
    pub retire_at: f64,
}

impl AllocationConfig {
    pub fn allocator(&self) -> Allocator {
        match self.allocator {
            AllocatorName::Metareskill => Allocator::MetaReSkill {
                warmup_rounds: self.warmup_rounds,
                alpha: self.alpha,
                window: self.window,
            },
            AllocatorName::RoundRobin => Allocator::RoundRobin,
            AllocatorName::Ucb => Allocator::Ucb1 {
                c: self.ucb_c,
                initial_pulls: self.ucb_initial_pulls,
            },
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    /// Cost of executing one skill (authors: 1).
    pub step_cost: f64,
    /// Penalty of the absorbing Fail state (authors: 10).
    pub fail_cost: f64,
    /// Whether the allocator plans over the hand-engineered recoveries too (they are validated
    /// and kept in the graph either way, for learned+heuristics): REPS queries then go only
    /// where learning can raise the VoF past what they give.
    #[serde(default)]
    pub heuristic_edges: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationConfig {
    pub seeds: usize,
    pub episodes: usize,
    /// Skills an evaluation episode may run (paper: 10).
    pub max_skills: usize,
}

/// A training profile (config/train.yaml, config/train-paper.yaml).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub seed: u64,
    /// The handle trained on.
    pub handle: String,
    /// Handle-estimate noise of the task (m).
    pub sigma: f64,
    pub chaining: ChainingConfig,
    pub discovery: DiscoveryConfig,
    pub clustering: ClusteringConfig,
    pub recovery: RecoveryConfig,
    pub reps: RepsOptions,
    pub allocation: AllocationConfig,
    pub graph: GraphConfig,
    pub evaluation: EvaluationConfig,
}

impl TrainConfig {
    pub fn default_file() -> PathBuf {
        crate::config::default_dir().join("train.yaml")
    }

    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let cfg: TrainConfig = read_yaml(file)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// [`TrainConfig::load`] with what the command line (or the Python package) changes of the
    /// profile, checked again.
    pub fn load_with(file: &Path, o: &Overrides) -> Result<Self, ConfigError> {
        let mut cfg = Self::load(file)?;
        if let Some(a) = o.allocator {
            cfg.allocation.allocator = a;
        }
        if let Some(b) = o.budget {
            cfg.allocation.budget = b;
        }
        if let Some(s) = o.seed {
            cfg.seed = s;
        }
        cfg.graph.heuristic_edges |= o.heuristic_edges;
        cfg.validate(file)?;
        Ok(cfg)
    }

    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let c = Check::new(file);
        let count = |field: &str, v: usize, lo: usize, hi: usize| {
            if v < lo || v > hi {
                Err(c.fail(field, v, &format!("must be within [{lo}, {hi}]")))
            } else {
                Ok(())
            }
        };
        c.range("sigma", self.sigma, 0.0, 0.5)?;
        let ch = &self.chaining;
        count(
            "chaining.samples_per_skill",
            ch.samples_per_skill,
            8,
            100_000,
        )?;
        c.range("chaining.sample_sigma", ch.sample_sigma, 0.0, 0.5)?;
        c.range(
            "chaining.start_displacement",
            ch.start_displacement,
            0.0,
            0.3,
        )?;
        c.range("chaining.holdout", ch.holdout, 0.0, 0.9)?;
        count(
            "chaining.negative_components",
            ch.negative_components,
            1,
            32,
        )?;
        let d = &self.discovery;
        count("discovery.episodes", d.episodes, 1, 1_000_000)?;
        c.range("discovery.pessimistic_sigma", d.pessimistic_sigma, 0.0, 0.5)?;
        count("discovery.max_skills", d.max_skills, 1, 100)?;
        count(
            "clustering.max_components",
            self.clustering.max_components,
            1,
            32,
        )?;
        count("clustering.restarts", self.clustering.restarts, 1, 1000)?;
        count("recovery.neighbours", self.recovery.neighbours, 1, 100)?;
        count(
            "recovery.validation_rollouts",
            self.recovery.validation_rollouts,
            1,
            10_000,
        )?;
        let r = &self.reps;
        c.positive("reps.epsilon", r.epsilon, 100.0)?;
        count("reps.rollouts", r.rollouts, 2, 100_000)?;
        count("reps.updates", r.updates, 1, 1000)?;
        c.positive("reps.success_stop", r.success_stop, 1.0)?;
        c.positive("reps.regularization", r.regularization, 1.0)?;
        let a = &self.allocation;
        count("allocation.budget", a.budget, 1, 100_000)?;
        count("allocation.window", a.window, 1, 100)?;
        if !(a.alpha > 0.0 && a.alpha < 1.0) {
            return Err(c.fail("allocation.alpha", a.alpha, "must be within (0, 1)"));
        }
        c.range("allocation.ucb_c", a.ucb_c, 0.0, 100.0)?;
        count("allocation.warmup_rounds", a.warmup_rounds, 1, 1000)?;
        count("allocation.ucb_initial_pulls", a.ucb_initial_pulls, 1, 1000)?;
        c.range("allocation.retire_at", a.retire_at, 0.0, 1.0)?;
        c.range("graph.step_cost", self.graph.step_cost, 0.0, 1e6)?;
        c.range("graph.fail_cost", self.graph.fail_cost, 0.0, 1e6)?;
        count("evaluation.seeds", self.evaluation.seeds, 1, 1000)?;
        count(
            "evaluation.episodes",
            self.evaluation.episodes,
            1,
            1_000_000,
        )?;
        count("evaluation.max_skills", self.evaluation.max_skills, 1, 100)?;
        Ok(())
    }
}
