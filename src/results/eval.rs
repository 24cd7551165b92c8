//! Evaluation: the paper's protocol (at most `max_skills` skills per episode, the simulated
//! estimator halving sigma after every action) for the learned recoveries and the baselines,
//! each strategy's choices made by its `policy`.
//! Every strategy meets the same door placements and noise draws (episode `i` of seed `s` uses
//! the same random stream whatever the strategy, and all that check preconditions act alike up
//! to the first failure), so their differences are paired by episode.

use crate::method::graph::GraphError;
use crate::method::train::state::TrainingState;
use crate::results::policy::{Choice, Policy, Strategy};
use crate::results::stats::{PairedDifference, mean_sd};
use crate::results::watch::{Watch, Watched};
use crate::robot::episode::{FailureKind, episode_rng, stage_failure};
use crate::robot::perception::SimulatedEstimator;
use crate::robot::sim::SimError;
use crate::robot::task::Task;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Keeps evaluation's streams apart from training's.
const EVAL_STREAM: u64 = 0x6576_616c_0000_0000;

/// An episode's first failure (the first belief in which no precondition holds): its mode by
/// the model's classifier on the believed state, its kind judged from the true state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FirstFailure {
    pub mode: usize,
    pub kind: FailureKind,
}

/// One evaluation episode's outcome.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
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
    #[error("{0}")]
    Policy(String),
}

/// The seed of the simulator episode (`episode_rng`) that evaluation episode `index` of seed
/// `seed` draws its door placement from: a sim node reset to this seed and `index` meets the
/// same door.
pub fn episode_seed(seed: u64) -> u64 {
    seed ^ EVAL_STREAM
}

/// Runs one episode of `strategy`.
#[allow(clippy::too_many_arguments)]
pub fn run_episode(
    task: &Task,
    model: &TrainingState,
    strategy: Strategy,
    sigma: f64,
    max_skills: usize,
    seed: u64,
    index: u64,
) -> Result<Outcome, EvalError> {
    let e = Episode {
        strategy,
        sigma,
        max_skills,
        seed,
        index,
    };
    run_watched_episode(task, model, &e, &mut ())
}

/// One evaluation episode: the strategy, the perception's sigma, the skill limit, the seed and
/// the episode's index.
#[derive(Clone, Copy, Debug)]
pub struct Episode {
    pub strategy: Strategy,
    pub sigma: f64,
    pub max_skills: usize,
    pub seed: u64,
    pub index: u64,
}

/// [`run_episode`], shown to `watch` as it runs.
pub fn run_watched_episode(
    task: &Task,
    model: &TrainingState,
    e: &Episode,
    watch: &mut dyn Watch,
) -> Result<Outcome, EvalError> {
    let Episode {
        strategy,
        sigma,
        max_skills,
        seed,
        index,
    } = *e;
    let mut rng = episode_rng(episode_seed(seed), index);
    let mut sim = task.new_sim(&mut rng)?;
    watch.started(&sim, strategy);
    let mut est = SimulatedEstimator::new(sigma);
    let chain = &model.chain;
    let k = task.skills.nominal.len();
    let mut policy = Policy::new(strategy, Some(model), k).map_err(EvalError::Policy)?;
    let mut skills = 0;
    let mut first_failure = None;
    // Open-loop perceives once and runs every skill on that estimate.
    let mut open_loop = None;
    while skills < max_skills && !task.door_open(&sim) {
        let belief = match (strategy, open_loop) {
            (Strategy::OpenLoop, Some(b)) => b,
            _ => task.perceive(&sim, &est, &mut rng),
        };
        if strategy == Strategy::OpenLoop {
            open_loop = Some(belief);
        }
        let applicable = chain.applicable_skill(&belief.state);
        if applicable.is_none() && first_failure.is_none() && strategy != Strategy::OpenLoop {
            let kind = policy
                .last_nominal()
                .and_then(|i| stage_failure(&sim, &task.skills.nominal[i].name));
            first_failure = Some(FirstFailure {
                mode: model.failure_modes.classify(&belief.state),
                kind: kind.unwrap_or(FailureKind::Other),
            });
        }
        watch.belief(&sim, &belief, skills as u32, est.sigma());
        let choice = policy.next(&belief.state, applicable, || {
            model.failure_modes.classify(&belief.state)
        })?;
        if let Choice::Stop(_) = choice {
            break;
        }
        watch.skill(&sim, &choice, true);
        let mut robot = Watched {
            sim: &mut sim,
            watch: &mut *watch,
        };
        let Ok(()) = policy.run(&choice, task, &mut robot, &belief, &mut rng);
        watch.skill(&sim, &choice, false);
        skills += 1;
        est.after_action();
    }
    watch.ended(&sim, strategy, task.door_open(&sim));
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
    /// learned+heuristics minus each other strategy.
    #[serde(default)]
    pub paired_with_heuristics: BTreeMap<String, Paired>,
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
    strategy: Strategy,
    seeds: usize,
    episodes: usize,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<Outcome>, EvalError> {
    let unwatched = |_: &Episode| -> Box<dyn Watch> { Box::new(()) };
    run_watched_strategy(
        task, model, strategy, seeds, episodes, on_episode, &unwatched,
    )
}

/// Makes the watcher of an episode.
pub type WatchFor<'a> = dyn Fn(&Episode) -> Box<dyn Watch + 'a> + Sync + 'a;

/// [`run_strategy`], each episode shown to the watcher `watch_for` makes for it.
#[allow(clippy::too_many_arguments)]
pub fn run_watched_strategy(
    task: &Task,
    model: &TrainingState,
    strategy: Strategy,
    seeds: usize,
    episodes: usize,
    on_episode: &(dyn Fn() + Sync),
    watch_for: &WatchFor<'_>,
) -> Result<Vec<Outcome>, EvalError> {
    (0..(seeds * episodes) as u64)
        .into_par_iter()
        .map(|e| {
            let episode = Episode {
                strategy,
                sigma: model.config.sigma,
                max_skills: model.config.evaluation.max_skills,
                seed: e / episodes as u64,
                index: e % episodes as u64,
            };
            let mut watch = watch_for(&episode);
            let o = run_watched_episode(task, model, &episode, watch.as_mut());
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
    let unwatched = |_: &Episode| -> Box<dyn Watch> { Box::new(()) };
    evaluate_watched(
        task, model, strategies, seeds, episodes, on_episode, &unwatched,
    )
}

/// [`evaluate`], each episode shown to the watcher `watch_for` makes for it.
pub fn evaluate_watched(
    task: &Task,
    model: &TrainingState,
    strategies: &[Strategy],
    seeds: usize,
    episodes: usize,
    on_episode: &(dyn Fn() + Sync),
    watch_for: &WatchFor<'_>,
) -> Result<Evaluation, EvalError> {
    let mut outcomes = BTreeMap::new();
    for &strategy in strategies {
        let o = run_watched_strategy(
            task, model, strategy, seeds, episodes, on_episode, watch_for,
        )?;
        outcomes.insert(strategy, o);
    }
    Ok(summarize(&task.handle.name, &outcomes, seeds, episodes))
}

/// What each strategy's outcomes (seed by seed, each seed's in episode order) add up to.
pub fn summarize(
    handle: &str,
    outcomes: &BTreeMap<Strategy, Vec<Outcome>>,
    seeds: usize,
    episodes: usize,
) -> Evaluation {
    let mut eval = Evaluation {
        strategies: BTreeMap::new(),
        paired: BTreeMap::new(),
        paired_with_heuristics: BTreeMap::new(),
        by_failure_mode: BTreeMap::new(),
        by_failure_kind: BTreeMap::new(),
        seeds,
        episodes,
        handle: handle.to_string(),
    };
    for (strategy, o) in outcomes {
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
        for (base, table) in [
            (Strategy::Learned, &mut eval.paired),
            (
                Strategy::LearnedWithHeuristics,
                &mut eval.paired_with_heuristics,
            ),
        ] {
            if let Some(b) = outcomes.get(&base)
                && *strategy != base
            {
                table.insert(name.clone(), paired(b, o));
            }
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
    eval
}
