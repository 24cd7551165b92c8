//! The strategies' high-level policy: which skill to run next from a judged belief. All but
//! open-loop run the nominal skill of the highest precondition that holds; they differ in what
//! they do when none holds: stop, retry the failed skill, run one of the paper's
//! hand-engineered recoveries (to a state of the failed skill's precondition, to the start),
//! run a learned recovery aimed at one of those fixed targets (the ablations), or the learned
//! recovery the skill graph's value iteration picks (learned), or whichever recovery it picks
//! when the hand-engineered ones are edges of the graph too (learned+heuristics). Both re-plan: a
//! recovery seen to fail in an episode leaves that episode's graph, so the next failure of the
//! same mode gets the next best recovery instead. The in-process evaluation and the skill
//! executor node run the same policy.

use crate::method::graph::{Edge, GraphError, SkillGraph, Values};
use crate::method::heuristics::{self, Heuristic};
use crate::method::train::state::TrainingState;
use crate::robot::hardware::Robot;
use crate::robot::skills::RECOVERY_DIM;
use crate::robot::task::{Belief, Task};
use crate::robot::world::WorldState;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// A high-level strategy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Strategy {
    /// On a failure, classify its mode and run the best learned recovery.
    Learned,
    /// On a failure, classify its mode and run the best recovery, learned or hand-engineered.
    LearnedWithHeuristics,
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
    pub const ALL: [Strategy; 9] = [
        Strategy::Learned,
        Strategy::LearnedWithHeuristics,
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
            Strategy::LearnedWithHeuristics => "learned+heuristics",
            Strategy::Retry => "retry",
            Strategy::RecoverToPrev => "recover-to-prev",
            Strategy::RecoverToStart => "recover-to-start",
            Strategy::LearnedToPrev => "learned-to-prev",
            Strategy::LearnedToStart => "learned-to-start",
            Strategy::NoRecovery => "no-recovery",
            Strategy::OpenLoop => "open-loop",
        }
    }

    /// Whether it runs learned recoveries (and so needs a model's recoveries and graph).
    pub fn is_learned(self) -> bool {
        matches!(
            self,
            Strategy::Learned
                | Strategy::LearnedWithHeuristics
                | Strategy::LearnedToPrev
                | Strategy::LearnedToStart
        )
    }

    /// The strategies `model` can run: all, but learned+heuristics only where the model's graph
    /// has the hand-engineered edges (a model trained before they were validated has none).
    pub fn runnable_on(model: &TrainingState) -> Vec<Strategy> {
        Strategy::ALL
            .into_iter()
            .filter(|&s| s != Strategy::LearnedWithHeuristics || !model.graph.heuristics.is_empty())
            .collect()
    }

    /// Whether it plans over the skill graph (and re-plans when a recovery fails).
    fn plans(self) -> bool {
        matches!(self, Strategy::Learned | Strategy::LearnedWithHeuristics)
    }

    /// The graph it plans over: the model's learned recoveries, and its hand-engineered edges
    /// only for learned+heuristics.
    pub fn graph(self, model: &SkillGraph) -> SkillGraph {
        if self == Strategy::LearnedWithHeuristics {
            model.clone()
        } else {
            model.without_heuristics()
        }
    }
}

impl FromStr for Strategy {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Strategy::ALL
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Strategy::ALL.map(Strategy::name).into();
                format!("unknown strategy {s:?} (one of {})", names.join(", "))
            })
    }
}

/// What a strategy runs next.
#[derive(Clone, Debug, PartialEq)]
pub enum Choice {
    /// Nominal skill `j`: its precondition holds (open-loop: its turn).
    Nominal(usize),
    /// Nominal skill `j` again, after it failed.
    Retry(usize),
    /// Straight to a state of nominal skill `j`'s precondition (recover-to-prev).
    RecoverToPrev(usize),
    /// Back to the start pose (recover-to-start).
    RecoverToStart,
    /// The learned recovery from failure mode `mode` to precondition `target`.
    Recovery {
        mode: usize,
        target: usize,
        theta: [f64; RECOVERY_DIM],
    },
    /// Nothing to run: the episode ends, for this reason.
    Stop(String),
}

impl Choice {
    /// The skill's name as the skill events and the executor's feedback give it.
    pub fn skill_name(&self, task: &Task) -> String {
        match self {
            Choice::Nominal(j) | Choice::Retry(j) => task.skills.nominal[*j].name.clone(),
            Choice::RecoverToPrev(_) => "recover-to-prev".into(),
            Choice::RecoverToStart => "recover-to-start".into(),
            Choice::Recovery { mode, target, .. } => format!("recovery ({mode}, {target})"),
            Choice::Stop(_) => String::new(),
        }
    }
}

/// A planning strategy's plan within one episode: its skill graph less the recoveries that have
/// failed in this episode, solved again after each such failure.
pub struct EpisodePlan {
    graph: SkillGraph,
    values: Values,
}

impl EpisodePlan {
    pub fn new(graph: SkillGraph) -> Result<Self, GraphError> {
        let values = graph.value_iteration()?;
        Ok(Self { graph, values })
    }

    pub fn best_recovery(&self, m: usize) -> Option<Edge> {
        self.values.best_recovery[m]
    }

    pub fn recovery_failed(&mut self, m: usize, edge: Edge) -> Result<(), GraphError> {
        self.graph.remove_recovery(m, edge);
        self.values = self.graph.value_iteration()?;
        Ok(())
    }
}

/// One episode's policy of a strategy.
pub struct Policy<'a> {
    strategy: Strategy,
    /// The model and this episode's plan over its graph (open-loop needs neither).
    model: Option<(&'a TrainingState, EpisodePlan)>,
    /// Nominal skills in the task.
    skills: usize,
    /// Skills chosen so far.
    steps: usize,
    /// The last nominal skill chosen.
    last: Option<usize>,
    /// The planned recovery just chosen (its failure mode and edge), until the next judgement
    /// shows whether it reached a precondition.
    recovering: Option<(usize, Edge)>,
}

impl<'a> Policy<'a> {
    /// A policy of `strategy` for a task of `skills` nominal skills, with a model; every
    /// strategy but open-loop needs the model's preconditions, and learned+heuristics its
    /// hand-engineered edges.
    pub fn new(
        strategy: Strategy,
        model: Option<&'a TrainingState>,
        skills: usize,
    ) -> Result<Self, String> {
        if model.is_none() && strategy != Strategy::OpenLoop {
            return Err(format!(
                "{} judges beliefs by a model's preconditions and no model is loaded (open-loop runs without one)",
                strategy.name()
            ));
        }
        if let Some(m) = model
            && strategy == Strategy::LearnedWithHeuristics
            && m.graph.heuristics.is_empty()
        {
            return Err(format!(
                "{} needs the hand-engineered recoveries as edges of the model's skill graph, and this model has none (train it again to have them validated)",
                strategy.name()
            ));
        }
        let model = match model {
            Some(m) => Some((
                m,
                EpisodePlan::new(strategy.graph(&m.graph))
                    .map_err(|e| format!("the model's skill graph: {e}"))?,
            )),
            None => None,
        };
        Ok(Policy {
            strategy,
            model,
            skills,
            steps: 0,
            last: None,
            recovering: None,
        })
    }

    /// Runs `choice` on `robot` from `belief` (`rng`: the draw of recover-to-prev's target).
    pub fn run<R: Robot + ?Sized, G: Rng + ?Sized>(
        &self,
        choice: &Choice,
        task: &Task,
        robot: &mut R,
        belief: &Belief,
        rng: &mut G,
    ) -> Result<(), R::Error> {
        match choice {
            Choice::Nominal(j) | Choice::Retry(j) => task.run_nominal(robot, *j, belief),
            Choice::RecoverToPrev(j) => match &self.model {
                Some((m, _)) => {
                    Heuristic::RecoverToPrev.run(task, robot, &m.chain, *j, belief, rng)
                }
                None => Ok(()),
            },
            Choice::RecoverToStart => heuristics::recover_to_start(task, robot),
            Choice::Recovery { theta, .. } => task.run_recovery(robot, theta),
            Choice::Stop(_) => Ok(()),
        }
    }

    /// Why it was chosen.
    pub fn reason(&self, choice: &Choice, task: &Task) -> String {
        let skill = |j: usize| task.skills.nominal[j].name.as_str();
        // learned+heuristics' hand-engineered choice is the graph's, from a failure mode.
        if let (
            Some((m, Edge::Heuristic(h))),
            Choice::Retry(_) | Choice::RecoverToPrev(_) | Choice::RecoverToStart,
        ) = (self.recovering, choice)
        {
            return format!(
                "failure mode {m}: the graph's best recovery is the hand-engineered {}",
                h.name()
            );
        }
        match choice {
            Choice::Nominal(j) if self.strategy == Strategy::OpenLoop => {
                format!("open-loop: {} is next, on the first estimate", skill(*j))
            }
            Choice::Nominal(j) => format!("the precondition of {} holds", skill(*j)),
            Choice::Retry(j) => format!("no precondition holds: retry {}", skill(*j)),
            Choice::RecoverToPrev(j) => format!(
                "no precondition holds: straight back to the precondition of {}",
                skill(*j)
            ),
            Choice::RecoverToStart => "no precondition holds: back to the start".into(),
            Choice::Recovery { mode, target, .. } => {
                let to = task
                    .skills
                    .nominal
                    .get(*target)
                    .map_or("the goal".to_string(), |s| {
                        format!("the precondition of {}", s.name)
                    });
                format!("failure mode {mode}: the learned recovery to {to}")
            }
            Choice::Stop(why) => why.clone(),
        }
    }

    /// The nominal skill a failure is blamed on: the last one run (the first, if none ran).
    pub fn failed_skill(&self) -> usize {
        self.last.unwrap_or(0)
    }

    /// The last nominal skill chosen.
    pub fn last_nominal(&self) -> Option<usize> {
        self.last
    }

    /// The next skill from a belief in `state` whose highest holding precondition is that of
    /// nominal skill `applicable` (None: a failure; open-loop ignores it), with `mode` the
    /// failure mode of the state (asked only on a failure).
    pub fn next(
        &mut self,
        state: &WorldState,
        applicable: Option<usize>,
        mode: impl FnOnce() -> usize,
    ) -> Result<Choice, GraphError> {
        let choice = self.choose(state, applicable, mode)?;
        if let Choice::Nominal(j) = choice {
            self.last = Some(j);
        }
        self.steps += usize::from(!matches!(choice, Choice::Stop(_)));
        Ok(choice)
    }

    fn choose(
        &mut self,
        state: &WorldState,
        applicable: Option<usize>,
        mode: impl FnOnce() -> usize,
    ) -> Result<Choice, GraphError> {
        if self.strategy == Strategy::OpenLoop {
            return Ok(if self.steps < self.skills {
                Choice::Nominal(self.steps)
            } else {
                Choice::Stop("open-loop ran every nominal skill".into())
            });
        }
        let recovered = self.recovering.take();
        if let Some(j) = applicable {
            return Ok(Choice::Nominal(j));
        }
        let failed = self.failed_skill();
        let Some((model, plan)) = &mut self.model else {
            return Ok(Choice::Stop("no model is loaded".into()));
        };
        let m = mode();
        if let Some((rm, rj)) = recovered {
            plan.recovery_failed(rm, rj)?;
        }
        // An untrained recovery (no data to generalise from) is no choice: the graph is planned
        // again without it, so the goal goes on with the next best or stops saying what was tried.
        let mut untrained = Vec::new();
        loop {
            let edge = match self.strategy {
                Strategy::NoRecovery | Strategy::OpenLoop => {
                    return Ok(Choice::Stop("no-recovery stops at a failure".into()));
                }
                Strategy::Retry => return Ok(Choice::Retry(failed)),
                Strategy::RecoverToPrev => return Ok(Choice::RecoverToPrev(failed)),
                Strategy::RecoverToStart => return Ok(Choice::RecoverToStart),
                Strategy::LearnedToPrev => Some(Edge::Learned(failed)),
                Strategy::LearnedToStart => Some(Edge::Learned(0)),
                Strategy::Learned | Strategy::LearnedWithHeuristics => plan.best_recovery(m),
            };
            let target = match edge {
                Some(Edge::Heuristic(h)) => {
                    self.recovering = Some((m, Edge::Heuristic(h)));
                    return Ok(heuristic_choice(h, failed));
                }
                Some(Edge::Learned(j)) if !untrained.contains(&j) => Some(j),
                _ => None,
            };
            let Some(target) = target else {
                let why = if untrained.is_empty() {
                    String::new()
                } else {
                    format!(
                        " (untrained: {})",
                        untrained
                            .iter()
                            .map(|j| format!("({m}, {j})"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                };
                return Ok(Choice::Stop(format!(
                    "no recovery from failure mode {m} is left to try{why}"
                )));
            };
            let recovery = model.recovery((m, target));
            if let Some(theta) = recovery.predict(
                state,
                &model.failure_modes.standardizer,
                &model.config.recovery,
            ) {
                if self.strategy.plans() {
                    self.recovering = Some((m, Edge::Learned(target)));
                }
                return Ok(Choice::Recovery {
                    mode: m,
                    target,
                    theta,
                });
            }
            untrained.push(target);
            if self.strategy.plans() {
                plan.recovery_failed(m, Edge::Learned(target))?;
            }
        }
    }
}

/// What hand-engineered recovery `h` runs after nominal skill `failed` failed.
fn heuristic_choice(h: Heuristic, failed: usize) -> Choice {
    match h {
        Heuristic::Retry => Choice::Retry(failed),
        Heuristic::RecoverToPrev => Choice::RecoverToPrev(failed),
        Heuristic::RecoverToStart => Choice::RecoverToStart,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::graph::HeuristicEdge;

    /// One failure mode after each of two skills; from it, recoveries to rho_0 (q 0.9), rho_1
    /// (q 0.6) and the goal (q 0.5), and a retry of the last skill to the goal (q 0.7). Valued:
    /// the retry -4, to rho_1 (through skill 1 to the goal) -5.6, to the goal -6, to rho_0 less.
    fn graph() -> SkillGraph {
        SkillGraph {
            nominal_success: vec![0.8, 0.5],
            failure_given_nominal: vec![vec![1.0], vec![1.0]],
            recovery_success: vec![vec![Some(0.9), Some(0.6), Some(0.5)]],
            failure_sizes: vec![1.0],
            step_cost: 1.0,
            fail_cost: 10.0,
            heuristics: vec![vec![HeuristicEdge {
                heuristic: Heuristic::Retry,
                target: 2,
                q: 0.7,
            }]],
        }
    }

    #[test]
    fn the_plan_drops_each_failed_recovery_for_the_rest_of_the_episode() {
        let g = Strategy::Learned.graph(&graph());
        let mut plan = EpisodePlan::new(g.clone()).unwrap();
        let mut tried = vec![];
        while let Some(edge) = plan.best_recovery(0) {
            assert!(
                matches!(edge, Edge::Learned(_)),
                "learned plans without heuristics"
            );
            assert!(!tried.contains(&edge), "{edge:?} again after {tried:?}");
            tried.push(edge);
            plan.recovery_failed(0, edge).unwrap();
        }
        assert_eq!(tried.len(), 3, "{tried:?}");
        // The next episode plans afresh.
        assert_eq!(
            EpisodePlan::new(g).unwrap().best_recovery(0),
            Some(tried[0])
        );
    }

    #[test]
    fn learned_with_heuristics_plans_over_both_and_falls_back_to_learned() {
        let mut plan = EpisodePlan::new(Strategy::LearnedWithHeuristics.graph(&graph())).unwrap();
        let retry = Edge::Heuristic(Heuristic::Retry);
        assert_eq!(plan.best_recovery(0), Some(retry));
        plan.recovery_failed(0, retry).unwrap();
        assert_eq!(plan.best_recovery(0), Some(Edge::Learned(1)));
        assert_eq!(heuristic_choice(Heuristic::Retry, 1), Choice::Retry(1));
        assert_eq!(
            heuristic_choice(Heuristic::RecoverToPrev, 2),
            Choice::RecoverToPrev(2)
        );
    }

    #[test]
    fn strategies_parse_by_name_and_unknown_ones_are_named_in_the_error() {
        for s in Strategy::ALL {
            assert_eq!(s.name().parse::<Strategy>(), Ok(s));
        }
        let e = "learnt".parse::<Strategy>().unwrap_err();
        assert!(
            e.contains("\"learnt\"") && e.contains("recover-to-start"),
            "{e}"
        );
    }
}
