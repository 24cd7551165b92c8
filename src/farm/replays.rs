//! Discovered failures replayed once for a whole training. Every query starts its rollouts from
//! one and validates its recovery from twenty, and a replay (the failure's discovery episode run
//! again up to the failure) is most of a validation episode's physics. A replay is exact (its
//! state is checked against the record) and a copy of a simulator runs as the original does, so a
//! kept replay gives the outcomes a fresh one gives, bit for bit.

use crate::method::discovery::{self, DiscoveryConfig, ReplayError};
use crate::method::train::state::TrainingState;
use crate::robot::sim::Sim;
use crate::robot::task::Task;
use std::collections::HashMap;
use std::sync::{LazyLock, Mutex, PoisonError};

/// The most replays kept: more than one training's discovered failures (the paper profile's 2,000
/// discovery episodes find 421, which add 14 MB to its peak memory).
const KEPT: usize = 1024;

/// The process's replays: the farm's threads and a cluster worker's chunks share them.
pub static REPLAYS: LazyLock<Replays> = LazyLock::new(Replays::default);

/// What a replay depends on besides its episode: the task, the chain and discovery's settings.
#[derive(Clone, PartialEq)]
pub struct Origin {
    task: Task,
    /// The chain as serialised: it is only compared.
    chain: Vec<u8>,
    discovery: DiscoveryConfig,
    sigma: f64,
    seed: u64,
}

impl Origin {
    pub fn of(task: &Task, state: &TrainingState) -> Self {
        let c = &state.config;
        Origin {
            task: task.clone(),
            chain: serde_json::to_vec(&state.chain).expect("a chain serialises"),
            discovery: c.discovery.clone(),
            sigma: c.sigma,
            seed: c.seed,
        }
    }
}

/// Replays kept for one origin. A replay of another origin empties the store first, so it holds
/// one training's failures at most.
#[derive(Default)]
pub struct Replays(Mutex<Kept>);

#[derive(Default)]
struct Kept {
    origin: Option<Origin>,
    /// By discovery episode.
    sims: HashMap<u64, Sim>,
}

impl Replays {
    /// Discovered failure `failure` of `state` (whose task and settings `origin` is), replayed or
    /// copied from its kept replay.
    pub fn replay(
        &self,
        origin: &Origin,
        task: &Task,
        state: &TrainingState,
        failure: usize,
    ) -> Result<Sim, ReplayError> {
        let c = &state.config;
        let f = state
            .discovery
            .failures
            .get(failure)
            .ok_or(ReplayError::Unknown {
                failure,
                failures: state.discovery.failures.len(),
            })?;
        if let Some(sim) = self.copy(origin, f.episode) {
            // The record is checked as a fresh replay checks it: a model whose failure states
            // were altered is refused either way.
            return if sim.world_state() == f.state {
                Ok(sim)
            } else {
                Err(ReplayError::Diverged { episode: f.episode })
            };
        }
        let sim = discovery::replay(task, &state.chain, &c.discovery, c.sigma, c.seed, f)?;
        self.keep(origin, f.episode, &sim);
        Ok(sim)
    }

    fn copy(&self, origin: &Origin, episode: u64) -> Option<Sim> {
        let kept = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if kept.origin.as_ref() == Some(origin) {
            kept.sims.get(&episode).cloned()
        } else {
            None
        }
    }

    fn keep(&self, origin: &Origin, episode: u64, sim: &Sim) {
        let mut kept = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if kept.origin.as_ref() != Some(origin) {
            kept.sims.clear();
            kept.origin = Some(origin.clone());
        }
        if kept.sims.len() < KEPT {
            kept.sims.insert(episode, sim.clone());
        }
    }

    /// How many replays are kept.
    pub fn kept(&self) -> usize {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .sims
            .len()
    }
}
