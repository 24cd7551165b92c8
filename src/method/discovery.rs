//! Failure discovery: run the nominal skills in simulation and keep the TRUE states at which no
//! precondition holds. Two strategies, as in the paper: pessimistic (open loop under high
//! uncertainty) and early termination (the simulated estimator, sigma halving after every
//! action, stopping as soon as no precondition holds). Every failure keeps where it came from,
//! so the exact state can be rebuilt by replaying its episode.

use crate::method::precondition::Chain;
use crate::robot::episode::episode_rng;
use crate::robot::perception::SimulatedEstimator;
use crate::robot::sim::{Sim, SimError};
use crate::robot::task::Task;
use crate::robot::world::WorldState;
use serde::{Deserialize, Serialize};

/// How failures are discovered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    Pessimistic,
    EarlyTermination,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscoveryConfig {
    pub strategy: Strategy,
    /// Episodes to run.
    pub episodes: usize,
    /// Handle-estimate noise of the pessimistic strategy (m).
    pub pessimistic_sigma: f64,
    /// Skills an early-termination episode may run.
    pub max_skills: usize,
}

/// A discovered failure: the true state and the episode that reached it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailureSample {
    pub state: WorldState,
    pub episode: u64,
    /// The nominal skill after which it was found.
    pub after_skill: usize,
}

/// What discovery found.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Discovery {
    pub failures: Vec<FailureSample>,
    /// Per nominal skill: executions and how many reached the next precondition.
    pub attempts: Vec<usize>,
    pub successes: Vec<usize>,
    pub episodes: usize,
}

/// What one discovery episode found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    attempts: Vec<usize>,
    successes: Vec<usize>,
    failure: Option<FailureSample>,
}

/// Runs discovery episode `index`; returns the simulator as it stood at the end (at the failure,
/// if there was one). Replaying the same index rebuilds the same state bit for bit.
pub fn run_episode(
    task: &Task,
    chain: &Chain,
    cfg: &DiscoveryConfig,
    sigma: f64,
    seed: u64,
    index: u64,
) -> Result<(Sim, EpisodeOutcome), SimError> {
    let mut rng = episode_rng(seed, index);
    let mut sim = task.new_sim(&mut rng)?;
    let k = task.skills.nominal.len();
    let mut out = EpisodeOutcome {
        attempts: vec![0; k],
        successes: vec![0; k],
        failure: None,
    };
    let (mut est, open_loop) = match cfg.strategy {
        Strategy::Pessimistic => (SimulatedEstimator::new(cfg.pessimistic_sigma), true),
        Strategy::EarlyTermination => (SimulatedEstimator::new(sigma), false),
    };
    let mut belief = task.perceive(&sim, &est, &mut rng);
    for step in 0..if open_loop { k } else { cfg.max_skills } {
        // Open loop runs the skills in order; early termination asks the preconditions.
        let skill = if open_loop {
            step
        } else {
            match chain.applicable_skill(&belief.state) {
                Some(j) => j,
                None => break,
            }
        };
        let Ok(()) = task.run_nominal(&mut sim, skill, &belief);
        out.attempts[skill] += 1;
        let truth = sim.world_state();
        let reached = if skill + 1 == k {
            task.door_open(&sim)
        } else {
            chain.preconditions[skill + 1].holds(&truth)
        };
        if reached {
            out.successes[skill] += 1;
        }
        if task.door_open(&sim) {
            break;
        }
        if chain.is_failure(&truth) {
            out.failure = Some(FailureSample {
                state: truth,
                episode: index,
                after_skill: skill,
            });
            break;
        }
        if !open_loop {
            est.after_action();
            belief = task.perceive(&sim, &est, &mut rng);
        }
    }
    Ok((sim, out))
}

impl Discovery {
    /// What the episodes found, in episode order (`k` nominal skills).
    pub fn tally(k: usize, outcomes: Vec<EpisodeOutcome>) -> Self {
        let mut d = Discovery {
            failures: vec![],
            attempts: vec![0; k],
            successes: vec![0; k],
            episodes: outcomes.len(),
        };
        for o in outcomes {
            for i in 0..k {
                d.attempts[i] += o.attempts[i];
                d.successes[i] += o.successes[i];
            }
            d.failures.extend(o.failure);
        }
        d
    }
}

/// Rebuilds the simulator at a discovered failure by replaying its episode; the replay must
/// reach the recorded state exactly (it does not if the scene or skills changed since).
pub fn replay(
    task: &Task,
    chain: &Chain,
    cfg: &DiscoveryConfig,
    sigma: f64,
    seed: u64,
    failure: &FailureSample,
) -> Result<Sim, ReplayError> {
    let (sim, _) = run_episode(task, chain, cfg, sigma, seed, failure.episode)?;
    if sim.world_state() != failure.state {
        return Err(ReplayError::Diverged {
            episode: failure.episode,
        });
    }
    Ok(sim)
}

/// A failure that could not be rebuilt.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("failure {failure} was asked for; discovery found {failures}")]
    Unknown { failure: usize, failures: usize },
    #[error(
        "replaying discovery episode {episode} did not reach its recorded failure: the scene or \
         the skills differ from those the model was trained with"
    )]
    Diverged { episode: u64 },
}
