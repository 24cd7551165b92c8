//! The farm: where the simulation work of training and evaluation runs. Training and evaluation
//! hand their episodes over as batches of jobs in a stage (what every job of the batch needs:
//! the chain, the model, a REPS query's start); each job names everything its random stream
//! depends on, and the outcomes come back in job order. So they are the same on this machine's
//! threads ([`Local`]) as on a Ray cluster (python/ serves the same jobs), whatever the number of
//! workers or the order in which they finish.

use crate::config::{ConfigError, SceneConfig};
use crate::method::allocate::RecoveryId;
use crate::method::discovery::{self, EpisodeOutcome};
use crate::method::heuristics::Heuristic;
use crate::method::precondition::{self, Chain, ChainingConfig, Sample};
use crate::method::reps::Rollout;
use crate::method::train::config::TrainConfig;
use crate::method::train::episodes;
use crate::method::train::state::TrainingState;
use crate::results::eval;
use crate::results::policy::Strategy;
use crate::robot::sim::Sim;
use crate::robot::skills::{RECOVERY_DIM, SkillSet};
use crate::robot::task::Task;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod replays;
use replays::REPLAYS;
pub use replays::{Origin, Replays};

/// What every job of a batch runs in.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Stage<'a> {
    /// Precondition chaining's samples, on the streams of `seed`.
    Chaining {
        config: Cow<'a, ChainingConfig>,
        seed: u64,
    },
    /// Discovery episodes, with the chained preconditions.
    Discovery {
        chain: Cow<'a, Chain>,
        config: Cow<'a, TrainConfig>,
    },
    /// Episodes that need the model so far: validations and evaluation.
    Model(Cow<'a, TrainingState>),
    /// A REPS query's rollouts, each from discovered failure `failure`.
    Query {
        state: Cow<'a, TrainingState>,
        failure: usize,
    },
}

/// One episode to run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Job {
    /// Chaining's sample of nominal skill `skill` from episode stream `index`.
    ChainSample { skill: usize, index: u64 },
    /// Discovery episode `episode`.
    Discover { episode: u64 },
    /// A hand-engineered recovery from discovered failure `failure`, on the stream of `seed`.
    Heuristic {
        heuristic: Heuristic,
        failure: usize,
        seed: u64,
    },
    /// The learned recovery `recovery` from discovered failure `failure`.
    Validate {
        recovery: RecoveryId,
        failure: usize,
    },
    /// The recovery `theta` from the query's start, aimed at precondition `target`.
    Rollout {
        target: usize,
        theta: [f64; RECOVERY_DIM],
    },
    /// Evaluation episode `index` of seed `seed` of a strategy.
    Episode {
        strategy: Strategy,
        seed: u64,
        index: u64,
    },
}

/// What a job gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// A chaining sample, or none where the episode could not be set up.
    Sampled(Option<Sample>),
    Discovered(EpisodeOutcome),
    /// Whether a recovery reached what it aimed for.
    Reached(bool),
    Rollout(Rollout),
    Episode(eval::Outcome),
}

impl Outcome {
    fn mismatch(self, wanted: &str) -> FarmError {
        FarmError::Cluster(format!("a job that should give {wanted} gave {self:?}"))
    }

    pub fn sample(self) -> Result<Option<Sample>, FarmError> {
        match self {
            Outcome::Sampled(s) => Ok(s),
            o => Err(o.mismatch("a chaining sample")),
        }
    }

    pub fn discovered(self) -> Result<EpisodeOutcome, FarmError> {
        match self {
            Outcome::Discovered(o) => Ok(o),
            o => Err(o.mismatch("a discovery episode")),
        }
    }

    pub fn reached(self) -> Result<bool, FarmError> {
        match self {
            Outcome::Reached(r) => Ok(r),
            o => Err(o.mismatch("a recovery's outcome")),
        }
    }

    pub fn rollout(self) -> Result<Rollout, FarmError> {
        match self {
            Outcome::Rollout(r) => Ok(r),
            o => Err(o.mismatch("a rollout")),
        }
    }

    pub fn episode(self) -> Result<eval::Outcome, FarmError> {
        match self {
            Outcome::Episode(e) => Ok(e),
            o => Err(o.mismatch("an evaluation episode")),
        }
    }
}

/// Errors of a farm: a job's own, or the cluster's.
#[derive(Debug, thiserror::Error)]
pub enum FarmError {
    #[error("simulator: {0}")]
    Sim(#[from] crate::robot::sim::SimError),
    #[error(transparent)]
    Replay(#[from] discovery::ReplayError),
    #[error(transparent)]
    Eval(#[from] eval::EvalError),
    #[error("{0} does not belong in this stage")]
    Misplaced(String),
    #[error("the task's files: {0}")]
    Task(String),
    /// A job that failed on a worker, with the worker's message.
    #[error("{0}")]
    Remote(String),
    #[error("the cluster: {0}")]
    Cluster(String),
}

/// Where the jobs run.
pub trait Farm: Sync {
    /// Binds `stage` of `task`: the batches run through what this returns all run in it.
    fn bind<'a>(
        &'a self,
        task: &'a Task,
        stage: Stage<'a>,
    ) -> Result<Box<dyn Batches + 'a>, FarmError>;
}

/// Batches of jobs in one stage.
pub trait Batches: Sync {
    /// Runs `jobs`; their outcomes in job order.
    fn run(&self, jobs: &[Job]) -> Result<Vec<Outcome>, FarmError>;
}

/// This machine: rayon's threads.
pub struct Local;

impl Farm for Local {
    fn bind<'a>(
        &'a self,
        task: &'a Task,
        stage: Stage<'a>,
    ) -> Result<Box<dyn Batches + 'a>, FarmError> {
        Ok(Box::new(Prepared::new(Cow::Borrowed(task), stage)?))
    }
}

/// A stage made ready to run jobs in: a REPS query's start replayed once for all its rollouts.
pub struct Prepared<'a> {
    task: Cow<'a, Task>,
    stage: Stage<'a>,
    start: Option<Sim>,
    /// The task's and the model's settings that the process's replays are kept for, once a job
    /// needs a replay.
    origin: OnceLock<Origin>,
}

impl<'a> Prepared<'a> {
    pub fn new(task: Cow<'a, Task>, stage: Stage<'a>) -> Result<Self, FarmError> {
        let mut prepared = Prepared {
            task,
            stage,
            start: None,
            origin: OnceLock::new(),
        };
        if let Stage::Query { state, failure } = &prepared.stage {
            prepared.start = Some(prepared.replay(state, *failure)?);
        }
        Ok(prepared)
    }

    /// Discovered failure `failure` of `state` (this stage's model), replayed.
    fn replay(&self, state: &TrainingState, failure: usize) -> Result<Sim, FarmError> {
        let origin = self.origin.get_or_init(|| Origin::of(&self.task, state));
        Ok(REPLAYS.replay(origin, &self.task, state, failure)?)
    }

    /// Runs one job.
    pub fn run_job(&self, job: &Job) -> Result<Outcome, FarmError> {
        let task = &self.task;
        Ok(match (&self.stage, job, &self.start) {
            (Stage::Chaining { config, seed }, Job::ChainSample { skill, index }, _) => {
                Outcome::Sampled(precondition::sample_skill(
                    task, *skill, config, *seed, *index,
                ))
            }
            (Stage::Discovery { chain, config }, Job::Discover { episode }, _) => {
                let c = &config.discovery;
                Outcome::Discovered(
                    discovery::run_episode(task, chain, c, config.sigma, config.seed, *episode)?.1,
                )
            }
            (
                Stage::Model(state),
                Job::Heuristic {
                    heuristic,
                    failure,
                    seed,
                },
                _,
            ) => Outcome::Reached(episodes::heuristic_episode(
                task,
                state,
                *heuristic,
                *failure,
                self.replay(state, *failure)?,
                *seed,
            )),
            (Stage::Model(state), Job::Validate { recovery, failure }, _) => Outcome::Reached(
                episodes::validation_episode(task, state, *recovery, self.replay(state, *failure)?),
            ),
            (Stage::Query { state, .. }, Job::Rollout { target, theta }, Some(start)) => {
                Outcome::Rollout(episodes::rollout(task, state, start, *target, theta))
            }
            (
                Stage::Model(state),
                Job::Episode {
                    strategy,
                    seed,
                    index,
                },
                _,
            ) => Outcome::Episode(eval::run_episode(
                task,
                state,
                *strategy,
                state.config.sigma,
                state.config.evaluation.max_skills,
                *seed,
                *index,
            )?),
            _ => return Err(FarmError::Misplaced(format!("{job:?}"))),
        })
    }

    /// Runs `jobs` one after another (a worker of a cluster is one core).
    pub fn run_serial(&self, jobs: &[Job]) -> Result<Vec<Outcome>, FarmError> {
        jobs.iter().map(|j| self.run_job(j)).collect()
    }
}

impl Batches for Prepared<'_> {
    fn run(&self, jobs: &[Job]) -> Result<Vec<Outcome>, FarmError> {
        jobs.par_iter().map(|j| self.run_job(j)).collect()
    }
}

/// [`eval::evaluate`] on `farm`: every strategy's episodes in one batch.
pub fn evaluate_on(
    farm: &dyn Farm,
    task: &Task,
    model: &TrainingState,
    strategies: &[Strategy],
    seeds: usize,
    episodes: usize,
) -> Result<eval::Evaluation, FarmError> {
    let n = (seeds * episodes) as u64;
    let jobs: Vec<Job> = strategies
        .iter()
        .flat_map(|&strategy| {
            (0..n).map(move |e| Job::Episode {
                strategy,
                seed: e / episodes as u64,
                index: e % episodes as u64,
            })
        })
        .collect();
    let mut done = farm
        .bind(task, Stage::Model(Cow::Borrowed(model)))?
        .run(&jobs)?
        .into_iter();
    let mut outcomes = BTreeMap::new();
    for &strategy in strategies {
        let o = done
            .by_ref()
            .take(n as usize)
            .map(Outcome::episode)
            .collect::<Result<Vec<_>, _>>()?;
        outcomes.insert(strategy, o);
    }
    Ok(eval::summarize(
        &task.handle.name,
        &outcomes,
        seeds,
        episodes,
    ))
}

/// The task's files as text and the handle's name, so that a worker on another host builds the
/// same task without the files.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskFiles {
    pub scene_file: PathBuf,
    pub scene: String,
    pub skills_file: PathBuf,
    pub skills: String,
    pub handle: String,
}

impl TaskFiles {
    /// Reads the files and checks that they make a task.
    pub fn read(scene: &Path, skills: &Path, handle: &str) -> Result<Self, ConfigError> {
        let read = |file: &Path| {
            crate::input::read_text(file, crate::input::CONFIG).map_err(|source| {
                ConfigError::Read {
                    file: file.to_path_buf(),
                    source,
                }
            })
        };
        let files = TaskFiles {
            scene_file: scene.to_path_buf(),
            scene: read(scene)?,
            skills_file: skills.to_path_buf(),
            skills: read(skills)?,
            handle: handle.to_string(),
        };
        files.task()?;
        Ok(files)
    }

    /// The task the files describe.
    pub fn task(&self) -> Result<Task, ConfigError> {
        let scene = SceneConfig::from_str(&self.scene_file, &self.scene)?;
        let skills = SkillSet::from_str(&self.skills_file, &self.skills, &scene)?;
        let handle = scene
            .handle(&self.handle)
            .ok_or_else(|| {
                let known: Vec<&str> = scene.handles.iter().map(|h| h.name.as_str()).collect();
                ConfigError::Invalid {
                    file: self.scene_file.clone(),
                    field: "handles".into(),
                    value: self.handle.clone(),
                    reason: format!(
                        "the scene has no handle of this name (it has {})",
                        known.join(", ")
                    ),
                }
            })?
            .clone();
        Ok(Task {
            scene,
            skills,
            handle,
        })
    }
}

/// What a worker is sent once per stage: the task and the stage.
#[derive(Serialize, Deserialize)]
pub struct Context<'a> {
    pub task: Cow<'a, TaskFiles>,
    pub stage: Stage<'a>,
}

impl Context<'static> {
    /// A worker's side: the context read back and made ready to run jobs in.
    pub fn prepare(bytes: &[u8]) -> Result<Prepared<'static>, FarmError> {
        let c: Context<'static> = serde_json::from_slice(bytes)
            .map_err(|e| FarmError::Cluster(format!("a stage that does not parse: {e}")))?;
        let task = c.task.task().map_err(|e| FarmError::Task(e.to_string()))?;
        Prepared::new(Cow::Owned(task), c.stage)
    }
}
