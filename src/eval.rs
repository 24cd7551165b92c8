//! Evaluation: the paper's protocol (at most `max_skills` skills per episode, the simulated
//! estimator halving sigma after every action) for the learned recoveries and the baselines.
//! All strategies but open-loop run the nominal skill of the highest precondition that holds in
//! the believed state; they differ in what they do when none holds: stop, retry the failed
//! skill, or run a learned recovery whose target is fixed (the failed skill's precondition, the
//! start) or chosen by the skill graph's value iteration (learned). The learned strategy
//! re-plans: a recovery it has seen fail in an episode leaves that episode's graph, so the next
//! failure of the same mode gets the next best recovery instead of the one that just failed.
//! Every strategy meets the same door placements and noise draws (episode `i` of seed `s` uses
//! the same random stream whatever the strategy), so their differences are the strategies'.

use crate::episode::episode_rng;
use crate::estimator::SimulatedEstimator;
use crate::graph::{GraphError, SkillGraph, Values};
use crate::sim::SimError;
use crate::task::Task;
use crate::train::TrainingState;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Keeps evaluation's streams apart from training's.
const EVAL_STREAM: u64 = 0x6576_616c_0000_0000;

/// A high-level strategy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Strategy {
    /// On a failure, classify its mode and run the best learned recovery.
    Learned,
    /// On a failure, run the last nominal skill again.
    Retry,
    /// On a failure, run the learned recovery back to the precondition of the skill that failed.
    RecoverToPrev,
    /// On a failure, run the learned recovery back to the first skill's precondition.
    RecoverToStart,
    /// Stop at the first failure.
    NoRecovery,
    /// The three nominal skills on one estimate, no preconditions checked.
    OpenLoop,
}

impl Strategy {
    pub const ALL: [Strategy; 6] = [
        Strategy::Learned,
        Strategy::Retry,
        Strategy::RecoverToPrev,
        Strategy::RecoverToStart,
        Strategy::NoRecovery,
        Strategy::OpenLoop,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Strategy::Learned => "learned",
            Strategy::Retry => "retry",
            Strategy::RecoverToPrev => "recover-to-prev",
            Strategy::RecoverToStart => "recover-to-start",
            Strategy::NoRecovery => "no-recovery",
            Strategy::OpenLoop => "open-loop",
        }
    }
}

/// One evaluation episode's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    pub success: bool,
    pub cost_m: f64,
    pub skills: usize,
}

/// Errors of evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    #[error("the model's skill graph: {0}")]
    Graph(#[from] GraphError),
}

/// The learned strategy's high-level policy within one episode: the model's skill graph less
/// the recoveries that have failed in this episode, solved again after each such failure.
struct EpisodePlan<'a> {
    graph: &'a SkillGraph,
    values: &'a Values,
    replanned: Option<(SkillGraph, Values)>,
}

impl<'a> EpisodePlan<'a> {
    fn new(graph: &'a SkillGraph, values: &'a Values) -> Self {
        Self {
            graph,
            values,
            replanned: None,
        }
    }

    fn best_recovery(&self, m: usize) -> Option<usize> {
        self.replanned
            .as_ref()
            .map_or(self.values, |(_, v)| v)
            .best_recovery[m]
    }

    fn recovery_failed(&mut self, m: usize, j: usize) -> Result<(), GraphError> {
        let mut graph = match self.replanned.take() {
            Some((g, _)) => g,
            None => self.graph.clone(),
        };
        graph.remove_recovery(m, j);
        let values = graph.value_iteration()?;
        self.replanned = Some((graph, values));
        Ok(())
    }
}

/// Runs one episode of `strategy`; `values` are the model's skill-graph values.
#[allow(clippy::too_many_arguments)]
pub fn run_episode(
    task: &Task,
    model: &TrainingState,
    values: &Values,
    strategy: Strategy,
    sigma: f64,
    max_skills: usize,
    seed: u64,
    index: u64,
) -> Result<Outcome, EvalError> {
    let mut rng = episode_rng(seed ^ EVAL_STREAM, index);
    let mut sim = task.new_sim(&mut rng)?;
    let mut est = SimulatedEstimator::new(sigma);
    let k = task.skills.nominal.len();
    let chain = &model.chain;
    let mut skills = 0;
    let mut last = 0;
    let mut plan = EpisodePlan::new(&model.graph, values);
    // The learned recovery just run, until the next belief shows whether it reached a precondition.
    let mut recovering: Option<(usize, usize)> = None;
    if strategy == Strategy::OpenLoop {
        let belief = task.perceive(&sim, &est, &mut rng);
        for i in 0..k {
            task.run_nominal(&mut sim, i, &belief);
        }
        skills = k;
    }
    while strategy != Strategy::OpenLoop && skills < max_skills && !task.door_open(&sim) {
        let belief = task.perceive(&sim, &est, &mut rng);
        let applicable = chain.applicable_skill(&belief.state);
        if let (Some((m, j)), None) = (recovering.take(), applicable) {
            plan.recovery_failed(m, j)?;
        }
        match applicable {
            Some(j) => {
                task.run_nominal(&mut sim, j, &belief);
                last = j;
            }
            None => match strategy {
                Strategy::NoRecovery | Strategy::OpenLoop => break,
                Strategy::Retry => task.run_nominal(&mut sim, last, &belief),
                Strategy::RecoverToPrev | Strategy::RecoverToStart | Strategy::Learned => {
                    let m = model.failure_modes.classify(&belief.state);
                    let target = match strategy {
                        Strategy::RecoverToPrev => Some(last),
                        Strategy::RecoverToStart => Some(0),
                        _ => plan.best_recovery(m),
                    };
                    let Some(j) = target else {
                        break;
                    };
                    let Some(theta) = model.recovery((m, j)).predict(
                        &belief.state,
                        &model.failure_modes.standardizer,
                        model.config.recovery.neighbours,
                    ) else {
                        break;
                    };
                    task.run_recovery(&mut sim, &theta);
                    if strategy == Strategy::Learned {
                        recovering = Some((m, j));
                    }
                }
            },
        }
        skills += 1;
        est.after_action();
    }
    Ok(Outcome {
        success: task.door_open(&sim),
        cost_m: sim.path_length(),
        skills,
    })
}

/// Mean and standard deviation over seeds of one strategy's success rate and cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StrategyResult {
    pub success_rate: f64,
    pub success_sd: f64,
    pub cost_m: f64,
    pub cost_sd: f64,
}

/// The evaluation table (what `reskill evaluate --json` prints and `reskill report` reads).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub strategies: BTreeMap<String, StrategyResult>,
    pub seeds: usize,
    pub episodes: usize,
    pub handle: String,
}

fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// Evaluates `strategies` over `seeds` x `episodes` episodes.
pub fn evaluate(
    task: &Task,
    model: &TrainingState,
    strategies: &[Strategy],
    seeds: usize,
    episodes: usize,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Evaluation, EvalError> {
    let values = model.graph.value_iteration()?;
    let sigma = model.config.sigma;
    let max_skills = model.config.evaluation.max_skills;
    let mut table = BTreeMap::new();
    for &strategy in strategies {
        let mut rates = vec![];
        let mut costs = vec![];
        for seed in 0..seeds as u64 {
            let outcomes: Vec<Outcome> = (0..episodes as u64)
                .into_par_iter()
                .map(|i| {
                    let o = run_episode(task, model, &values, strategy, sigma, max_skills, seed, i);
                    on_episode();
                    o
                })
                .collect::<Result<_, _>>()?;
            let n = outcomes.len() as f64;
            rates.push(outcomes.iter().filter(|o| o.success).count() as f64 / n);
            costs.push(outcomes.iter().map(|o| o.cost_m).sum::<f64>() / n);
        }
        let (success_rate, success_sd) = mean_sd(&rates);
        let (cost_m, cost_sd) = mean_sd(&costs);
        table.insert(
            strategy.name().to_string(),
            StrategyResult {
                success_rate,
                success_sd,
                cost_m,
                cost_sd,
            },
        );
    }
    Ok(Evaluation {
        strategies: table,
        seeds,
        episodes,
        handle: task.handle.name.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One failure mode after each of two skills; from it, recoveries to rho_0 (q 0.9), rho_1
    /// (q 0.6) and the goal (q 0.5).
    fn graph() -> SkillGraph {
        SkillGraph {
            nominal_success: vec![0.8, 0.5],
            failure_given_nominal: vec![vec![1.0], vec![1.0]],
            recovery_success: vec![vec![Some(0.9), Some(0.6), Some(0.5)]],
            failure_sizes: vec![1.0],
            step_cost: 1.0,
            fail_cost: 10.0,
        }
    }

    #[test]
    fn the_plan_drops_each_failed_recovery_for_the_rest_of_the_episode() {
        let g = graph();
        let values = g.value_iteration().unwrap();
        let mut plan = EpisodePlan::new(&g, &values);
        let first = plan.best_recovery(0).unwrap();
        plan.recovery_failed(0, first).unwrap();
        let second = plan.best_recovery(0).unwrap();
        assert_ne!(first, second);
        plan.recovery_failed(0, second).unwrap();
        let third = plan.best_recovery(0).unwrap();
        assert!(
            third != first && third != second,
            "{first} {second} {third}"
        );
        plan.recovery_failed(0, third).unwrap();
        assert_eq!(plan.best_recovery(0), None);
        // The next episode plans afresh.
        assert_eq!(EpisodePlan::new(&g, &values).best_recovery(0), Some(first));
    }
}
