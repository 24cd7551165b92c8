//! `reskill_recovery_trainer`: `reskill train` behind the `/reskill/train_recoveries` action.
//! Training runs on a worker thread (its rollouts on rayon's pool) while the node keeps
//! serving: feedback after every REPS query, cancel between queries (the checkpoint keeps every
//! completed one, and a later goal with `resume` continues it), `/reskill/load_model`,
//! `/reskill/draw_skill_graph` (a model's skill graph as SVG or DOT, as `reskill report --graph`
//! draws it) and `/reskill/model` (latched) announcing the current model to the other nodes.

use crate::ros;
use crate::ros::action::{Arrival, Goals};
use crate::ros::model_watch;
use crate::ros::params::{self, Declared, Get, Values};
use reskill::farm::{Local, TaskFiles};
use reskill::method::train::{self, RoundLog, TrainConfig, TrainError};
use reskill::results::graph_picture;
use reskill::robot::task::Task;
use reskill_msgs::reskill_msgs::{
    DrawSkillGraph, DrawSkillGraphRequest, DrawSkillGraphResponse, LoadModel, LoadModelRequest,
    LoadModelResponse, ModelInfo, TrainRecoveries, TrainRecoveriesFeedback, TrainRecoveriesGoal,
    TrainRecoveriesResult, TrainingProgress,
};
use reskill_msgs::std_msgs::Header;
use reskill_msgs::{RosService, RosType};
use ros2_client::action::{GoalInfo, GoalStatusEnum};
use ros2_client::builtin_interfaces::Time;
use ros2_client::ros2::LogLevel;
use ros2_client::{Node, Publisher, Server, ServiceMapping};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

pub const NODE: &str = "reskill_recovery_trainer";

pub fn declared() -> Vec<Declared> {
    vec![
        params::text("model", ""),
        params::text("scene", ""),
        params::text("skills", ""),
        // A Ray cluster's address (host:port of its head): training's rollouts run there,
        // through the reskill Python package's driver. Empty: on this machine.
        params::text("ray", ""),
        params::ros_name("action", "/reskill/train_recoveries"),
        params::ros_name("load_model_service", "/reskill/load_model"),
        params::ros_name("draw_graph_service", "/reskill/draw_skill_graph"),
        params::ros_name("model_topic", "/reskill/model"),
        params::ros_name("progress_topic", "/reskill/training_progress"),
    ]
}

/// What the worker thread reports.
enum Report {
    Query(RoundLog, usize),
    /// The model file is written; its announcement reads it back.
    Done(Result<(), TrainError>),
}

/// The training goal being worked on.
struct Running {
    info: GoalInfo,
    out: PathBuf,
    profile: String,
    stop: Arc<AtomicBool>,
    reports: Receiver<Report>,
}

/// A refused goal's reason.
type Refusal = String;

/// The training configuration and output a goal asks for, checked.
fn configure(goal: &TrainRecoveriesGoal) -> Result<(TrainConfig, PathBuf, String), Refusal> {
    let profile = if goal.profile.is_empty() {
        TrainConfig::default_file()
    } else {
        PathBuf::from(&goal.profile)
    };
    let mut cfg = TrainConfig::load(&profile).map_err(|e| e.to_string())?;
    if !goal.allocator.is_empty() {
        cfg.allocation.allocator = goal
            .allocator
            .parse()
            .map_err(|e: String| format!("allocator: {e}"))?;
    }
    if goal.budget > 0 {
        cfg.allocation.budget = goal.budget as usize;
    }
    if goal.seed >= 0 {
        cfg.seed = goal.seed as u64;
    }
    cfg.validate(&profile).map_err(|e| e.to_string())?;
    if goal.out.is_empty() {
        return Err("out: the model file to write is required".into());
    }
    let out = std::path::absolute(&goal.out).map_err(|e| format!("out {}: {e}", goal.out))?;
    match out.parent() {
        Some(dir) if dir.is_dir() => {}
        _ => return Err(format!("out {}: its folder does not exist", out.display())),
    }
    reskill::method::train::checkpoint::writable(&out).map_err(|e| format!("out: {e}"))?;
    reskill::method::train::checkpoint::writable(&train::checkpoint_path(&out))
        .map_err(|e| format!("out: {e}"))?;
    Ok((cfg, out, profile.display().to_string()))
}

/// What `/reskill/model` says of a model file.
fn model_info(path: &Path, profile: &str) -> Result<ModelInfo, String> {
    model_watch::load(path, profile, "").map(|l| l.info)
}

pub struct TrainerNode {
    node: Node,
    task: Task,
    /// The cluster to train on and the task's files it is sent, when training leaves this machine.
    ray: Option<(String, TaskFiles)>,
    goals: Goals<TrainRecoveries>,
    load: Server<LoadModelRequest, LoadModelResponse>,
    draw: Server<DrawSkillGraphRequest, DrawSkillGraphResponse>,
    model: Publisher<ModelInfo>,
    progress: Publisher<TrainingProgress>,
    current: ModelInfo,
    running: Option<Running>,
}

impl TrainerNode {
    pub fn new(values: Values) -> anyhow::Result<Self> {
        let files = params::task_files(&values, "")?;
        let task = files.task()?;
        let ray = match values.string("ray") {
            a if a.is_empty() => None,
            a => Some((a, files)),
        };
        let context = ros::context()?;
        let mut node = ros::node(&context, NODE, &values, model_watch::read_at_start)?;
        let goals = Goals::new(&mut node, &values.string("action"))?;
        let load = node
            .create_server(
                ServiceMapping::Enhanced,
                &ros::name(&values.string("load_model_service"))?,
                &LoadModel::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("load_model service: {e:?}"))?;
        let draw = node
            .create_server(
                ServiceMapping::Enhanced,
                &ros::name(&values.string("draw_graph_service"))?,
                &DrawSkillGraph::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("draw_skill_graph service: {e:?}"))?;
        let topic = |node: &mut Node, n: &str, ty, qos| {
            node.create_topic(&ros::name(&values.string(n))?, ty, &qos)
                .map_err(|e| anyhow::anyhow!("topic {n}: {e:?}"))
        };
        let mt = topic(
            &mut node,
            "model_topic",
            ModelInfo::type_name(),
            ros::latched(),
        )?;
        let model = node
            .create_publisher(&mt, Some(ros::latched()))
            .map_err(|e| anyhow::anyhow!("model publisher: {e:?}"))?;
        let pt = topic(
            &mut node,
            "progress_topic",
            TrainingProgress::type_name(),
            ros::reliable(100),
        )?;
        let progress = node
            .create_publisher(&pt, None)
            .map_err(|e| anyhow::anyhow!("progress publisher: {e:?}"))?;
        ros::spin(&mut node)?;
        let mut me = TrainerNode {
            node,
            task,
            ray,
            goals,
            load,
            draw,
            model,
            progress,
            current: ModelInfo::default(),
            running: None,
        };
        match values.string("model") {
            m if m.is_empty() => me.log(LogLevel::Info, "no model loaded: train one with /reskill/train_recoveries or load one with /reskill/load_model"),
            m => {
                let answer = me.load_model(&m);
                anyhow::ensure!(answer.success, "model {m}: {}", answer.message);
            }
        }
        Ok(me)
    }

    fn log(&self, level: LogLevel, msg: &str) {
        ros::log(&self.node, Time::now(), level, msg);
    }

    /// Makes `path` the current model and announces it; a file that does not load leaves the
    /// current model as it was.
    fn load_model(&mut self, path: &str) -> LoadModelResponse {
        let path = std::path::absolute(path).unwrap_or_else(|_| PathBuf::from(path));
        match model_info(&path, "") {
            Ok(info) => {
                self.announce(info);
                LoadModelResponse {
                    success: true,
                    message: String::new(),
                    model: self.current.clone(),
                }
            }
            Err(why) => {
                self.log(
                    LogLevel::Warn,
                    &format!("model refused, keeping the current one: {why}"),
                );
                LoadModelResponse {
                    success: false,
                    message: why,
                    model: self.current.clone(),
                }
            }
        }
    }

    /// The skill graph of the request's model (the current one when it names none), drawn.
    fn draw_graph(&self, req: &DrawSkillGraphRequest) -> Result<String, String> {
        let path = match req.model.as_str() {
            "" if self.current.path.is_empty() => {
                return Err("no model loaded: name one, or train or load one first".into());
            }
            "" => PathBuf::from(&self.current.path),
            m => PathBuf::from(m),
        };
        let loaded = model_watch::load(&path, "", "")?;
        let state = &loaded.model.state;
        let values = state
            .graph
            .value_iteration()
            .map_err(|e| format!("{}: its skill graph: {e}", path.display()))?;
        match req.format.as_str() {
            "svg" => Ok(graph_picture::svg(state, &values)),
            "dot" => Ok(graph_picture::dot(state, &values)),
            other => Err(format!("format {other:?}: it is svg or dot")),
        }
    }

    fn announce(&mut self, info: ModelInfo) {
        self.log(
            LogLevel::Info,
            &format!(
                "current model {} (VoF {:.3}, {} failure modes)",
                info.path, info.vof, info.failure_modes
            ),
        );
        let _ = self.model.publish(info.clone());
        self.current = info;
    }

    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !stop.load(Ordering::Relaxed) {
            self.serve();
            std::thread::sleep(Duration::from_millis(5));
        }
        if let Some(r) = &self.running {
            // The checkpoint after the last completed query stays for a resume.
            r.stop.store(true, Ordering::Relaxed);
        }
        Ok(())
    }

    fn serve(&mut self) {
        while let Ok(Some((id, req))) = self.load.receive_request() {
            let answer = self.load_model(&req.path);
            let _ = self.load.send_response(id, answer);
        }
        while let Ok(Some((id, req))) = self.draw.receive_request() {
            let answer = match self.draw_graph(&req) {
                Ok(graph) => DrawSkillGraphResponse {
                    success: true,
                    message: String::new(),
                    graph,
                },
                Err(message) => DrawSkillGraphResponse {
                    success: false,
                    message,
                    graph: String::new(),
                },
            };
            let _ = self.draw.send_response(id, answer);
        }
        while let Some(arrival) = self.goals.next_goal(self.running.is_some()) {
            let Arrival::Accepted(info, goal) = arrival else {
                self.log(
                    LogLevel::Warn,
                    "training goal refused: a training run is under way (cancel it first)",
                );
                continue;
            };
            match configure(&goal) {
                Err(why) => {
                    self.log(LogLevel::Warn, &format!("training goal aborted: {why}"));
                    self.end(info, GoalStatusEnum::Aborted, false, why);
                }
                Ok((cfg, out, profile)) => self.start(info, cfg, out, profile, goal.resume),
            }
        }
        let active = self.running.as_ref().map(|r| r.info.clone());
        if self.goals.serve(active.as_ref())
            && let Some(r) = &self.running
        {
            r.stop.store(true, Ordering::Relaxed);
        }
        self.collect();
    }

    fn start(
        &mut self,
        info: GoalInfo,
        cfg: TrainConfig,
        out: PathBuf,
        profile: String,
        resume: bool,
    ) {
        let (tx, reports) = channel();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let task = self.task.clone();
        let ray = self.ray.clone();
        let file = out.clone();
        let budget = cfg.allocation.budget;
        std::thread::spawn(move || {
            let mut on_round = |log: &RoundLog, _| {
                let _ = tx.send(Report::Query(log.clone(), budget));
                if flag.load(Ordering::Relaxed) {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            };
            let result = match ray {
                Some((address, files)) => {
                    reskill::ray::train(&address, files, &cfg, &file, resume, &mut on_round)
                }
                None => train::train(&Local, &task, &cfg, &file, resume, &mut on_round),
            };
            let _ = tx.send(Report::Done(result.map(|_| ())));
        });
        self.goals.statuses(Some(&info));
        self.log(
            LogLevel::Info,
            &match &self.ray {
                Some((address, _)) => {
                    format!(
                        "training {} with {profile} on Ray at {address}",
                        out.display()
                    )
                }
                None => format!("training {} with {profile}", out.display()),
            },
        );
        self.running = Some(Running {
            info,
            out,
            profile,
            stop,
            reports,
        });
    }

    /// Passes the worker's reports on: feedback per query, the result at the end.
    fn collect(&mut self) {
        let Some(r) = &self.running else { return };
        let mut done = None;
        while let Ok(report) = r.reports.try_recv() {
            match report {
                Report::Query(log, budget) => {
                    let p = TrainingProgress {
                        header: Header {
                            stamp: Time::now(),
                            frame_id: String::new(),
                        },
                        query: log.query as u32,
                        failure_mode: log.failure_mode as i32,
                        target: log.target as i32,
                        q_before: log.q_before,
                        q_after: log.q,
                        vof: log.vof,
                        budget_used: log.query as u32 + 1,
                        budget: budget as u32,
                    };
                    let _ = self.progress.publish(p.clone());
                    self.goals
                        .feedback(r.info.goal_id, TrainRecoveriesFeedback { progress: p });
                }
                Report::Done(result) => done = Some(result),
            }
        }
        let Some(result) = done else { return };
        let Some(r) = self.running.take() else { return };
        match result {
            Ok(_) => match model_info(&r.out, &r.profile) {
                Ok(info) => {
                    self.announce(info.clone());
                    self.goals.end(
                        r.info,
                        GoalStatusEnum::Succeeded,
                        TrainRecoveriesResult {
                            success: true,
                            message: format!("trained {}", info.path),
                            model: info,
                        },
                    );
                }
                Err(why) => self.end(r.info, GoalStatusEnum::Aborted, false, why),
            },
            Err(e @ TrainError::Stopped { .. }) => {
                self.end(r.info, GoalStatusEnum::Canceled, false, e.to_string())
            }
            Err(e) => {
                self.log(LogLevel::Error, &format!("training failed: {e}"));
                self.end(r.info, GoalStatusEnum::Aborted, false, e.to_string());
            }
        }
    }

    fn end(&mut self, info: GoalInfo, status: GoalStatusEnum, success: bool, message: String) {
        let model = self.current.clone();
        self.goals.end(
            info,
            status,
            TrainRecoveriesResult {
                success,
                message,
                model,
            },
        );
    }
}
