//! The training loop: chain preconditions, discover failures, cluster them into failure modes,
//! then spend the budget of REPS queries one at a time on the recovery the allocator picks. After
//! every query the whole training state is checkpointed, so a run killed at any point and
//! resumed ends with the same model as an uninterrupted one.

use crate::farm::{Farm, FarmError, Job, Stage};
use crate::method::allocate::{AllocationState, RecoveryId};
use crate::method::cluster::FailureModes;
use crate::method::discovery::Discovery;
use crate::method::gaussian::{DensityError, Gaussian};
use crate::method::graph::{GraphError, HeuristicEdge, SkillGraph};
use crate::method::heuristics::Heuristic;
use crate::method::precondition::{self, Chain, ChainingConfig, Sample};
use crate::method::recovery::{self, RecoveryPolicy};
use crate::method::reps::{self, RepsError};
use crate::robot::episode::episode_rng;
use crate::robot::task::Task;
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use std::borrow::Cow;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub mod checkpoint;
pub mod config;
pub mod episodes;
pub mod state;

use checkpoint::{Model, ModelError};
pub use config::{
    AllocationConfig, AllocatorName, EvaluationConfig, GraphConfig, Overrides, TrainConfig,
};
pub use state::{RoundLog, TrainingState};

/// Stream offset that keeps training's random streams apart from discovery's and chaining's.
const QUERY_STREAM: u64 = 0x7261_696e_0000_0000;
/// Stream offset of the hand-engineered recoveries' validation.
const HEURISTIC_STREAM: u64 = 0x6865_7572_0000_0000;

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("density: {0}")]
    Density(#[from] DensityError),
    #[error(transparent)]
    Chain(#[from] precondition::ChainError),
    #[error("REPS: {0}")]
    Reps(#[from] RepsError),
    #[error("skill graph: {0}")]
    Graph(#[from] GraphError),
    #[error("allocation: {0}")]
    Allocate(#[from] crate::method::allocate::AllocateError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Farm(#[from] FarmError),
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

/// Chains preconditions, discovers and clusters failures and sets up the graph.
pub fn prepare(
    farm: &dyn Farm,
    task: &Task,
    cfg: &TrainConfig,
) -> Result<TrainingState, TrainError> {
    let mut rng = episode_rng(cfg.seed, u64::MAX);
    let samples = chaining_samples(farm, task, &cfg.chaining, cfg.seed ^ 0x6368_6169_6e00_0000)?;
    let chain = precondition::chain(task, &samples, &cfg.chaining, &mut rng)?;
    let discovery = discover(farm, task, &chain, cfg)?;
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
        heuristics: vec![],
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
    let mut state = TrainingState {
        config: cfg.clone(),
        chain,
        discovery,
        failure_modes,
        labels,
        recoveries,
        graph,
        allocation,
        initial_vof: 0.0,
        log: vec![],
    };
    state.graph.heuristics = validate_heuristics(farm, task, &state)?;
    state.graph.validate()?;
    state.initial_vof = state.allocation_graph().value_of_failures()?;
    Ok(state)
}

/// Every skill's samples for chaining, run on `farm` in one batch: skill i's from episode
/// streams of their own.
pub fn chaining_samples(
    farm: &dyn Farm,
    task: &Task,
    cfg: &ChainingConfig,
    seed: u64,
) -> Result<Vec<Vec<Sample>>, FarmError> {
    let k = task.skills.nominal.len();
    let n = cfg.samples_per_skill as u64;
    let jobs: Vec<Job> = (0..k)
        .flat_map(|skill| {
            (0..n).map(move |e| Job::ChainSample {
                skill,
                index: (skill as u64) << 32 | e,
            })
        })
        .collect();
    let stage = Stage::Chaining {
        config: Cow::Borrowed(cfg),
        seed,
    };
    let mut done = farm.bind(task, stage)?.run(&jobs)?.into_iter();
    let mut samples = Vec::with_capacity(k);
    for _ in 0..k {
        let mut of_skill = Vec::new();
        for o in done.by_ref().take(n as usize) {
            of_skill.extend(o.sample()?);
        }
        samples.push(of_skill);
    }
    Ok(samples)
}

/// The configured discovery episodes, run on `farm`.
fn discover(
    farm: &dyn Farm,
    task: &Task,
    chain: &Chain,
    config: &TrainConfig,
) -> Result<Discovery, FarmError> {
    let stage = Stage::Discovery {
        chain: Cow::Borrowed(chain),
        config: Cow::Borrowed(config),
    };
    let jobs: Vec<Job> = (0..config.discovery.episodes as u64)
        .map(|episode| Job::Discover { episode })
        .collect();
    let outcomes = farm
        .bind(task, stage)?
        .run(&jobs)?
        .into_iter()
        .map(|o| o.discovered())
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Discovery::tally(task.skills.nominal.len(), outcomes))
}

/// The hand-engineered recoveries as edges out of each failure mode, each validated as a learned
/// recovery is, on `validation_rollouts` of the mode's failures drawn at random: a success
/// recovers from that failure (`episodes::recovered`: the precondition it aims for reached and
/// the nominal skill from there succeeded; the door open, for the goal). An edge
/// aims where it does from most of its mode's failures (retry and recover-to-prev aim by the
/// skill that failed).
fn validate_heuristics(
    farm: &dyn Farm,
    task: &Task,
    state: &TrainingState,
) -> Result<Vec<Vec<HeuristicEdge>>, TrainError> {
    let c = &state.config;
    let failures = &state.discovery.failures;
    let n = c.recovery.validation_rollouts;
    // Every mode's and heuristic's validation episodes in one batch, each on its own stream.
    let mut jobs = Vec::new();
    for m in 0..state.failure_modes.len() {
        let members = state.members(m);
        if members.is_empty() {
            continue;
        }
        for h in Heuristic::ALL {
            let stream = m as u64 * Heuristic::ALL.len() as u64 + h.stream();
            let mut rng = episode_rng(c.seed ^ HEURISTIC_STREAM, stream);
            jobs.extend((0..n).map(|_| Job::Heuristic {
                heuristic: h,
                failure: members[rng.random_range(0..members.len())],
                seed: rng.random(),
            }));
        }
    }
    let mut wins = farm
        .bind(task, Stage::Model(Cow::Borrowed(state)))?
        .run(&jobs)?
        .into_iter();
    let mut edges = Vec::with_capacity(state.failure_modes.len());
    for m in 0..state.failure_modes.len() {
        let members = state.members(m);
        let mut out = Vec::new();
        if members.is_empty() {
            edges.push(out);
            continue;
        }
        for h in Heuristic::ALL {
            let mut won = 0;
            for w in wins.by_ref().take(n) {
                won += usize::from(w.reached()?);
            }
            let mut aims = vec![0usize; state.targets()];
            for &i in &members {
                aims[h.target(failures[i].after_skill)] += 1;
            }
            // The most common aim; the lowest target on ties.
            let target = (0..aims.len()).rev().max_by_key(|&j| aims[j]).unwrap_or(0);
            out.push(HeuristicEdge {
                heuristic: h,
                target,
                q: won as f64 / n.max(1) as f64,
            });
        }
        edges.push(out);
    }
    Ok(edges)
}

/// A random failure of mode `m`.
fn sample_failure<R: Rng + ?Sized>(state: &TrainingState, m: usize, rng: &mut R) -> Option<usize> {
    let members = state.members(m);
    (!members.is_empty()).then(|| members[rng.random_range(0..members.len())])
}

/// Validated success of pi_mj from `n` failures of mode m drawn at random (with replacement).
fn validate_recovery<R: Rng + ?Sized>(
    farm: &dyn Farm,
    task: &Task,
    state: &TrainingState,
    r: RecoveryId,
    rng: &mut R,
) -> Result<f64, TrainError> {
    let n = state.config.recovery.validation_rollouts;
    let members = state.members(r.0);
    if members.is_empty() || state.recovery(r).data.is_empty() {
        return Ok(0.0);
    }
    let jobs: Vec<Job> = (0..n)
        .map(|_| Job::Validate {
            recovery: r,
            failure: members[rng.random_range(0..members.len())],
        })
        .collect();
    let mut wins = 0;
    for w in farm
        .bind(task, Stage::Model(Cow::Borrowed(state)))?
        .run(&jobs)?
    {
        wins += usize::from(w.reached()?);
    }
    Ok(wins as f64 / n as f64)
}

/// One allocation round: choose a recovery, run a REPS query on it, validate, update the graph.
/// Returns None when every recovery is retired.
pub fn run_query(
    farm: &dyn Farm,
    task: &Task,
    state: &mut TrainingState,
) -> Result<Option<RoundLog>, TrainError> {
    let cfg = state.config.clone();
    let query = state.allocation.queries();
    let Some(choice) = cfg.allocation.allocator().choose(
        &state.allocation_graph(),
        &state.allocation,
        cfg.allocation.retire_at,
    )?
    else {
        return Ok(None);
    };
    let r = choice.recovery;
    let mut rng = episode_rng(cfg.seed ^ QUERY_STREAM, query as u64);
    let vof_before = state.allocation_graph().value_of_failures()?;
    let q_before = state.recovery(r).q;
    let mut best_return = None;
    let mut reps_success = None;
    let mut rollouts = 0;
    if let Some(failure) = sample_failure(state, r.0, &mut rng) {
        // A replay reaches the recorded state exactly (the farm checks), so the policy can be
        // asked at the record.
        let s = state.discovery.failures[failure].state;
        let policy = state.recovery(r);
        let mean = policy
            .predict(&s, &state.failure_modes.standardizer, &cfg.recovery)
            .unwrap_or_else(|| recovery::initial_theta(&s, r.1));
        let std = recovery::initial_std();
        let cov = DMatrix::from_diagonal(&DVector::from_iterator(
            std.len(),
            std.iter().map(|x| x * x),
        ));
        let initial = Gaussian::new(recovery::to_vector(&mean), cov)?;
        let stage = Stage::Query {
            state: Cow::Borrowed(state),
            failure,
        };
        let query = farm.bind(task, stage)?;
        let outcome = reps::optimize(&initial, &cfg.reps, &mut rng, |thetas| {
            let jobs: Vec<Job> = thetas
                .iter()
                .map(|theta| Job::Rollout {
                    target: r.1,
                    theta: recovery::from_vector(theta),
                })
                .collect();
            query
                .run(&jobs)?
                .into_iter()
                .map(|o| o.rollout().map_err(TrainError::from))
                .collect()
        })?;
        drop(query);
        best_return = Some(outcome.best_return);
        rollouts = outcome.rollouts_run;
        reps_success = outcome.history.last().map(|h| h.success_rate);
        if outcome.best_success {
            let idx = state.index(r);
            state.recoveries[idx].learn(s, recovery::from_vector(&outcome.best), &cfg.recovery);
        }
    }
    let q_new = validate_recovery(farm, task, state, r, &mut rng)?;
    let q = q_new.max(q_before);
    let idx = state.index(r);
    state.recoveries[idx].q = q;
    state.graph.recovery_success[r.0][r.1] = Some(q);
    let vof = state.allocation_graph().value_of_failures()?;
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
    farm: &dyn Farm,
    task: &Task,
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    on_round: &mut dyn FnMut(&RoundLog, f64) -> ControlFlow<()>,
) -> Result<TrainingState, TrainError> {
    let ckpt = checkpoint_path(out);
    // Refused before any work is done: a model or checkpoint that could not be written.
    checkpoint::writable(out)?;
    checkpoint::writable(&ckpt)?;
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
        let state = prepare(farm, task, cfg)?;
        checkpoint::save_state(&state, false, &ckpt)?;
        state
    };
    while state.allocation.queries() < cfg.allocation.budget {
        let t0 = Instant::now();
        let Some(log) = run_query(farm, task, &mut state)? else {
            break;
        };
        checkpoint::save_state(&state, false, &ckpt)?;
        if on_round(&log, t0.elapsed().as_secs_f64()).is_break() {
            return Err(TrainError::Stopped {
                queries: state.allocation.queries(),
                checkpoint: ckpt,
            });
        }
    }
    checkpoint::save_state(&state, true, out)?;
    // The model is safely in place; the checkpoint has served its purpose.
    let _ = std::fs::remove_file(&ckpt);
    Ok(state)
}
