//! The training loop: chain preconditions, discover failures, cluster them into failure modes,
//! then spend the budget of REPS queries one at a time on the recovery the allocator picks. After
//! every query the whole training state is checkpointed, so a run killed at any point and
//! resumed ends with the same model as an uninterrupted one.

use crate::allocate::{AllocationState, Allocator, RecoveryId};
use crate::cluster::{ClusteringConfig, FailureModes};
use crate::config::{Check, ConfigError, read_yaml};
use crate::discovery::{self, Discovery, DiscoveryConfig};
use crate::episode::episode_rng;
use crate::gaussian::{DensityError, Gaussian};
use crate::graph::{GraphError, SkillGraph};
use crate::model::{self, Model, ModelError};
use crate::precondition::{self, Chain, ChainingConfig};
use crate::recovery::{self, RecoveryDatum, RecoveryPolicy};
use crate::reps::{self, RepsError, RepsOptions, Rollout};
use crate::sim::{Sim, SimError};
use crate::skills::RECOVERY_DIM;
use crate::task::Task;
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Stream offset that keeps training's random streams apart from discovery's and chaining's.
const QUERY_STREAM: u64 = 0x7261_696e_0000_0000;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecoveryConfig {
    /// k of the kNN regression (paper and authors: 3).
    pub neighbours: usize,
    /// Validation rollouts that estimate q after each query.
    pub validation_rollouts: usize,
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

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error(transparent)]
    Replay(#[from] discovery::ReplayError),
    #[error("density: {0}")]
    Density(#[from] DensityError),
    #[error(transparent)]
    Chain(#[from] precondition::ChainError),
    #[error("REPS: {0}")]
    Reps(#[from] RepsError),
    #[error("skill graph: {0}")]
    Graph(#[from] GraphError),
    #[error("allocation: {0}")]
    Allocate(#[from] crate::allocate::AllocateError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(
        "discovery found {0} failures; clustering needs at least 2 (run more discovery episodes)"
    )]
    TooFewFailures(usize),
    #[error(
        "stopped after {queries} queries; {} keeps them (resume to continue)",
        checkpoint.display()
    )]
    Stopped { queries: usize, checkpoint: PathBuf },
    #[error("{0}")]
    Resume(String),
}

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

    /// Where recovery `r` is in `recoveries` (row-major).
    fn index(&self, r: RecoveryId) -> usize {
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
}

/// Chains preconditions, discovers and clusters failures and sets up the graph.
pub fn prepare(task: &Task, cfg: &TrainConfig) -> Result<TrainingState, TrainError> {
    let mut rng = episode_rng(cfg.seed, u64::MAX);
    let chain = precondition::chain(
        task,
        &cfg.chaining,
        cfg.seed ^ 0x6368_6169_6e00_0000,
        &mut rng,
    )?;
    let discovery = discovery::discover(task, &chain, &cfg.discovery, cfg.sigma, cfg.seed)?;
    if discovery.failures.len() < 2 {
        return Err(TrainError::TooFewFailures(discovery.failures.len()));
    }
    let states: Vec<_> = discovery.failures.iter().map(|f| f.state).collect();
    let failure_modes = FailureModes::fit(&states, &cfg.clustering, &mut rng)?;
    let labels: Vec<usize> = states.iter().map(|s| failure_modes.classify(s)).collect();
    let k = task.skills.nominal.len();
    let m = failure_modes.len();
    let targets = chain.preconditions.len();
    let mut failure_given_nominal = vec![vec![0.0; m]; k];
    let mut sizes = vec![0.0; m];
    for (f, &l) in discovery.failures.iter().zip(&labels) {
        failure_given_nominal[f.after_skill][l] += 1.0;
        sizes[l] += 1.0;
    }
    for row in &mut failure_given_nominal {
        let total: f64 = row.iter().sum();
        if total > 0.0 {
            row.iter_mut().for_each(|p| *p /= total);
        }
    }
    let nominal_success = (0..k)
        .map(|i| {
            if discovery.attempts[i] == 0 {
                0.0
            } else {
                discovery.successes[i] as f64 / discovery.attempts[i] as f64
            }
        })
        .collect();
    let graph = SkillGraph {
        nominal_success,
        failure_given_nominal,
        recovery_success: vec![vec![Some(0.0); targets]; m],
        failure_sizes: sizes,
        step_cost: cfg.graph.step_cost,
        fail_cost: cfg.graph.fail_cost,
    };
    graph.validate()?;
    let ids: Vec<RecoveryId> = (0..m)
        .flat_map(|i| (0..targets).map(move |j| (i, j)))
        .collect();
    let recoveries = ids
        .iter()
        .map(|&(i, j)| RecoveryPolicy::new(i, j))
        .collect();
    let allocation = AllocationState::new(&ids, &vec![0.0; ids.len()])?;
    let initial_vof = graph.value_of_failures()?;
    Ok(TrainingState {
        config: cfg.clone(),
        chain,
        discovery,
        failure_modes,
        labels,
        recoveries,
        graph,
        allocation,
        initial_vof,
        log: vec![],
    })
}

/// The end state of recovery `theta` from `start`, its REPS return and whether it reached the
/// target: R = 0.1 log f_{D+_j}(s') + 10 rho_j(s').
fn rollout(
    task: &Task,
    state: &TrainingState,
    start: &Sim,
    target: usize,
    theta: &[f64; RECOVERY_DIM],
) -> Rollout {
    let mut sim = start.clone();
    let Ok(()) = task.run_recovery(&mut sim, theta);
    let end = sim.world_state();
    let rho = &state.chain.preconditions[target];
    let goal = target + 1 == state.targets();
    let p = rho.probability(&end);
    let ret = 0.1 * rho.log_density(&end).max(-1000.0) + 10.0 * p;
    if !ret.is_finite() {
        // A state the densities cannot score (a simulation blow-up) is a failed rollout.
        return Rollout {
            ret: -100.0,
            success: false,
        };
    }
    let success = if goal {
        task.door_open(&sim)
    } else {
        p >= precondition::HOLDS_AT
    };
    Rollout { ret, success }
}

/// A random failure of mode `m`, replayed.
fn sample_failure<R: Rng + ?Sized>(
    task: &Task,
    state: &TrainingState,
    m: usize,
    rng: &mut R,
) -> Result<Option<Sim>, TrainError> {
    let members = state.members(m);
    if members.is_empty() {
        return Ok(None);
    }
    let f = &state.discovery.failures[members[rng.random_range(0..members.len())]];
    let c = &state.config;
    Ok(Some(discovery::replay(
        task,
        &state.chain,
        &c.discovery,
        c.sigma,
        c.seed,
        f,
    )?))
}

/// Validated success of pi_mj from `n` failures of mode m drawn at random (with replacement).
fn validate_recovery<R: Rng + ?Sized>(
    task: &Task,
    state: &TrainingState,
    r: RecoveryId,
    rng: &mut R,
) -> Result<f64, TrainError> {
    let policy = state.recovery(r);
    let n = state.config.recovery.validation_rollouts;
    let members = state.members(r.0);
    if members.is_empty() || policy.data.is_empty() {
        return Ok(0.0);
    }
    let picks: Vec<usize> = (0..n)
        .map(|_| members[rng.random_range(0..members.len())])
        .collect();
    let c = &state.config;
    let wins: Vec<bool> = picks
        .par_iter()
        .map(|&i| -> Result<bool, TrainError> {
            let f = &state.discovery.failures[i];
            let sim = discovery::replay(task, &state.chain, &c.discovery, c.sigma, c.seed, f)?;
            let Some(theta) = policy.predict(
                &sim.world_state(),
                &state.failure_modes.standardizer,
                c.recovery.neighbours,
            ) else {
                return Ok(false);
            };
            Ok(rollout(task, state, &sim, r.1, &theta).success)
        })
        .collect::<Result<_, _>>()?;
    Ok(wins.iter().filter(|&&w| w).count() as f64 / n as f64)
}

/// One allocation round: choose a recovery, run a REPS query on it, validate, update the graph.
/// Returns None when every recovery is retired.
pub fn run_query(task: &Task, state: &mut TrainingState) -> Result<Option<RoundLog>, TrainError> {
    let cfg = state.config.clone();
    let query = state.allocation.queries();
    let Some(choice) = cfg.allocation.allocator().choose(
        &state.graph,
        &state.allocation,
        cfg.allocation.retire_at,
    )?
    else {
        return Ok(None);
    };
    let r = choice.recovery;
    let mut rng = episode_rng(cfg.seed ^ QUERY_STREAM, query as u64);
    let vof_before = state.graph.value_of_failures()?;
    let q_before = state.recovery(r).q;
    let mut best_return = None;
    let mut reps_success = None;
    let mut rollouts = 0;
    if let Some(start) = sample_failure(task, state, r.0, &mut rng)? {
        let s = start.world_state();
        let policy = state.recovery(r);
        let mean = policy
            .predict(
                &s,
                &state.failure_modes.standardizer,
                cfg.recovery.neighbours,
            )
            .unwrap_or_else(|| recovery::initial_theta(&s, r.1));
        let std = recovery::initial_std();
        let cov = DMatrix::from_diagonal(&DVector::from_iterator(
            std.len(),
            std.iter().map(|x| x * x),
        ));
        let initial = Gaussian::new(recovery::to_vector(&mean), cov)?;
        let st: &TrainingState = state;
        let outcome = reps::optimize(&initial, &cfg.reps, &mut rng, |_, theta| {
            rollout(task, st, &start, r.1, &recovery::from_vector(theta))
        })?;
        best_return = Some(outcome.best_return);
        rollouts = outcome.rollouts_run;
        reps_success = outcome.history.last().map(|h| h.success_rate);
        if outcome.best_success {
            let idx = state.index(r);
            state.recoveries[idx].data.push(RecoveryDatum {
                state: s,
                theta: outcome.best.as_slice().to_vec(),
            });
        }
    }
    let q_new = validate_recovery(task, state, r, &mut rng)?;
    let q = q_new.max(q_before);
    let idx = state.index(r);
    state.recoveries[idx].q = q;
    state.graph.recovery_success[r.0][r.1] = Some(q);
    let vof = state.graph.value_of_failures()?;
    state.allocation.record(r, q, vof_before, vof)?;
    let log = RoundLog {
        query,
        failure_mode: r.0,
        target: r.1,
        q_before,
        q,
        q_upper: choice.q_upper,
        vof,
        best_return,
        reps_success,
        rollouts,
    };
    state.log.push(log.clone());
    Ok(Some(log))
}

/// Where the checkpoint of a model file lives.
pub fn checkpoint_path(out: &Path) -> PathBuf {
    let mut p = out.as_os_str().to_owned();
    p.push(".ckpt");
    PathBuf::from(p)
}

/// Trains to the budget, checkpointing after every query, and writes the model to `out`.
/// With `resume`, continues from `out`'s checkpoint when there is one, or returns the finished
/// model at `out` (either must have been made with the same configuration). `on_round` sees each
/// round and its wall time, and may stop the run there: the checkpoint keeps every completed
/// query, and the run ends with `TrainError::Stopped`.
pub fn train(
    task: &Task,
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    on_round: &mut dyn FnMut(&RoundLog, f64) -> ControlFlow<()>,
) -> Result<TrainingState, TrainError> {
    let ckpt = checkpoint_path(out);
    // Refused before any work is done: a model or checkpoint that could not be written.
    model::writable(out)?;
    model::writable(&ckpt)?;
    // What `--resume` continues from must have been made with this configuration.
    let resumable = |file: &Path, model: Model, what: &str| {
        if model.state.config == *cfg {
            Ok(model.state)
        } else {
            Err(TrainError::Resume(format!(
                "{}: the {what} was made with a different training configuration",
                file.display()
            )))
        }
    };
    if resume && !ckpt.exists() && out.exists() {
        // Nothing left to resume: the run finished.
        return resumable(out, Model::load_complete(out)?, "model");
    }
    let mut state = if resume && ckpt.exists() {
        resumable(&ckpt, Model::load(&ckpt)?, "checkpoint")?
    } else {
        let state = prepare(task, cfg)?;
        model::save_state(&state, false, &ckpt)?;
        state
    };
    while state.allocation.queries() < cfg.allocation.budget {
        let t0 = Instant::now();
        let Some(log) = run_query(task, &mut state)? else {
            break;
        };
        model::save_state(&state, false, &ckpt)?;
        if on_round(&log, t0.elapsed().as_secs_f64()).is_break() {
            return Err(TrainError::Stopped {
                queries: state.allocation.queries(),
                checkpoint: ckpt,
            });
        }
    }
    model::save_state(&state, true, out)?;
    // The model is safely in place; the checkpoint has served its purpose.
    let _ = std::fs::remove_file(&ckpt);
    Ok(state)
}
