//! `reskill_skill_executor`: the `/reskill/execute_task` action. It opens the door with a
//! strategy as the in-process evaluation does (`reskill::policy`), on the node set's
//! judgements: each decision waits for the state estimator's belief after the last skill (in
//! `protocol` mode, one that averages 4^actions observations, so sigma halves after every
//! action as the protocol has it), the precondition monitor's symbolic state of that belief
//! and, on a failure, the failure classifier's mode. It runs the skills on the arm through the
//! `Robot` trait over franka_ros2's names ([`FrankaRobot`]), logs each skill's start and end on
//! `/reskill/skill_events`, gives feedback per skill and follows `/reskill/model`.
//!
//! The episode runs on a worker thread that owns the arm and the judgement topics; the node's
//! loop serves the action (cancel, results) and the model. Cancel stops the arm where it is:
//! the next control step holds the measured pose instead of the skill's next target.

use crate::action::{Arrival, Goals};
use crate::episode_bag::EpisodeBags;
use crate::franka::{FrankaRobot, Names};
use crate::model_watch::{self, Loaded, ModelWatch, advertise, read_at_start, subscribe};
use crate::params::{self, Declared, Get, Values};
use crate::ros;
use reskill::episode::episode_rng;
use reskill::hardware::{Robot, RobotError};
use reskill::kinematics::Joints;
use reskill::policy::{Choice, Policy, Strategy};
use reskill::task::Task;
use reskill::world::WorldState;
use reskill_msgs::reskill_msgs::{
    Belief, ExecuteTask, ExecuteTaskFeedback, ExecuteTaskGoal, ExecuteTaskResult, FailureMode,
    ResetEpisode, ResetEpisodeRequest, ResetEpisodeResponse, SkillEvent, SymbolicState,
};
use reskill_msgs::std_msgs::Header;
use reskill_msgs::{RosService, RosType};
use ros2_client::action::{GoalInfo, GoalStatusEnum};
use ros2_client::builtin_interfaces::Time;
use ros2_client::ros2::LogLevel;
use ros2_client::{Client, Node, ParameterValue, Publisher, ServiceMapping, Subscription};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

pub const NODE: &str = "reskill_skill_executor";

/// Keeps the executor's recover-to-prev draws apart from the sim's streams.
const EXECUTOR_STREAM: u64 = 0x6578_6563_0000_0000;

/// How long the arm holds while a judgement is awaited, per wait (s of robot time).
const HOLD_STEP: f64 = 0.02;

/// Skills per episode at most, whatever a goal asks.
const MAX_SKILLS: u32 = 100;

pub fn declared() -> Vec<Declared> {
    use ParameterValue::{Double, Integer};
    vec![
        params::text("model", ""),
        params::text("scene", ""),
        params::text("skills", ""),
        params::text("handle", ""),
        params::text("arm_id", "panda"),
        crate::estimator::mode_parameter(),
        Declared {
            name: "protocol_max_observations",
            default: Integer(256),
            check: params::count,
        },
        Declared {
            name: "max_skills",
            default: Integer(10),
            check: params::count,
        },
        Declared {
            name: "judgement_timeout",
            default: Double(10.0),
            check: params::positive,
        },
        params::ros_name("action", "/reskill/execute_task"),
        params::ros_name("model_topic", "/reskill/model"),
        params::ros_name("belief_topic", "/reskill/belief"),
        params::ros_name("symbolic_state_topic", "/reskill/symbolic_state"),
        params::ros_name("failure_mode_topic", "/reskill/failure_mode"),
        params::ros_name("skill_events_topic", "/reskill/skill_events"),
        params::ros_name("reset_service", "/reskill/sim/reset"),
        params::ros_name("joint_states_topic", "/franka/joint_states"),
        params::ros_name(
            "current_pose_topic",
            "/franka_robot_state_broadcaster/current_pose",
        ),
        params::ros_name(
            "equilibrium_pose_topic",
            "/cartesian_impedance_example_controller/equilibrium_pose",
        ),
        params::ros_name("gripper_namespace", "/franka_gripper"),
    ]
}

/// An episode for the worker: the goal, the model when there is one, and the cancel flag.
struct Job {
    goal: ExecuteTaskGoal,
    strategy: Strategy,
    model: Option<Arc<Loaded>>,
    stop: Arc<AtomicBool>,
}

/// What the worker reports.
enum Report {
    Feedback(Box<ExecuteTaskFeedback>),
    Log(LogLevel, String),
    Done(GoalStatusEnum, ExecuteTaskResult),
}

/// The goal being executed.
struct Running {
    info: GoalInfo,
    stop: Arc<AtomicBool>,
}

pub struct ExecutorNode {
    node: Node,
    goals: Goals<ExecuteTask>,
    model: ModelWatch,
    jobs: Sender<Job>,
    reports: Receiver<Report>,
    running: Option<Running>,
    default_max_skills: u32,
}

impl ExecutorNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let task = params::task(&values, &values.string("handle"))?;
        let context = ros::context()?;
        let mut node = ros::node(&context, NODE, &values, read_at_start)?;
        let goals = Goals::new(&mut node, &values.string("action"))?;
        let model = ModelWatch::new(
            &mut node,
            &values.string("model_topic"),
            &values.string("model"),
        )?;
        let arm = Arm::new(&mut node, &values, task)?;
        ros::spin(&mut node)?;
        let (jobs, job_rx) = channel();
        let (report_tx, reports) = channel();
        std::thread::spawn(move || arm.serve(job_rx, report_tx));
        let me = ExecutorNode {
            node,
            goals,
            model,
            jobs,
            reports,
            running: None,
            default_max_skills: values.integer("max_skills") as u32,
        };
        let msg = match me.model.current() {
            Some(m) => format!("executing with the model {}", model_watch::describe(&m.info)),
            None => "no model loaded: open-loop runs; the other strategies wait for a model on /reskill/model".into(),
        };
        me.log(LogLevel::Info, &msg);
        Ok(me)
    }

    fn log(&self, level: LogLevel, msg: &str) {
        ros::log(&self.node, Time::now(), level, msg);
    }

    /// Runs until `stop` is set (SIGINT or SIGTERM); a running episode is stopped first.
    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            self.serve();
            std::thread::sleep(Duration::from_millis(2));
        }
        if let Some(r) = &self.running {
            r.stop.store(true, Ordering::Relaxed);
        }
        self.log(LogLevel::Info, "stopping");
        Ok(())
    }

    fn serve(&mut self) {
        self.model.poll(&self.node);
        while let Some(arrival) = self.goals.next_goal(self.running.is_some()) {
            let Arrival::Accepted(info, goal) = arrival else {
                self.log(
                    LogLevel::Warn,
                    "task goal refused: a task is under way (cancel it first)",
                );
                continue;
            };
            match self.check(&goal) {
                Err(why) => {
                    self.log(LogLevel::Warn, &format!("task goal aborted: {why}"));
                    self.goals.end(info, GoalStatusEnum::Aborted, refusal(why));
                }
                Ok(strategy) => {
                    let stop = Arc::new(AtomicBool::new(false));
                    let mut goal = goal;
                    if goal.max_skills == 0 {
                        goal.max_skills =
                            self.model.current().map_or(self.default_max_skills, |m| {
                                m.model.state.config.evaluation.max_skills as u32
                            });
                    }
                    let job = Job {
                        goal,
                        strategy,
                        model: self.model.shared(),
                        stop: stop.clone(),
                    };
                    if self.jobs.send(job).is_err() {
                        self.goals.end(
                            info,
                            GoalStatusEnum::Aborted,
                            refusal("the executor's worker has stopped".into()),
                        );
                        continue;
                    }
                    self.goals.statuses(Some(&info));
                    self.running = Some(Running { info, stop });
                }
            }
        }
        let active = self.running.as_ref().map(|r| r.info.clone());
        if self.goals.serve(active.as_ref())
            && let Some(r) = &self.running
        {
            r.stop.store(true, Ordering::Relaxed);
        }
        while let Ok(report) = self.reports.try_recv() {
            match report {
                Report::Feedback(f) => {
                    if let Some(r) = &self.running {
                        self.goals.feedback(r.info.goal_id, *f);
                    }
                }
                Report::Log(level, msg) => self.log(level, &msg),
                Report::Done(status, result) => {
                    if let Some(r) = self.running.take() {
                        self.log(
                            LogLevel::Info,
                            &format!(
                                "task {}: {} ({} skills, {:.3} m)",
                                if result.success {
                                    "succeeded"
                                } else {
                                    "failed"
                                },
                                result.message,
                                result.skills.len(),
                                result.cost_m
                            ),
                        );
                        self.goals.end(r.info, status, result);
                    }
                }
            }
        }
    }

    /// The goal's strategy, or why the goal cannot run.
    fn check(&self, goal: &ExecuteTaskGoal) -> Result<Strategy, String> {
        let strategy: Strategy = goal.strategy.parse()?;
        if strategy != Strategy::OpenLoop && self.model.current().is_none() {
            return Err(format!(
                "no model is loaded, and {} judges beliefs by a model's preconditions (open-loop runs without one; train one with /reskill/train_recoveries)",
                strategy.name()
            ));
        }
        if goal.max_skills > MAX_SKILLS {
            return Err(format!(
                "max_skills {} is more than {MAX_SKILLS}",
                goal.max_skills
            ));
        }
        if goal.reset && goal.sigma.is_nan() {
            return Err("sigma is NaN".into());
        }
        if !goal.bag.is_empty() {
            check_bag(Path::new(&goal.bag))?;
        }
        Ok(strategy)
    }
}

/// Why a goal's bag cannot be written, if it cannot: the executor's working directory is not
/// its caller's, and a bag already there is not written over.
fn check_bag(bag: &Path) -> Result<(), String> {
    let b = bag.display();
    if !bag.is_absolute() {
        return Err(format!("bag {b}: not an absolute path"));
    }
    reskill::input::writable(bag).map_err(|e| format!("bag {b}: {e}"))?;
    if bag.exists() {
        return Err(format!(
            "bag {b}: the file exists already, and a bag is never written over"
        ));
    }
    match bag.parent() {
        Some(dir) if dir.is_dir() => Ok(()),
        _ => Err(format!("bag {b}: no such directory")),
    }
}

fn refusal(message: String) -> ExecuteTaskResult {
    ExecuteTaskResult {
        success: false,
        message,
        ..Default::default()
    }
}

/// The facts of an episode its bag's metadata keeps (rosbag2's `custom_data`), with the
/// estimator mode the executor waits for beliefs of (replay estimates in it).
fn facts(
    job: &Job,
    result: &ExecuteTaskResult,
    outcome: &str,
    estimator: &str,
) -> Vec<(String, String)> {
    let g = &job.goal;
    let mut facts = vec![
        ("reskill.strategy", job.strategy.name().to_string()),
        ("reskill.outcome", outcome.to_string()),
        ("reskill.success", result.success.to_string()),
        ("reskill.message", result.message.clone()),
        ("reskill.skills", json(&result.skills)),
        ("reskill.recoveries", json(&result.recoveries)),
        ("reskill.cost_m", format!("{:.4}", result.cost_m)),
        ("reskill.model_sha256", result.model_sha256.clone()),
        ("reskill.estimator", estimator.to_string()),
    ];
    if g.reset {
        facts.extend([
            ("reskill.seed", g.seed.to_string()),
            ("reskill.episode", g.episode.to_string()),
            ("reskill.handle", g.handle.clone()),
            ("reskill.sigma", g.sigma.to_string()),
        ]);
    }
    facts.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
}

/// A skill's event fields: its kind, the failure mode it recovers from and the precondition it
/// aims at (-1: none).
pub fn event_of(choice: &Choice) -> (&'static str, i32, i32) {
    match choice {
        Choice::Recovery { mode, target, .. } => {
            (SkillEvent::KIND_RECOVERY, *mode as i32, *target as i32)
        }
        Choice::RecoverToPrev(j) => (SkillEvent::KIND_RECOVERY, -1, *j as i32),
        Choice::RecoverToStart => (SkillEvent::KIND_RECOVERY, -1, 0),
        Choice::Nominal(_) | Choice::Retry(_) | Choice::Stop(_) => {
            (SkillEvent::KIND_NOMINAL, -1, -1)
        }
    }
}

/// A list as a JSON array: skill names have commas in them.
fn json(list: &[String]) -> String {
    serde_json::to_string(list).unwrap_or_default()
}

/// Why an episode ended early.
enum Halt {
    Canceled,
    Failed(String),
}

impl From<RobotError> for Halt {
    fn from(e: RobotError) -> Self {
        match e {
            RobotError::Stopped => Halt::Canceled,
            e => Halt::Failed(e.to_string()),
        }
    }
}

/// The arm and the judgements, owned by the worker thread.
struct Arm {
    task: Task,
    robot: FrankaRobot,
    beliefs: Subscription<Belief>,
    symbolic: Subscription<SymbolicState>,
    failure_modes: Subscription<FailureMode>,
    events: Publisher<SkillEvent>,
    reset: Client<ResetEpisodeRequest, ResetEpisodeResponse>,
    protocol: bool,
    max_observations: u64,
    timeout: Duration,
    /// The recorder of goals' bags, from the first goal with one.
    bags: Option<EpisodeBags>,
}

/// A judged belief: the belief, the monitor's symbolic state and, on a failure, the mode.
struct Judged {
    belief: Belief,
    symbolic: Option<SymbolicState>,
    mode: Option<FailureMode>,
}

impl Arm {
    fn new(node: &mut Node, values: &Values, task: Task) -> anyhow::Result<Self> {
        let names = Names {
            arm_id: values.string("arm_id"),
            joint_states: values.string("joint_states_topic"),
            current_pose: values.string("current_pose_topic"),
            equilibrium_pose: values.string("equilibrium_pose_topic"),
            gripper: values.string("gripper_namespace"),
        };
        let robot = FrankaRobot::new(node, &names)?;
        let qos = ros::reliable(1000);
        let beliefs = subscribe(
            node,
            &values.string("belief_topic"),
            Belief::type_name(),
            qos.clone(),
        )?;
        let symbolic = subscribe(
            node,
            &values.string("symbolic_state_topic"),
            SymbolicState::type_name(),
            qos.clone(),
        )?;
        let failure_modes = subscribe(
            node,
            &values.string("failure_mode_topic"),
            FailureMode::type_name(),
            qos,
        )?;
        let events = advertise(
            node,
            &values.string("skill_events_topic"),
            SkillEvent::type_name(),
            ros::reliable(100),
        )?;
        let reset = node
            .create_client(
                ServiceMapping::Enhanced,
                &ros::name(&values.string("reset_service"))?,
                &ResetEpisode::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("reset client: {e:?}"))?;
        Ok(Arm {
            task,
            robot,
            beliefs,
            symbolic,
            failure_modes,
            events,
            reset,
            protocol: values.string("estimator") == "protocol",
            max_observations: values.integer("protocol_max_observations") as u64,
            timeout: Duration::from_secs_f64(values.double("judgement_timeout")),
            bags: None,
        })
    }

    fn serve(mut self, jobs: Receiver<Job>, reports: Sender<Report>) {
        while let Ok(job) = jobs.recv() {
            let (status, result) = self.episode(&job, &reports);
            if reports.send(Report::Done(status, result)).is_err() {
                return;
            }
        }
    }

    fn episode(
        &mut self,
        job: &Job,
        reports: &Sender<Report>,
    ) -> (GoalStatusEnum, ExecuteTaskResult) {
        let mut result = ExecuteTaskResult {
            model_sha256: job
                .model
                .as_ref()
                .map_or(String::new(), |m| m.info.sha256.clone()),
            ..Default::default()
        };
        let outcome = self.run(job, reports, &mut result);
        result.cost_m = self.robot.path_length();
        let (status, outcome) = match outcome {
            Ok(message) => {
                result.message = message;
                let outcome = if result.success {
                    "door open"
                } else {
                    "door shut"
                };
                (GoalStatusEnum::Succeeded, outcome)
            }
            Err(Halt::Canceled) => {
                self.robot.hold();
                result.message = "canceled: the arm holds where it was".into();
                (GoalStatusEnum::Canceled, "canceled")
            }
            Err(Halt::Failed(why)) => {
                self.robot.hold();
                let _ = reports.send(Report::Log(LogLevel::Error, format!("task aborted: {why}")));
                result.message = why;
                (GoalStatusEnum::Aborted, "aborted")
            }
        };
        if let Some(bags) = self.bags.as_ref().filter(|_| !job.goal.bag.is_empty()) {
            let estimator = if self.protocol { "protocol" } else { "kalman" };
            let facts = facts(job, &result, outcome, estimator);
            match bags.finish(facts) {
                Ok(wrote) => result.message += &format!("; {wrote}"),
                Err(why) if status == GoalStatusEnum::Succeeded => {
                    result.message += &format!("; {why}");
                    return (GoalStatusEnum::Aborted, result);
                }
                Err(_) => {}
            }
        }
        (status, result)
    }

    /// The episode; its end's message, with the result filled in as it goes.
    fn run(
        &mut self,
        job: &Job,
        reports: &Sender<Report>,
        result: &mut ExecuteTaskResult,
    ) -> Result<String, Halt> {
        let goal = &job.goal;
        let values = match &job.model {
            Some(m) => Some(
                m.model
                    .state
                    .graph
                    .value_iteration()
                    .map_err(|e| Halt::Failed(format!("the model's skill graph: {e}")))?,
            ),
            None => None,
        };
        let model = job
            .model
            .as_ref()
            .map(|m| &m.model.state)
            .zip(values.as_ref());
        let mut policy = Policy::new(job.strategy, model, self.task.skills.nominal.len())
            .map_err(Halt::Failed)?;
        let mut rng = episode_rng(goal.seed ^ EXECUTOR_STREAM, goal.episode);
        // The bag starts before the reset: the observations the estimator takes for the task's
        // first belief may come before the task's start event does.
        if !goal.bag.is_empty() {
            self.bags
                .get_or_insert_with(EpisodeBags::spawn)
                .start(goal.bag.clone().into())
                .map_err(Halt::Failed)?;
        }
        if goal.reset {
            self.reset_episode(goal)?;
        } else {
            self.robot.connect(self.timeout).map_err(|e| {
                Halt::Failed(format!("{e}: is the arm (reskill_sim or franka_ros2) up?"))
            })?;
        }
        self.robot.hold();
        self.drain_judgements();
        self.event(SkillEvent::KIND_TASK, job.strategy.name(), true, -1, -1, "");
        let mut actions = 0u32;
        let mut open_loop_belief = None;
        let message = loop {
            let judged = self.judged(actions, job, model.is_some())?;
            let state = WorldState(judged.belief.state);
            if state.hinge_angle() >= self.task.scene.door.success_angle {
                result.success = true;
                break "the door is open".to_string();
            }
            if actions >= goal.max_skills {
                break format!("the door is shut after {actions} skills, the most allowed");
            }
            let belief = match (job.strategy, &open_loop_belief) {
                (Strategy::OpenLoop, Some(b)) => *b,
                _ => self.task.belief(state),
            };
            if job.strategy == Strategy::OpenLoop {
                open_loop_belief = Some(belief);
            }
            let applicable = judged
                .symbolic
                .as_ref()
                .and_then(|s| usize::try_from(s.applicable_skill).ok());
            let mode = judged.mode.as_ref();
            let choice = policy
                .next(&state, applicable, || {
                    mode.map_or(0, |m| m.mode.max(0) as usize)
                })
                .map_err(|e| Halt::Failed(format!("the model's skill graph: {e}")))?;
            let name = choice.skill_name(&self.task);
            let _ = reports.send(Report::Feedback(Box::new(ExecuteTaskFeedback {
                skill: name.clone(),
                reason: policy.reason(&choice, &self.task),
                symbolic_state: judged.symbolic.clone().unwrap_or_default(),
                failure_mode: mode.map_or(-1, |m| m.mode),
                posterior: mode.map_or(vec![], |m| m.posterior.clone()),
            })));
            let (kind, mode_id, target) = match &choice {
                Choice::Stop(why) => break why.clone(),
                Choice::Recovery { mode, target, .. } => {
                    result.recoveries.push(format!("({mode}, {target})"));
                    event_of(&choice)
                }
                _ => event_of(&choice),
            };
            self.event(kind, &name, true, mode_id, target, "");
            result.skills.push(name.clone());
            let mut arm = Stoppable {
                robot: &mut self.robot,
                stop: &job.stop,
            };
            let ran = policy.run(&choice, &self.task, &mut arm, &belief, &mut rng);
            self.event(
                kind,
                &name,
                false,
                mode_id,
                target,
                if ran.is_ok() { "ran" } else { "stopped" },
            );
            ran?;
            actions += 1;
        };
        self.event(
            SkillEvent::KIND_TASK,
            job.strategy.name(),
            false,
            -1,
            -1,
            if result.success {
                "door open"
            } else {
                "door shut"
            },
        );
        Ok(message)
    }

    /// Starts the goal's sim episode and waits for the arm's state from its start.
    fn reset_episode(&mut self, goal: &ExecuteTaskGoal) -> Result<(), Halt> {
        let request = ResetEpisodeRequest {
            seed: goal.seed,
            episode: goal.episode,
            handle: goal.handle.clone(),
            sigma: goal.sigma,
        };
        let start = crate::episodes::reset(&self.reset, request, self.timeout)
            .map_err(|e| Halt::Failed(e.to_string()))?;
        self.robot.wait_for_state(start).map_err(Halt::from)
    }

    fn event(&self, kind: &str, skill: &str, start: bool, mode: i32, target: i32, outcome: &str) {
        let _ = self.events.publish(SkillEvent {
            header: Header {
                stamp: ros::stamp(self.robot.now_ns()),
                frame_id: String::new(),
            },
            kind: kind.into(),
            skill: skill.into(),
            start,
            failure_mode: mode,
            target,
            outcome: outcome.into(),
        });
    }

    /// Drops judgements of an earlier episode.
    fn drain_judgements(&mut self) {
        while let Ok(Some(_)) = self.beliefs.take() {}
        while let Ok(Some(_)) = self.symbolic.take() {}
        while let Ok(Some(_)) = self.failure_modes.take() {}
    }

    /// The first belief after `actions` robot actions that the protocol decides on, judged by
    /// the monitor (when `judge`) and, on a failure, the classifier, with the job's model. The
    /// arm holds its target while they come.
    fn judged(&mut self, actions: u32, job: &Job, judge: bool) -> Result<Judged, Halt> {
        let after = self.robot.now_ns();
        let needed = if self.protocol {
            4u64.saturating_pow(actions).min(self.max_observations)
        } else {
            1
        };
        let sha = job.model.as_ref().map(|m| m.info.sha256.as_str());
        let deadline = Instant::now() + self.timeout;
        let mut belief: Option<Belief> = None;
        let mut symbolic: Option<SymbolicState> = None;
        let mut waiting = "belief";
        while Instant::now() < deadline {
            if job.stop.load(Ordering::Relaxed) {
                return Err(Halt::Canceled);
            }
            while belief.is_none()
                && let Ok(Some((b, _))) = self.beliefs.take()
            {
                if b.actions == actions
                    && u64::from(b.observations) >= needed
                    && b.header.stamp.to_nanos() >= after
                {
                    if let Err(why) = crate::monitor::finite_state(&b.state) {
                        return Err(Halt::Failed(format!("belief refused: {why}")));
                    }
                    if !judge {
                        return Ok(Judged {
                            belief: b,
                            symbolic: None,
                            mode: None,
                        });
                    }
                    belief = Some(b);
                    waiting = "symbolic state";
                }
            }
            if let Some(b) = &belief {
                let stamp = b.header.stamp.to_nanos();
                while symbolic.is_none()
                    && let Ok(Some((s, _))) = self.symbolic.take()
                {
                    if s.header.stamp.to_nanos() == stamp && Some(s.model_sha256.as_str()) == sha {
                        if !s.failure {
                            return Ok(Judged {
                                belief: b.clone(),
                                symbolic: Some(s),
                                mode: None,
                            });
                        }
                        symbolic = Some(s);
                        waiting = "failure mode";
                    }
                }
                if symbolic.is_some() {
                    while let Ok(Some((m, _))) = self.failure_modes.take() {
                        if m.header.stamp.to_nanos() == stamp
                            && Some(m.model_sha256.as_str()) == sha
                        {
                            return Ok(Judged {
                                belief: b.clone(),
                                symbolic,
                                mode: Some(m),
                            });
                        }
                    }
                }
            }
            Stoppable {
                robot: &mut self.robot,
                stop: &job.stop,
            }
            .advance(HOLD_STEP)?;
        }
        let from = match waiting {
            "belief" => "reskill_state_estimator",
            "symbolic state" => "reskill_precondition_monitor (with the same model)",
            _ => "reskill_failure_classifier (with the same model)",
        };
        Err(Halt::Failed(format!(
            "no {waiting} after {actions} actions within {:?}: is {from} running?",
            self.timeout
        )))
    }
}

/// The arm as the skills see it, stopping where it is when the goal is canceled.
struct Stoppable<'a> {
    robot: &'a mut FrankaRobot,
    stop: &'a AtomicBool,
}

impl Robot for Stoppable<'_> {
    type Error = RobotError;

    fn tcp_pose(&self) -> nalgebra::Isometry3<f64> {
        self.robot.tcp_pose()
    }

    fn joints(&self) -> Joints {
        self.robot.joints()
    }

    fn gripper_width(&self) -> f64 {
        self.robot.gripper_width()
    }

    fn set_tcp_target(&mut self, target: nalgebra::Isometry3<f64>) {
        if !self.stop.load(Ordering::Relaxed) {
            self.robot.set_tcp_target(target);
        }
    }

    fn gripper_move(&mut self, width: f64, speed: f64) {
        if !self.stop.load(Ordering::Relaxed) {
            self.robot.gripper_move(width, speed);
        }
    }

    fn gripper_grasp(&mut self, width: f64, speed: f64, force: f64) {
        if !self.stop.load(Ordering::Relaxed) {
            self.robot.gripper_grasp(width, speed, force);
        }
    }

    fn advance(&mut self, duration: f64) -> Result<(), RobotError> {
        if self.stop.load(Ordering::Relaxed) {
            return Err(RobotError::Stopped);
        }
        self.robot.advance(duration)
    }

    fn time(&self) -> f64 {
        self.robot.time()
    }
}
