//! Evaluation: the paper's protocol (at most `max_skills` skills per episode, the simulated
//! estimator halving sigma after every action) for the learned recoveries and the baselines.
//! All strategies but open-loop run the nominal skill of the highest precondition that holds in
//! the believed state; they differ in what they do when none holds: stop, retry the failed
//! skill, run one of the paper's hand-engineered recoveries (to a state of the failed skill's
//! precondition, to the start), run a learned recovery aimed at one of those fixed targets (the
//! ablations), or the learned recovery the skill graph's value iteration picks (learned). The
//! learned strategy re-plans: a recovery it has seen fail in an episode leaves that episode's
//! graph, so the next failure of the same mode gets the next best recovery instead.
//! Every strategy meets the same door placements and noise draws (episode `i` of seed `s` uses
//! the same random stream whatever the strategy, and all that check preconditions act alike up
//! to the first failure), so their differences are paired by episode.

use crate::episode::{FailureKind, episode_rng, stage_failure};
use crate::estimator::SimulatedEstimator;
use crate::graph::{GraphError, SkillGraph, Values};
use crate::sim::SimError;
use crate::stats::{PairedDifference, mean_sd};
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
    /// On a failure, move straight to a state drawn from the failed skill's precondition.
    RecoverToPrev,
    /// On a failure, open the gripper and move straight back to the start pose.
    RecoverToStart,
    /// On a failure, run the learned recovery to the precondition of the skill that failed.
    LearnedToPrev,
    /// On a failure, run the learned recovery to the first skill's precondition.
    LearnedToStart,
    /// Stop at the first failure.
    NoRecovery,
    /// The three nominal skills on one estimate, no preconditions checked.
    OpenLoop,
}

impl Strategy {
    pub const ALL: [Strategy; 8] = [
        Strategy::Learned,
        Strategy::Retry,
        Strategy::RecoverToPrev,
        Strategy::RecoverToStart,
        Strategy::LearnedToPrev,
        Strategy::LearnedToStart,
        Strategy::NoRecovery,
        Strategy::OpenLoop,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Strategy::Learned => "learned",
            Strategy::Retry => "retry",
            Strategy::RecoverToPrev => "recover-to-prev",
            Strategy::RecoverToStart => "recover-to-start",
            Strategy::LearnedToPrev => "learned-to-prev",
            Strategy::LearnedToStart => "learned-to-start",
            Strategy::NoRecovery => "no-recovery",
            Strategy::OpenLoop => "open-loop",
        }
    }
}

/// An episode's first failure (the first belief in which no precondition holds): its mode by
/// the model's classifier on the believed state, its kind judged from the true state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FirstFailure {
    pub mode: usize,
    pub kind: FailureKind,
}

/// One evaluation episode's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    pub success: bool,
    pub cost_m: f64,
    pub skills: usize,
    /// None if no failure was seen (always for open-loop, which checks nothing).
    pub first_failure: Option<FirstFailure>,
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
    let mut last = None;
    let mut first_failure = None;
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
        // The skill that failed (the first, if a failure is seen before any ran).
        let failed = last.unwrap_or(0);
        if applicable.is_none() && first_failure.is_none() {
            let kind = last.and_then(|i| stage_failure(&sim, &task.skills.nominal[i].name));
            first_failure = Some(FirstFailure {
                mode: model.failure_modes.classify(&belief.state),
                kind: kind.unwrap_or(FailureKind::Other),
            });
        }
        match applicable {
            Some(j) => {
                task.run_nominal(&mut sim, j, &belief);
                last = Some(j);
            }
            None => match strategy {
                Strategy::NoRecovery | Strategy::OpenLoop => break,
                Strategy::Retry => task.run_nominal(&mut sim, failed, &belief),
                Strategy::RecoverToPrev => {
                    let rho = &chain.preconditions[failed];
                    task.recover_to_precondition(&mut sim, rho, &belief, &mut rng);
                }
                Strategy::RecoverToStart => task.recover_to_start(&mut sim),
                Strategy::LearnedToPrev | Strategy::LearnedToStart | Strategy::Learned => {
                    let m = model.failure_modes.classify(&belief.state);
                    let target = match strategy {
                        Strategy::LearnedToPrev => Some(failed),
                        Strategy::LearnedToStart => Some(0),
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
        first_failure,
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

/// Learned minus another strategy, paired by episode over every seed and episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Paired {
    /// Success (1 or 0 per episode), so the mean is a difference of rates.
    pub success: PairedDifference,
    /// Cost (m).
    pub cost_m: PairedDifference,
    /// Whether the success difference's interval lies wholly above zero.
    pub beats: bool,
}

/// Episodes whose first failure fell in one cell (a failure mode or kind), and how many of them
/// still ended with the door open.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Recovered {
    pub episodes: usize,
    pub door_open: usize,
}

/// The evaluation (what `reskill evaluate --json` prints and `reskill report` reads).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub strategies: BTreeMap<String, StrategyResult>,
    /// Learned minus each other strategy.
    #[serde(default)]
    pub paired: BTreeMap<String, Paired>,
    /// Per strategy, per failure mode of the first failure.
    #[serde(default)]
    pub by_failure_mode: BTreeMap<String, BTreeMap<usize, Recovered>>,
    /// Per strategy, per kind of the first failure.
    #[serde(default)]
    pub by_failure_kind: BTreeMap<String, BTreeMap<String, Recovered>>,
    pub seeds: usize,
    pub episodes: usize,
    pub handle: String,
}

/// Runs `strategy` on `seeds` x `episodes` episodes: the outcomes seed by seed, each seed's in
/// episode order.
pub fn run_strategy(
    task: &Task,
    model: &TrainingState,
    values: &Values,
    strategy: Strategy,
    seeds: usize,
    episodes: usize,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<Outcome>, EvalError> {
    let sigma = model.config.sigma;
    let max_skills = model.config.evaluation.max_skills;
    (0..(seeds * episodes) as u64)
        .into_par_iter()
        .map(|e| {
            let (seed, i) = (e / episodes as u64, e % episodes as u64);
            let o = run_episode(task, model, values, strategy, sigma, max_skills, seed, i);
            on_episode();
            o
        })
        .collect()
}

/// `a` minus `b`, episode by episode.
pub fn paired(a: &[Outcome], b: &[Outcome]) -> Paired {
    let success = |o: &[Outcome]| -> Vec<f64> { o.iter().map(|x| f64::from(x.success)).collect() };
    let cost = |o: &[Outcome]| -> Vec<f64> { o.iter().map(|x| x.cost_m).collect() };
    let success = PairedDifference::of(&success(a), &success(b));
    Paired {
        beats: success.above_zero(),
        cost_m: PairedDifference::of(&cost(a), &cost(b)),
        success,
    }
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
    let mut outcomes = BTreeMap::new();
    for &strategy in strategies {
        let o = run_strategy(task, model, &values, strategy, seeds, episodes, on_episode)?;
        outcomes.insert(strategy, o);
    }
    let mut eval = Evaluation {
        strategies: BTreeMap::new(),
        paired: BTreeMap::new(),
        by_failure_mode: BTreeMap::new(),
        by_failure_kind: BTreeMap::new(),
        seeds,
        episodes,
        handle: task.handle.name.clone(),
    };
    for (strategy, o) in &outcomes {
        let name = strategy.name().to_string();
        let per_seed = |f: &dyn Fn(&Outcome) -> f64| -> Vec<f64> {
            o.chunks(episodes.max(1))
                .map(|c| c.iter().map(f).sum::<f64>() / c.len() as f64)
                .collect()
        };
        let (success_rate, success_sd) = mean_sd(&per_seed(&|x| f64::from(x.success)));
        let (cost_m, cost_sd) = mean_sd(&per_seed(&|x| x.cost_m));
        eval.strategies.insert(
            name.clone(),
            StrategyResult {
                success_rate,
                success_sd,
                cost_m,
                cost_sd,
            },
        );
        if let Some(learned) = outcomes.get(&Strategy::Learned)
            && *strategy != Strategy::Learned
        {
            eval.paired.insert(name.clone(), paired(learned, o));
        }
        if *strategy == Strategy::OpenLoop {
            continue;
        }
        let modes = eval.by_failure_mode.entry(name.clone()).or_default();
        let kinds = eval.by_failure_kind.entry(name).or_default();
        for x in o {
            let Some(f) = x.first_failure else {
                continue;
            };
            for cell in [
                modes.entry(f.mode).or_default(),
                kinds.entry(f.kind.name().to_string()).or_default(),
            ] {
                cell.episodes += 1;
                cell.door_open += usize::from(x.success);
            }
        }
    }
    Ok(eval)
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
