//! `reskill_skill_executor`: the `/reskill/execute_task` action. It opens the door with a
//! strategy as the in-process evaluation does (`reskill::results::policy`), on the node set's
//! judgements: each decision waits for the state estimator's belief after the last skill (in
//! `protocol` mode, one that averages 4^actions observations, so sigma halves after every
//! action as the protocol has it), the precondition monitor's symbolic state of that belief
//! and, on a failure, the failure classifier's mode. It runs the skills on the arm through the
//! `Robot` trait over franka_ros2's names ([`FrankaRobot`]), logs each skill's start and end on
//! `/reskill/skill_events`, gives feedback per skill and follows `/reskill/model`. With
//! `command_lead`, for a lockstep sim only, the targets go ahead of the arm's state where no
//! decision waits on it.
//!
//! The episode runs on a worker thread that owns the arm and the judgement topics; the node's
//! loop serves the action (cancel, results) and the model. Cancel stops the arm where it is:
//! the next control step holds the measured pose instead of the skill's next target. Before its
//! first task the executor checks the cell (`preflight`) and homes the gripper.
//!
//! With `dry_run` (`--dry-run`) a goal is planned instead (`plan`): the strategy's choice on the
//! belief now and the nominal skills after it, published as paths; nothing is sent to the arm.

mod arm;
mod plan;
mod preflight;

use arm::Arm;
pub mod episodes;

use crate::ros;
use crate::ros::action::{Arrival, Goals};
use crate::ros::model_watch::Loaded;
use crate::ros::params::{self, Declared, Get, Values};
use crate::ros::shell::Shell;
use reskill::results::policy::{Choice, Strategy};
use reskill_msgs::reskill_msgs::{
    ExecuteTask, ExecuteTaskFeedback, ExecuteTaskGoal, ExecuteTaskResult, SkillEvent,
};
use ros2_client::ParameterValue;
use ros2_client::action::{GoalInfo, GoalStatusEnum};
use ros2_client::ros2::LogLevel;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Duration;

pub const NODE: &str = "reskill_skill_executor";

/// Keeps the executor's recover-to-prev draws apart from the sim's streams.
const EXECUTOR_STREAM: u64 = 0x6578_6563_0000_0000;

/// How long the arm holds while a judgement is awaited, per wait (s of robot time).
const HOLD_STEP: f64 = 0.02;

/// How long after its belief's stamp (s of robot time) a decision is taken, and how far the arm
/// runs past an instant whose belief could be the one decided on before that belief is heard:
/// the estimator's reorder window and the monitor's and classifier's hops fit in it on an idle
/// machine.
const JUDGEMENT_LAG: f64 = 0.04;

/// How long (wall time) a judgement stream that has stalled is waited on before the arm holds
/// on in robot time regardless.
const JUDGEMENT_STALL: Duration = Duration::from_millis(250);

/// Skills per episode at most, whatever a goal asks.
const MAX_SKILLS: u32 = 100;

pub fn declared() -> Vec<Declared> {
    use ParameterValue::{Boolean, Double, DoubleArray, Integer};
    let limits = crate::franka::Limits::default();
    let point = |v: nalgebra::Vector3<f64>| DoubleArray(vec![v.x, v.y, v.z]);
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
        // Empty (a real arm, `reskill launch --no-sim`): no sim to reset, so no client of one.
        Declared {
            name: "reset_service",
            default: ParameterValue::String("/reskill/sim/reset".into()),
            check: params::optional_name,
        },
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
        params::ros_name("handle_pose_topic", "/reskill/perception/handle_pose"),
        Declared {
            name: "max_speed",
            default: Double(limits.max_speed),
            check: params::positive,
        },
        Declared {
            name: "max_angular_speed",
            default: Double(limits.max_angular_speed),
            check: params::positive,
        },
        Declared {
            name: "workspace_min",
            default: point(limits.workspace_min),
            check: params::point,
        },
        Declared {
            name: "workspace_max",
            default: point(limits.workspace_max),
            check: params::point,
        },
        Declared {
            name: "state_timeout",
            default: Double(limits.state_timeout.as_secs_f64()),
            check: params::positive,
        },
        Declared {
            name: "grasp_epsilon",
            default: Double(crate::franka::GRASP_EPSILON),
            check: params::positive,
        },
        Declared {
            name: "home_gripper",
            default: Boolean(true),
            check: params::any,
        },
        // Half the skills' 50 Hz control rate: slower, control steps merge as they wait on state.
        Declared {
            name: "min_state_rate",
            default: Double(25.0),
            check: params::positive,
        },
        Declared {
            name: "min_gripper_rate",
            default: Double(10.0),
            check: params::positive,
        },
        // reskill_sim in lockstep keeps a pose stamped ahead until its stamp, so the skills'
        // targets may go this far (s of robot time) ahead of the arm's state; a real arm applies
        // each on arrival, so 0 there.
        Declared {
            name: "command_lead",
            default: Double(0.0),
            check: |v| match v {
                ParameterValue::Double(x) if (0.0..=1.0).contains(x) => Ok(()),
                _ => Err("must be 0 to 1 s (reskill_sim keeps a pose at most 1 s ahead)".into()),
            },
        },
        // A dry run plans each goal's skills and publishes them as paths; the arm and the
        // gripper are sent nothing.
        Declared {
            name: "dry_run",
            default: Boolean(false),
            check: params::any,
        },
        params::ros_name("planned_path_topic", "/reskill/planned_path"),
        params::ros_name("markers_topic", "/reskill/markers/waypoints"),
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
    shell: Shell,
    /// Where the equilibrium pose goes: a controller must subscribe to it.
    equilibrium_topic: String,
    /// Whether goals may reset a sim episode (a reset service is named).
    resettable: bool,
    /// Goals are planned, not run (`dry_run`).
    dry_run: bool,
    goals: Goals<ExecuteTask>,
    jobs: Sender<Job>,
    reports: Receiver<Report>,
    running: Option<Running>,
    default_max_skills: u32,
}

impl ExecutorNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let task = params::task(&values, &values.string("handle"))?;
        let mut shell = Shell::new(NODE, &values)?;
        let goals = Goals::new(&mut shell.node, &values.string("action"))?;
        let arm = Arm::new(&mut shell.node, shell.context.clone(), &values, task)?;
        ros::spin(&mut shell.node)?;
        let (jobs, job_rx) = channel();
        let (report_tx, reports) = channel();
        std::thread::spawn(move || arm.serve(job_rx, report_tx));
        let me = ExecutorNode {
            shell,
            goals,
            jobs,
            reports,
            running: None,
            default_max_skills: values.integer("max_skills") as u32,
            equilibrium_topic: values.string("equilibrium_pose_topic"),
            resettable: !values.string("reset_service").is_empty(),
            dry_run: values.boolean("dry_run"),
        };
        me.shell.say_model(
            "executing",
            "no model loaded: open-loop runs; the other strategies wait for a model on /reskill/model",
        );
        Ok(me)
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
        self.shell.log(LogLevel::Info, "stopping");
        Ok(())
    }

    fn serve(&mut self) {
        self.shell.follow_model();
        while let Some(arrival) = self.goals.next_goal(self.running.is_some()) {
            let Arrival::Accepted(info, goal) = arrival else {
                self.shell.log(
                    LogLevel::Warn,
                    "task goal refused: a task is under way (cancel it first)",
                );
                continue;
            };
            match self.check(&goal) {
                Err(why) => {
                    self.shell
                        .log(LogLevel::Warn, &format!("task goal aborted: {why}"));
                    self.goals.end(info, GoalStatusEnum::Aborted, refusal(why));
                }
                Ok(strategy) => {
                    let stop = Arc::new(AtomicBool::new(false));
                    let mut goal = goal;
                    if goal.max_skills == 0 {
                        goal.max_skills = self
                            .shell
                            .model
                            .current()
                            .map_or(self.default_max_skills, |m| {
                                m.model.state.config.evaluation.max_skills as u32
                            });
                    }
                    let job = Job {
                        goal,
                        strategy,
                        model: self.shell.model.shared(),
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
                Report::Log(level, msg) => self.shell.log(level, &msg),
                Report::Done(status, result) => {
                    if let Some(r) = self.running.take() {
                        self.shell.log(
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
        if strategy != Strategy::OpenLoop && self.shell.model.current().is_none() {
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
        if goal.reset && !self.resettable {
            return Err(
                "reset: this executor has no sim to reset (reset_service is empty, as on a real arm): send goals with reset false".into(),
            );
        }
        if goal.reset && goal.sigma.is_nan() {
            return Err("sigma is NaN".into());
        }
        if !goal.bag.is_empty() {
            if self.dry_run {
                return Err("bag: a dry run runs no episode to record".into());
            }
            check_bag(Path::new(&goal.bag))?;
        }
        if !self.dry_run && self.shell.node.subscription_count(&self.equilibrium_topic) == 0 {
            return Err(format!(
                "pre-flight: no controller subscribes to {}, so the arm would not follow the skills (is the Cartesian impedance controller loaded and active?)",
                self.equilibrium_topic
            ));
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
