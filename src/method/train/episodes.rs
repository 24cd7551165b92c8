//! Training's episodes, each one job of the farm: a hand-engineered recovery's and a learned
//! recovery's validation from a discovered failure (through the nominal skill after it), and a
//! REPS rollout from a query's start.

use super::state::TrainingState;
use crate::method::allocate::RecoveryId;
use crate::method::heuristics::Heuristic;
use crate::method::precondition;
use crate::method::reps::Rollout;
use crate::robot::episode::episode_rng;
use crate::robot::sim::Sim;
use crate::robot::skills::RECOVERY_DIM;
use crate::robot::task::Task;

/// A hand-engineered recovery's validation episode: `heuristic` from discovered failure
/// `failure`, replayed in `sim`, on the stream of `seed`; whether it recovered (`recovered`).
pub fn heuristic_episode(
    task: &Task,
    state: &TrainingState,
    heuristic: Heuristic,
    failure: usize,
    mut sim: Sim,
    seed: u64,
) -> bool {
    let after = state.discovery.failures[failure].after_skill;
    let belief = task.exact(&sim);
    let mut rng = episode_rng(seed, 0);
    let Ok(()) = heuristic.run(task, &mut sim, &state.chain, after, &belief, &mut rng);
    recovered(task, state, &mut sim, heuristic.target(after))
}

/// A learned recovery's validation episode: `r`'s policy from a discovered failure, replayed in
/// `sim`; whether it recovered (`recovered`).
pub fn validation_episode(task: &Task, state: &TrainingState, r: RecoveryId, mut sim: Sim) -> bool {
    let c = &state.config;
    let Some(theta) = state.recovery(r).predict(
        &sim.world_state(),
        &state.failure_modes.standardizer,
        &c.recovery,
    ) else {
        return false;
    };
    let Ok(()) = task.run_recovery(&mut sim, &theta);
    recovered(task, state, &mut sim, r.1)
}

/// Whether a recovery aimed at `target` that has just run in `sim` recovered: it reached its
/// target and, short of the goal, the nominal skill from there then succeeded. A precondition
/// reached where that skill still fails (a re-grasp that turns nothing again) is no recovery:
/// failures after a recovery are correlated with the one it came from, which a fresh episode's
/// success rate would not show.
pub fn recovered(task: &Task, state: &TrainingState, sim: &mut Sim, target: usize) -> bool {
    if !reached(task, state, sim, target) {
        return false;
    }
    if target + 1 == state.targets() {
        return true;
    }
    let belief = task.exact(sim);
    let Ok(()) = task.run_nominal(sim, target, &belief);
    reached(task, state, sim, target + 1)
}

/// Whether `sim` is where a recovery aimed at `target` should end: in its precondition, or for
/// the goal with the door open.
pub fn reached(task: &Task, state: &TrainingState, sim: &Sim, target: usize) -> bool {
    if target + 1 == state.targets() {
        task.door_open(sim)
    } else {
        state.chain.preconditions[target].probability(&sim.world_state()) >= precondition::HOLDS_AT
    }
}

/// The end state of recovery `theta` from `start`, its REPS return and whether it reached the
/// target: R = 0.1 log f_{D+_j}(s') + 10 rho_j(s').
pub fn rollout(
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
    let ret = 0.1 * rho.log_density(&end).max(-1000.0) + 10.0 * rho.probability(&end);
    if !ret.is_finite() {
        // A state the densities cannot score (a simulation blow-up) is a failed rollout.
        return Rollout {
            ret: -100.0,
            success: false,
        };
    }
    Rollout {
        ret,
        success: reached(task, state, &sim, target),
    }
}
