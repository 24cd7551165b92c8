//! `reskill replay`: bag replay evaluation without DDS. The recorded beliefs go through the
//! given model's precondition monitor and failure classifier (the nodes' own functions,
//! [`judge`] and [`classify`]), episode by episode (split at the task starts on
//! `/reskill/skill_events`), and are set against what the bag recorded: the symbolic states
//! (identical when the model is the one that judged them), the ground truth
//! (`/reskill/sim/world_state`, judged by the same preconditions: a confusion matrix per
//! precondition and of failures) and the task's recorded outcome.

use crate::bag::play::{Bag, decode};
use crate::classifier::classify;
use crate::estimator::{Estimator, Input, in_publish_order};
use crate::monitor::judge;
use crate::ros::model_watch::Loaded;
use crate::ros::params::{Get, Values};
use reskill::method::graph::Edge;
use reskill::results::policy::Strategy;
use reskill_msgs::reskill_msgs::{Belief, SkillEvent, SymbolicState, WorldState};
use serde::Serialize;
use std::collections::BTreeMap;

/// Believed against true, counted over beliefs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    pub true_positive: u64,
    pub false_positive: u64,
    pub false_negative: u64,
    pub true_negative: u64,
}

impl Confusion {
    fn add(&mut self, believed: bool, truth: bool) {
        match (believed, truth) {
            (true, true) => self.true_positive += 1,
            (true, false) => self.false_positive += 1,
            (false, true) => self.false_negative += 1,
            (false, false) => self.true_negative += 1,
        }
    }
}

/// A failure the model detects in a belief a skill was chosen on (the last before the skill's
/// start event) or the task ended on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Detected {
    /// Stamp of the belief (s).
    pub time_s: f64,
    pub mode: usize,
    pub posterior: Vec<f64>,
    /// The recovery the model's skill graph would run: the precondition it aims at.
    pub recovery_target: Option<usize>,
}

/// One episode of the bag.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EpisodeReport {
    /// The task's strategy, from its start event (empty without events).
    pub strategy: String,
    /// The skills run, from their start events.
    pub skills: Vec<String>,
    pub beliefs: u64,
    /// Per precondition, the beliefs in which it held.
    pub held: BTreeMap<String, u64>,
    pub failures: Vec<Detected>,
    /// The recorded outcome (the task's end event), and whether the ground truth at the end
    /// agrees with it.
    pub outcome: String,
    pub truth_agrees: Option<bool>,
}

/// The whole replay.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Report {
    pub episodes: Vec<EpisodeReport>,
    /// Whether the beliefs were estimated afresh from the recorded observations and robot
    /// states (else the recorded beliefs were judged).
    pub estimated: bool,
    pub beliefs: u64,
    /// Estimated beliefs from a task's start on with a recorded belief of the same stamp, and
    /// how many were identical to it (state, variance, observations and actions); the largest
    /// state difference.
    pub beliefs_compared: u64,
    pub beliefs_identical: u64,
    pub belief_max_difference: f64,
    /// Recorded symbolic states compared (same stamp and model), and how many were identical.
    pub symbolic_compared: u64,
    pub symbolic_identical: u64,
    /// Believed against true (the ground truth at the belief's stamp): per precondition, and of
    /// the failure flag. Empty without ground truth in the bag.
    pub preconditions: BTreeMap<String, Confusion>,
    pub failure: Confusion,
    /// Inputs that could not be used, with why (the first few).
    pub refused: Vec<String>,
    /// Seconds of robot time the bag spans (its messages' stamps from the first task's start),
    /// of its recording (log time; the sim in lockstep runs faster than real time) and of the
    /// replay.
    pub robot_s: f64,
    pub recorded_s: f64,
    pub wall_s: f64,
}

/// A recorded message of a type replay reads.
enum Recorded {
    /// An input of the estimator (skill events drive the episodes too).
    Input(Input),
    Truth(Box<WorldState>),
    Belief(Box<Belief>),
    Symbolic(Box<SymbolicState>),
    End,
}

/// A failure in the belief a skill was chosen on (or the task ended on), with its mode and the
/// recovery the model's graph picks for it.
fn decided(
    episode: &mut EpisodeReport,
    belief: Option<(i64, bool, [f64; 18])>,
    model: &Loaded,
    values: &reskill::method::graph::Values,
) {
    let state = &model.model.state;
    let Some((stamp, true, s)) = belief else {
        return;
    };
    if let Ok(c) = classify(&state.failure_modes, &state.chain, &s) {
        episode.failures.push(Detected {
            time_s: stamp as f64 * 1e-9,
            mode: c.mode,
            recovery_target: match values.best_recovery[c.mode] {
                Some(Edge::Learned(j)) => Some(j),
                _ => None,
            },
            posterior: c.posterior,
        });
    }
}

/// The topics the estimator reads, by its parameters.
struct Topics {
    joint_states: String,
    current_pose: String,
    gripper: String,
    handle_pose: String,
    door_state: String,
    skill_events: String,
}

impl Topics {
    /// The estimator's, or none but the skill events when the recorded beliefs are judged.
    fn of(estimator: Option<&Values>) -> Self {
        let t = |name: &str, default: &str| estimator.map_or(default.into(), |v| v.string(name));
        Topics {
            joint_states: t("joint_states_topic", ""),
            current_pose: t("current_pose_topic", ""),
            gripper: t("gripper_joint_states_topic", ""),
            handle_pose: t("handle_pose_topic", ""),
            door_state: t("door_state_topic", ""),
            skill_events: t("skill_events_topic", "/reskill/skill_events"),
        }
    }
}

/// The recorded messages replay reads, in the order they were published (the estimator's,
/// [`in_publish_order`]). The ground truth on the estimator's door state topic is both.
fn recorded(bag: &Bag, topics: &Topics) -> anyhow::Result<Vec<(i64, Recorded)>> {
    let mut inputs = Vec::new();
    let mut rest = Vec::new();
    for (_, channel, cdr, published) in &bag.messages {
        let (topic, ty, _) = &bag.topics[channel];
        let t = topic.as_str();
        let published = *published as i64;
        let fail = |e: String| anyhow::anyhow!("{topic}: {e}");
        match ty.as_str() {
            "reskill_msgs/msg/Belief" => {
                let b = decode(cdr).map_err(|e| {
                    fail(format!(
                        "{e} (a Belief recorded before beliefs named their task's start has no \
                         task_start: replay such a bag with the reskill that recorded it)"
                    ))
                })?;
                rest.push((published, Recorded::Belief(b)))
            }
            "reskill_msgs/msg/SymbolicState" => {
                rest.push((published, Recorded::Symbolic(decode(cdr).map_err(fail)?)))
            }
            "reskill_msgs/msg/WorldState" => {
                let w: Box<WorldState> = decode(cdr).map_err(fail)?;
                if t == topics.door_state {
                    inputs.push((published, Input::Door(w.clone())));
                }
                rest.push((published, Recorded::Truth(w)));
            }
            "reskill_msgs/msg/SkillEvent" if t == topics.skill_events => {
                inputs.push((published, Input::Event(decode(cdr).map_err(fail)?)))
            }
            "sensor_msgs/msg/JointState" if t == topics.joint_states => {
                inputs.push((published, Input::Joints(decode(cdr).map_err(fail)?)))
            }
            "sensor_msgs/msg/JointState" if t == topics.gripper => {
                inputs.push((published, Input::Gripper(decode(cdr).map_err(fail)?)))
            }
            "geometry_msgs/msg/PoseStamped" if t == topics.current_pose => {
                inputs.push((published, Input::Pose(decode(cdr).map_err(fail)?)))
            }
            "geometry_msgs/msg/PoseWithCovarianceStamped" if t == topics.handle_pose => {
                inputs.push((published, Input::Handle(decode(cdr).map_err(fail)?)))
            }
            _ => {}
        }
    }
    in_publish_order(&mut inputs);
    let mut all: Vec<(i64, Recorded)> = inputs
        .into_iter()
        .map(|(t, i)| (t, Recorded::Input(i)))
        .chain(rest)
        .collect();
    // Stable: the inputs keep the estimator's order among themselves.
    all.sort_by_key(|(t, _)| *t);
    Ok(all)
}

/// The topics of the estimator's inputs that `bag` lacks.
pub fn missing_inputs(bag: &Bag, estimator: &Values) -> Vec<String> {
    let has = |t: &str| bag.topics.values().any(|(topic, ..)| topic == t);
    [
        "joint_states_topic",
        "current_pose_topic",
        "gripper_joint_states_topic",
        "handle_pose_topic",
    ]
    .iter()
    .map(|p| estimator.string(p))
    .filter(|t| !has(t))
    .collect()
}

/// Replays `bag` through `model`: with `estimator`'s parameters, its beliefs are estimated
/// afresh from the recorded observations and robot states; without, the recorded beliefs are
/// judged.
pub fn replay(bag: &Bag, model: &Loaded, estimator: Option<&Values>) -> anyhow::Result<Report> {
    let started = std::time::Instant::now();
    let state = &model.model.state;
    // The learned strategy's choices.
    let values = Strategy::Learned.graph(&state.graph).value_iteration()?;
    let names: Vec<String> = state
        .chain
        .preconditions
        .iter()
        .map(|p| p.name.clone())
        .collect();
    let recorded = recorded(bag, &Topics::of(estimator))?;
    if estimator.is_none() {
        anyhow::ensure!(
            recorded
                .iter()
                .any(|(_, m)| matches!(m, Recorded::Belief(_))),
            "the bag has no /reskill/belief (reskill_msgs/msg/Belief) and replay is to judge the recorded beliefs; record them with `reskill record`"
        );
    }
    let mut estimate = estimator.map(Estimator::new).transpose()?;
    // What was recorded by stamp: beliefs, this model's symbolic states, the ground truth.
    let mut beliefs: BTreeMap<i64, &Belief> = BTreeMap::new();
    let mut symbolic: BTreeMap<i64, &SymbolicState> = BTreeMap::new();
    let mut truths: BTreeMap<i64, &WorldState> = BTreeMap::new();
    for (_, m) in &recorded {
        match m {
            Recorded::Belief(b) => {
                beliefs.insert(b.header.stamp.to_nanos(), b);
            }
            Recorded::Symbolic(s) if s.model_sha256 == model.info.sha256 => {
                symbolic.insert(s.header.stamp.to_nanos(), s);
            }
            Recorded::Truth(w) => {
                truths.insert(w.header.stamp.to_nanos(), w);
            }
            _ => {}
        }
    }
    // A belief is set against the world at its own stamp.
    let truth_at = |stamp: i64| {
        truths
            .range(..=stamp)
            .next_back()
            .or_else(|| truths.range(stamp..).next())
            .map(|(_, w)| *w)
    };
    let mut report = Report {
        estimated: estimate.is_some(),
        preconditions: names
            .iter()
            .map(|n| (n.clone(), Confusion::default()))
            .collect(),
        ..Default::default()
    };
    let refuse = |report: &mut Report, why: String| {
        if report.refused.len() < 5 {
            report.refused.push(why);
        }
    };
    let mut episode = EpisodeReport::default();
    // The estimator's state is the bag's from the first task's start on (it restarts then);
    // before, it holds what came before the bag did.
    let mut task_start_ns: Option<i64> = None;
    let mut truth: Option<&WorldState> = None;
    // The latest belief judged (stamp, a failure, the state): the one the next skill is chosen on.
    let mut last: Option<(i64, bool, [f64; 18])> = None;
    // The end of the bag lets out what the estimator still holds.
    let end = (i64::MAX, Recorded::End);
    for (published, m) in recorded.iter().chain([&end]) {
        let made: Vec<std::borrow::Cow<Belief>> = match m {
            Recorded::End => {
                let made = estimate.as_mut().map(Estimator::finish).unwrap_or_default();
                made.into_iter().map(std::borrow::Cow::Owned).collect()
            }
            Recorded::Truth(w) => {
                truth = Some(w);
                continue;
            }
            Recorded::Symbolic(_) => continue,
            Recorded::Belief(b) if estimate.is_none() => {
                vec![std::borrow::Cow::Borrowed(b.as_ref())]
            }
            Recorded::Belief(_) => continue,
            Recorded::Input(input) => {
                let (made, refused) = estimate
                    .as_mut()
                    .map(|e| e.take(input, *published))
                    .unwrap_or_default();
                if let Some((what, why)) = refused {
                    refuse(&mut report, format!("{what}: {why}"));
                }
                if let Input::Event(e) = input {
                    if e.kind == SkillEvent::KIND_TASK && e.start {
                        task_start_ns.get_or_insert(e.header.stamp.to_nanos());
                        if episode.beliefs > 0 || !episode.skills.is_empty() {
                            report.episodes.push(std::mem::take(&mut episode));
                        }
                        episode.strategy = e.skill.clone();
                        last = None;
                    } else if e.kind == SkillEvent::KIND_TASK {
                        decided(&mut episode, last.take(), model, &values);
                        episode.outcome = e.outcome.clone();
                        episode.truth_agrees =
                            truth.map(|w| w.door_open == (e.outcome == "door open"));
                    } else if e.start {
                        decided(&mut episode, last.take(), model, &values);
                        episode.skills.push(e.skill.clone());
                    }
                }
                made.into_iter().map(std::borrow::Cow::Owned).collect()
            }
        };
        for b in &made {
            report.beliefs += 1;
            episode.beliefs += 1;
            let stamp = b.header.stamp.to_nanos();
            let from_start = task_start_ns.is_some_and(|t| stamp >= t);
            if report.estimated && from_start {
                compare(&mut report, b, beliefs.get(&stamp));
            }
            let j = match judge(&state.chain, &b.state) {
                Ok(j) => j,
                Err(why) => {
                    refuse(&mut report, format!("belief: {why}"));
                    continue;
                }
            };
            if let Some(s) = symbolic
                .get(&stamp)
                .filter(|_| from_start || !report.estimated)
            {
                report.symbolic_compared += 1;
                let same = s.probability == j.probability
                    && s.holds == j.holds
                    && s.applicable_skill == j.applicable_skill.map_or(-1, |i| i as i32)
                    && s.failure == j.failure
                    && s.goal == j.goal;
                report.symbolic_identical += u64::from(same);
            }
            for (n, h) in names.iter().zip(&j.holds) {
                *episode.held.entry(n.clone()).or_default() += u64::from(*h);
            }
            if let Some(w) = truth_at(stamp)
                && let Ok(t) = judge(&state.chain, &w.state)
            {
                for (n, (b, t)) in names.iter().zip(j.holds.iter().zip(&t.holds)) {
                    if let Some(c) = report.preconditions.get_mut(n) {
                        c.add(*b, *t);
                    }
                }
                report.failure.add(j.failure, t.failure);
            }
            last = Some((stamp, j.failure, b.state));
        }
    }
    if episode.beliefs > 0 || !episode.skills.is_empty() {
        report.episodes.push(episode);
    }
    if report.estimated && report.beliefs == 0 {
        anyhow::bail!(
            "no belief could be estimated from the bag's observations and robot states{}",
            report
                .refused
                .first()
                .map_or(String::new(), |w| format!(" ({w})"))
        );
    }
    let (first, last) = (
        bag.messages.first().map_or(0, |m| m.0),
        bag.messages.last().map_or(0, |m| m.0),
    );
    report.recorded_s = last.saturating_sub(first) as f64 * 1e-9;
    let stamps = recorded.iter().filter_map(|(_, m)| match m {
        Recorded::Input(i) => Some(i.stamp_ns()),
        Recorded::Truth(w) => Some(w.header.stamp.to_nanos()),
        Recorded::Belief(b) => Some(b.header.stamp.to_nanos()),
        _ => None,
    });
    let (lo, hi) = stamps.fold((i64::MAX, i64::MIN), |(lo, hi), t| (lo.min(t), hi.max(t)));
    // A reset moves the sim's clock: the span counts from the first task's start.
    let lo = task_start_ns.unwrap_or(lo);
    report.robot_s = hi.saturating_sub(lo).max(0) as f64 * 1e-9;
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// An estimated belief against the recorded one of its stamp.
fn compare(report: &mut Report, estimated: &Belief, recorded: Option<&&Belief>) {
    let Some(r) = recorded else {
        return;
    };
    report.beliefs_compared += 1;
    let same = estimated.state == r.state
        && estimated.variance == r.variance
        && estimated.observations == r.observations
        && estimated.actions == r.actions
        && estimated.task_start == r.task_start;
    report.beliefs_identical += u64::from(same);
    let d = estimated
        .state
        .iter()
        .zip(&r.state)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    report.belief_max_difference = report.belief_max_difference.max(d);
}

/// The report as text.
pub fn text(r: &Report) -> String {
    let mut s = String::new();
    for (i, e) in r.episodes.iter().enumerate() {
        s += &format!(
            "episode {i} ({}): {} beliefs; skills: {}\n",
            if e.strategy.is_empty() {
                "no task events"
            } else {
                &e.strategy
            },
            e.beliefs,
            if e.skills.is_empty() {
                "-".to_string()
            } else {
                e.skills.join(", ")
            }
        );
        let held: Vec<String> = e.held.iter().map(|(n, k)| format!("{n} {k}")).collect();
        s += &format!("  preconditions held in: {}\n", held.join(", "));
        for f in &e.failures {
            s += &format!(
                "  failure at {:.2} s: mode {} (p {:.2}); the model would recover to {}\n",
                f.time_s,
                f.mode,
                f.posterior.get(f.mode).copied().unwrap_or(0.0),
                f.recovery_target
                    .map_or("nothing (no recovery left)".into(), |j| format!(
                        "precondition {j}"
                    ))
            );
        }
        if !e.outcome.is_empty() {
            s += &format!(
                "  recorded outcome: {}{}\n",
                e.outcome,
                match e.truth_agrees {
                    Some(true) => " (the ground truth agrees)",
                    Some(false) => " (the ground truth DISAGREES)",
                    None => "",
                }
            );
        }
    }
    s += &if r.estimated {
        format!(
            "{} beliefs estimated from the recorded observations and robot states; {} of {} recorded beliefs identical (largest state difference {:.3e})\n",
            r.beliefs, r.beliefs_identical, r.beliefs_compared, r.belief_max_difference
        )
    } else {
        format!("{} recorded beliefs judged\n", r.beliefs)
    };
    s += &format!(
        "recorded symbolic states of this model: {} of {} identical on replay\n",
        r.symbolic_identical, r.symbolic_compared
    );
    s += "believed against true (tp fp fn tn):\n";
    for (n, c) in &r.preconditions {
        s += &format!(
            "  {n:<20} {} {} {} {}\n",
            c.true_positive, c.false_positive, c.false_negative, c.true_negative
        );
    }
    let c = &r.failure;
    s += &format!(
        "  {:<20} {} {} {} {}\n",
        "failure", c.true_positive, c.false_positive, c.false_negative, c.true_negative
    );
    s += &format!(
        "replayed {:.1} s of robot time ({:.1} s recorded) in {:.3} s: {:.0}x real time\n",
        r.robot_s,
        r.recorded_s,
        r.wall_s,
        r.robot_s / r.wall_s.max(1e-9)
    );
    s
}
