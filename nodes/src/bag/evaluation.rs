//! `reskill evaluate --bag DIR`: the in-process evaluation (no DDS), each episode written into a
//! bag with the topics and types the node set publishes: the arm's commands and states, the
//! ground truth every physics step, the belief each skill is chosen on with its symbolic state
//! and failure mode (by the nodes' own [`judge`] and [`classify`]), the skill events, and the
//! episode's facts in the bag's metadata, as the skill executor's bags have them. Stamps and log
//! times are sim time, so a bag is the same whatever the thread count.
//!
//! The in-process evaluation perceives only where a skill is chosen (the protocol's simulated
//! estimate), so these bags have no handle observations: `reskill replay` judges their recorded
//! beliefs.

use crate::bag::record::TOPICS;
use crate::bag::{BagWriter, cdr};
use crate::classifier::{classify, failure_mode};
use crate::executor::event_of;
use crate::monitor::{judge, symbolic_state};
use crate::ros::model_watch::Loaded;
use crate::ros::pose::to_pose;
use crate::sim::{ArmState, truth};
use reskill::results::eval::{Episode, episode_seed};
use reskill::results::policy::{Choice, Strategy};
use reskill::results::watch::Watch;
use reskill::robot::sim::Sim;
use reskill::robot::task::{Belief as InProcessBelief, Task};
use reskill::robot::world;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::reskill_msgs::{Belief, SkillEvent};
use reskill_msgs::std_msgs::Header;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The topics these bags hold, with the names the node set uses.
const BAG_TOPICS: [&str; 9] = [
    "/franka/joint_states",
    "/franka_robot_state_broadcaster/current_pose",
    "/franka_gripper/joint_states",
    "/cartesian_impedance_example_controller/equilibrium_pose",
    "/reskill/sim/world_state",
    "/reskill/belief",
    "/reskill/symbolic_state",
    "/reskill/failure_mode",
    "/reskill/skill_events",
];

const ARM: &str = "panda";

/// Where the bags go and what they are judged with; what went wrong writing them.
pub struct EvaluationBags<'a> {
    pub dir: PathBuf,
    pub task: &'a Task,
    pub model: &'a Loaded,
    pub errors: Mutex<Vec<String>>,
}

impl<'a> EvaluationBags<'a> {
    /// The bag of episode `e`: `DIR/STRATEGY-SEED-EPISODE.mcap`.
    pub fn path(&self, e: &Episode) -> PathBuf {
        self.dir.join(format!(
            "{}-{}-{:03}.mcap",
            e.strategy.name(),
            e.seed,
            e.index
        ))
    }

    /// The watcher writing episode `e`'s bag (or, when it cannot be created, nothing, and why).
    pub fn watch_for(&'a self, e: &Episode) -> Box<dyn Watch + 'a> {
        let path = self.path(e);
        match EpisodeBag::create(self, &path, *e) {
            Ok(bag) => Box::new(bag),
            Err(why) => {
                self.fail(why);
                Box::new(())
            }
        }
    }

    fn fail(&self, why: String) {
        if let Ok(mut errors) = self.errors.lock() {
            errors.push(why);
        }
    }
}

/// One episode's bag being written.
struct EpisodeBag<'a> {
    bags: &'a EvaluationBags<'a>,
    path: PathBuf,
    bag: Option<BagWriter>,
    /// The channel of each of [`BAG_TOPICS`].
    channels: Vec<u16>,
    episode: Episode,
    joint_names: Vec<String>,
    finger_names: Vec<String>,
    skills: Vec<String>,
    recoveries: Vec<String>,
    /// The stamp of the task's start event, which its beliefs name.
    task_start: Time,
}

impl<'a> EpisodeBag<'a> {
    fn create(bags: &'a EvaluationBags<'a>, path: &Path, episode: Episode) -> Result<Self, String> {
        let why = |e: crate::bag::BagError| e.to_string();
        let mut bag = BagWriter::create(path).map_err(why)?;
        let mut channels = Vec::new();
        for name in BAG_TOPICS {
            let added = match TOPICS.iter().find(|t| t.0 == name) {
                Some(&(topic, ty, qos)) => bag.add_topic(topic, ty, qos).map_err(why),
                None => Err(format!("{name}: not a topic reskill records")),
            };
            match added {
                Ok(c) => channels.push(c),
                Err(e) => {
                    // The file is this bag's own, begun a moment ago: it goes with it.
                    drop(bag);
                    let _ = std::fs::remove_file(path);
                    return Err(e);
                }
            }
        }
        Ok(EpisodeBag {
            bags,
            path: path.to_path_buf(),
            bag: Some(bag),
            channels,
            episode,
            joint_names: (1..=7).map(|i| format!("{ARM}_joint{i}")).collect(),
            finger_names: (1..=2).map(|i| format!("{ARM}_finger_joint{i}")).collect(),
            skills: Vec::new(),
            recoveries: Vec::new(),
            task_start: Time::ZERO,
        })
    }

    fn header(sim: &Sim) -> Header {
        Header {
            stamp: Time::from_nanos(ns(sim)),
            frame_id: format!("{ARM}_link0"),
        }
    }

    /// Writes `m` on `topic` at sim time; a failure ends the bag, said once.
    fn write<M: Serialize>(&mut self, sim: &Sim, topic: &str, m: &M) {
        let Some(bag) = &mut self.bag else {
            return;
        };
        let i = BAG_TOPICS.iter().position(|t| *t == topic).unwrap_or(0);
        let t = ns(sim).max(0) as u64;
        let written = cdr(m).and_then(|bytes| {
            bag.write(self.channels[i], t, t, &bytes)
                .map_err(|e| e.to_string())
        });
        if let Err(why) = written {
            self.bag = None;
            self.bags
                .fail(format!("{}: {topic}: {why}", self.path.display()));
        }
    }

    fn event(
        &mut self,
        sim: &Sim,
        kind: &str,
        skill: &str,
        start: bool,
        mt: (i32, i32),
        out: &str,
    ) {
        let e = SkillEvent {
            header: Self::header(sim),
            kind: kind.into(),
            skill: skill.into(),
            start,
            failure_mode: mt.0,
            target: mt.1,
            outcome: out.into(),
        };
        self.write(sim, "/reskill/skill_events", &e);
    }
}

fn ns(sim: &Sim) -> i64 {
    (reskill::robot::hardware::Robot::time(sim) * 1e9).round() as i64
}

impl Watch for EpisodeBag<'_> {
    fn started(&mut self, sim: &Sim, strategy: Strategy) {
        self.task_start = Self::header(sim).stamp;
        self.event(
            sim,
            SkillEvent::KIND_TASK,
            strategy.name(),
            true,
            (-1, -1),
            "",
        );
    }

    fn step(&mut self, sim: &Sim) {
        let header = Self::header(sim);
        let arm = ArmState::of(sim, &self.joint_names, &self.finger_names, &header);
        self.write(sim, "/franka/joint_states", &arm.joints);
        self.write(sim, "/franka_gripper/joint_states", &arm.fingers);
        self.write(
            sim,
            "/franka_robot_state_broadcaster/current_pose",
            &arm.tcp,
        );
        let handle = &self.bags.task.handle.name;
        let (seed, index) = (episode_seed(self.episode.seed), self.episode.index);
        let w = truth(sim, header, handle, seed, index);
        self.write(sim, "/reskill/sim/world_state", &w);
    }

    fn command(&mut self, sim: &Sim, target: &nalgebra::Isometry3<f64>) {
        let m = PoseStamped {
            header: Self::header(sim),
            pose: to_pose(target),
        };
        self.write(
            sim,
            "/cartesian_impedance_example_controller/equilibrium_pose",
            &m,
        );
    }

    fn belief(&mut self, sim: &Sim, belief: &InProcessBelief, actions: u32, sigma: f64) {
        let var = sigma * sigma;
        let mut variance = [0.0; world::DIM];
        variance[world::HANDLE..world::HANDLE + 3].fill(var);
        let header = Self::header(sim);
        let state = belief.state.0;
        let b = Belief {
            header: header.clone(),
            names: world::NAMES.map(str::to_string),
            state,
            variance,
            handle_covariance: [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var],
            // The protocol's estimate after k actions averages 4^k observations.
            observations: 4u32.saturating_pow(actions),
            actions,
            task_start: self.task_start,
        };
        self.write(sim, "/reskill/belief", &b);
        let model = &self.bags.model;
        let s = &model.model.state;
        let Ok(j) = judge(&s.chain, &state) else {
            return;
        };
        let failure = j.failure;
        let sha = &model.info.sha256;
        let symbolic = symbolic_state(j, header.clone(), state, sha);
        self.write(sim, "/reskill/symbolic_state", &symbolic);
        if failure && let Ok(c) = classify(&s.failure_modes, &s.chain, &state) {
            let m = failure_mode(c, header, state, sha);
            self.write(sim, "/reskill/failure_mode", &m);
        }
    }

    fn skill(&mut self, sim: &Sim, choice: &Choice, start: bool) {
        let (kind, mode, target) = event_of(choice);
        let name = choice.skill_name(self.bags.task);
        if start {
            self.skills.push(name.clone());
            if let Choice::Recovery { mode, target, .. } = choice {
                self.recoveries.push(format!("({mode}, {target})"));
            }
        }
        let outcome = if start { "" } else { "ran" };
        self.event(sim, kind, &name, start, (mode, target), outcome);
    }

    fn ended(&mut self, sim: &Sim, strategy: Strategy, open: bool) {
        let outcome = if open { "door open" } else { "door shut" };
        self.event(
            sim,
            SkillEvent::KIND_TASK,
            strategy.name(),
            false,
            (-1, -1),
            outcome,
        );
        let Some(mut bag) = self.bag.take() else {
            return;
        };
        let e = &self.episode;
        let json = |l: &[String]| serde_json::to_string(l).unwrap_or_default();
        let facts = [
            (
                "reskill.source",
                "reskill evaluate (in-process)".to_string(),
            ),
            ("reskill.strategy", strategy.name().to_string()),
            ("reskill.outcome", outcome.to_string()),
            ("reskill.success", open.to_string()),
            ("reskill.skills", json(&self.skills)),
            ("reskill.recoveries", json(&self.recoveries)),
            ("reskill.cost_m", format!("{:.4}", sim.path_length())),
            ("reskill.model_sha256", self.bags.model.info.sha256.clone()),
            ("reskill.seed", episode_seed(e.seed).to_string()),
            ("reskill.evaluation_seed", e.seed.to_string()),
            ("reskill.episode", e.index.to_string()),
            ("reskill.handle", self.bags.task.handle.name.clone()),
            ("reskill.sigma", e.sigma.to_string()),
            ("reskill.estimator", "protocol".to_string()),
        ];
        for (k, v) in facts {
            bag.set_custom(k, &v);
        }
        if let Err(why) = bag.finish() {
            self.bags.fail(why.to_string());
        }
    }
}
