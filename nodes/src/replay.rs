//! `reskill replay`: bag replay evaluation without DDS. The recorded beliefs go through the
//! given model's precondition monitor and failure classifier (the nodes' own functions,
//! [`judge`] and [`classify`]), episode by episode (split at the task starts on
//! `/reskill/skill_events`), and are set against what the bag recorded: the symbolic states
//! (identical when the model is the one that judged them), the ground truth
//! (`/reskill/sim/world_state`, judged by the same preconditions: a confusion matrix per
//! precondition and of failures) and the task's recorded outcome.

use crate::classifier::classify;
use crate::model_watch::Loaded;
use crate::monitor::judge;
use crate::play::{Bag, decode};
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
    pub beliefs: u64,
    /// Recorded symbolic states compared (same stamp and model), and how many were identical.
    pub symbolic_compared: u64,
    pub symbolic_identical: u64,
    /// Believed against true (the ground truth at the belief's stamp): per precondition, and of
    /// the failure flag. Empty without ground truth in the bag.
    pub preconditions: BTreeMap<String, Confusion>,
    pub failure: Confusion,
    /// Beliefs that could not be judged, with why (the first few).
    pub refused: Vec<String>,
    /// Seconds of bag replayed, and of wall time.
    pub bag_s: f64,
    pub wall_s: f64,
}

/// A recorded message of a type replay reads.
enum Recorded {
    Belief(Box<Belief>),
    Symbolic(Box<SymbolicState>),
    Event(SkillEvent),
    Truth(Box<WorldState>),
}

/// A failure in the belief a skill was chosen on (or the task ended on), with its mode and the
/// recovery the model's graph picks for it.
fn decided(
    episode: &mut EpisodeReport,
    belief: Option<(i64, bool, [f64; 18])>,
    model: &Loaded,
    values: &reskill::graph::Values,
) {
    let state = &model.model.state;
    let Some((stamp, true, s)) = belief else {
        return;
    };
    if let Ok(c) = classify(&state.failure_modes, &state.chain, &s) {
        episode.failures.push(Detected {
            time_s: stamp as f64 * 1e-9,
            mode: c.mode,
            recovery_target: values.best_recovery[c.mode],
            posterior: c.posterior,
        });
    }
}

/// Replays `bag` through `model`.
pub fn replay(bag: &Bag, model: &Loaded) -> anyhow::Result<Report> {
    let started = std::time::Instant::now();
    let state = &model.model.state;
    let values = state.graph.value_iteration()?;
    let names: Vec<String> = state
        .chain
        .preconditions
        .iter()
        .map(|p| p.name.clone())
        .collect();
    let mut recorded = Vec::new();
    for (t, channel, cdr) in &bag.messages {
        let (topic, ty, _) = &bag.topics[channel];
        let m = match ty.as_str() {
            "reskill_msgs/msg/Belief" => {
                decode::<Belief>(cdr).map(|m| Recorded::Belief(Box::new(m)))
            }
            "reskill_msgs/msg/SymbolicState" => {
                decode::<SymbolicState>(cdr).map(|m| Recorded::Symbolic(Box::new(m)))
            }
            "reskill_msgs/msg/SkillEvent" => decode::<SkillEvent>(cdr).map(Recorded::Event),
            "reskill_msgs/msg/WorldState" => {
                decode::<WorldState>(cdr).map(|m| Recorded::Truth(Box::new(m)))
            }
            _ => continue,
        }
        .map_err(|e| anyhow::anyhow!("{topic}: {e}"))?;
        recorded.push((*t, m));
    }
    anyhow::ensure!(
        recorded
            .iter()
            .any(|(_, m)| matches!(m, Recorded::Belief(_))),
        "the bag has no /reskill/belief (reskill_msgs/msg/Belief): replay judges beliefs; record them with `reskill record`"
    );
    let symbolic: BTreeMap<i64, &SymbolicState> = recorded
        .iter()
        .filter_map(|(_, m)| match m {
            Recorded::Symbolic(s) if s.model_sha256 == model.info.sha256 => {
                Some((s.header.stamp.to_nanos(), s.as_ref()))
            }
            _ => None,
        })
        .collect();
    // The ground truth by stamp: a belief is set against the world at its own stamp, whatever
    // order the recorder received the two in.
    let truths: BTreeMap<i64, &WorldState> = recorded
        .iter()
        .filter_map(|(_, m)| match m {
            Recorded::Truth(w) => Some((w.header.stamp.to_nanos(), w.as_ref())),
            _ => None,
        })
        .collect();
    let truth_at = |stamp: i64| {
        truths
            .range(..=stamp)
            .next_back()
            .or_else(|| truths.range(stamp..).next())
            .map(|(_, w)| *w)
    };
    let mut report = Report {
        preconditions: names
            .iter()
            .map(|n| (n.clone(), Confusion::default()))
            .collect(),
        ..Default::default()
    };
    let mut episode = EpisodeReport::default();
    let mut truth: Option<&WorldState> = None;
    // The latest belief judged (stamp, a failure, the state): the one the next skill is chosen on.
    let mut last: Option<(i64, bool, [f64; 18])> = None;
    for (_, m) in &recorded {
        match m {
            Recorded::Truth(w) => truth = Some(w),
            Recorded::Event(e) if e.kind == SkillEvent::KIND_TASK && e.start => {
                if episode.beliefs > 0 || !episode.skills.is_empty() {
                    report.episodes.push(std::mem::take(&mut episode));
                }
                episode.strategy = e.skill.clone();
                last = None;
            }
            Recorded::Event(e) if e.kind == SkillEvent::KIND_TASK => {
                decided(&mut episode, last.take(), model, &values);
                episode.outcome = e.outcome.clone();
                episode.truth_agrees = truth.map(|w| w.door_open == (e.outcome == "door open"));
            }
            Recorded::Event(e) if e.start => {
                decided(&mut episode, last.take(), model, &values);
                episode.skills.push(e.skill.clone());
            }
            Recorded::Event(_) => {}
            Recorded::Symbolic(_) => {}
            Recorded::Belief(b) => {
                report.beliefs += 1;
                episode.beliefs += 1;
                let j = match judge(&state.chain, &b.state) {
                    Ok(j) => j,
                    Err(why) => {
                        if report.refused.len() < 5 {
                            report.refused.push(why);
                        }
                        continue;
                    }
                };
                if let Some(s) = symbolic.get(&b.header.stamp.to_nanos()) {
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
                if let Some(w) = truth_at(b.header.stamp.to_nanos())
                    && let Ok(t) = judge(&state.chain, &w.state)
                {
                    for (n, (b, t)) in names.iter().zip(j.holds.iter().zip(&t.holds)) {
                        if let Some(c) = report.preconditions.get_mut(n) {
                            c.add(*b, *t);
                        }
                    }
                    report.failure.add(j.failure, t.failure);
                }
                last = Some((b.header.stamp.to_nanos(), j.failure, b.state));
            }
        }
    }
    if episode.beliefs > 0 || !episode.skills.is_empty() {
        report.episodes.push(episode);
    }
    let (first, last) = (
        bag.messages.first().map_or(0, |m| m.0),
        bag.messages.last().map_or(0, |m| m.0),
    );
    report.bag_s = last.saturating_sub(first) as f64 * 1e-9;
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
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
    s += &format!(
        "{} beliefs; recorded symbolic states of this model: {} of {} identical on replay\n",
        r.beliefs, r.symbolic_identical, r.symbolic_compared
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
        "replayed {:.1} s of bag in {:.3} s ({:.0}x real time)\n",
        r.bag_s,
        r.wall_s,
        r.bag_s / r.wall_s.max(1e-9)
    );
    s
}
