//! The executor's arm: the worker thread that owns the robot and the judgements (belief,
//! symbolic state, failure mode), and runs one goal's episode at a time on it, skill by skill,
//! as the strategy's policy chooses.

use super::plan::Planner;
use super::preflight::Preflight;
use super::{
    EXECUTOR_STREAM, HOLD_STEP, JUDGEMENT_LAG, JUDGEMENT_STALL, Job, Report, event_of, facts,
};
use crate::bag::episode::EpisodeBags;
use crate::franka::{FrankaRobot, GraspCheck, Limits, MinRates, Names};
use crate::markers;
use crate::ros;
use crate::ros::model_watch::{advertise, subscribe};
use crate::ros::params::{Get, Values};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use reskill::results::policy::{Choice, Policy, Strategy};
use reskill::robot::episode::episode_rng;
use reskill::robot::hardware::{Robot, RobotError};
use reskill::robot::kinematics::Joints;
use reskill::robot::task::Task;
use reskill::robot::world::WorldState;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::nav_msgs::Path;
use reskill_msgs::reskill_msgs::{
    Belief, ExecuteTaskFeedback, ExecuteTaskGoal, ExecuteTaskResult, FailureMode, ResetEpisode,
    ResetEpisodeRequest, ResetEpisodeResponse, SkillEvent, SymbolicState,
};
use reskill_msgs::std_msgs::Header;
use reskill_msgs::visualization_msgs::MarkerArray;
use reskill_msgs::{RosService, RosType};
use ros2_client::action::GoalStatusEnum;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::ros2::LogLevel;
use ros2_client::{Client, Node, Publisher, ServiceMapping, Subscription};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::time::{Duration, Instant};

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
pub(super) struct Arm {
    task: Task,
    robot: FrankaRobot,
    beliefs: Subscription<Belief>,
    symbolic: Subscription<SymbolicState>,
    failure_modes: Subscription<FailureMode>,
    /// Wakes a wait for judgements when one of the three arrives.
    judgements: Poll,
    judgement_events: Events,
    events: Publisher<SkillEvent>,
    /// The sim's reset, unless the arm is a real one.
    reset: Option<Client<ResetEpisodeRequest, ResetEpisodeResponse>>,
    protocol: bool,
    max_observations: u64,
    timeout: Duration,
    /// The recorder of goals' bags, from the first goal with one.
    bags: Option<EpisodeBags>,
    /// Until it passes: its subscription to the handle detector goes with it, so the
    /// detections stop coming here.
    preflight: Option<Preflight>,
    home_gripper: bool,
    /// The stamp of the running task's start event: the beliefs decided on name it.
    task_start: Time,
    /// A dry run's plans go here, and nothing to the arm.
    dry_run: Option<DryRun>,
    /// Each skill's waypoints, planned from where the arm is before it runs, for a viewer.
    waypoints: Publisher<MarkerArray>,
    limits: Limits,
    base_frame: String,
}

/// What a dry run needs: where the plans go, and the limits they are checked against.
struct DryRun {
    paths: Publisher<Path>,
    topic: String,
    limits: Limits,
    frame: String,
}

/// A judged belief: the belief, the monitor's symbolic state and, on a failure, the mode.
struct Judged {
    belief: Belief,
    symbolic: Option<SymbolicState>,
    mode: Option<FailureMode>,
}

impl Judged {
    /// What `policy` chooses on this judgement of `state`.
    fn choice(&self, policy: &mut Policy, state: &WorldState) -> Result<Choice, Halt> {
        let applicable = self
            .symbolic
            .as_ref()
            .and_then(|s| usize::try_from(s.applicable_skill).ok());
        let mode = self.mode.as_ref().map_or(0, |m| m.mode.max(0) as usize);
        policy
            .next(state, applicable, || mode)
            .map_err(|e| Halt::Failed(format!("the model's skill graph: {e}")))
    }

    /// The goal's feedback on `skill`, chosen for `reason` on this judgement.
    fn feedback(&self, skill: &str, reason: String) -> Box<ExecuteTaskFeedback> {
        let mode = self.mode.as_ref();
        Box::new(ExecuteTaskFeedback {
            skill: skill.to_string(),
            reason,
            symbolic_state: self.symbolic.clone().unwrap_or_default(),
            failure_mode: mode.map_or(-1, |m| m.mode),
            posterior: mode.map_or(vec![], |m| m.posterior.clone()),
        })
    }
}

impl Arm {
    pub(super) fn new(
        node: &mut Node,
        context: ros2_client::Context,
        values: &Values,
        task: Task,
    ) -> anyhow::Result<Self> {
        let names = Names {
            arm_id: values.string("arm_id"),
            joint_states: values.string("joint_states_topic"),
            current_pose: values.string("current_pose_topic"),
            equilibrium_pose: values.string("equilibrium_pose_topic"),
            gripper: values.string("gripper_namespace"),
        };
        let point = |name: &str| Vector3::from_column_slice(&values.doubles(name));
        let limits = Limits {
            max_speed: values.double("max_speed"),
            max_angular_speed: values.double("max_angular_speed"),
            workspace_min: point("workspace_min"),
            workspace_max: point("workspace_max"),
            state_timeout: Duration::from_secs_f64(values.double("state_timeout")),
        };
        anyhow::ensure!(
            (0..3).all(|k| limits.workspace_min[k] < limits.workspace_max[k]),
            "workspace_min {:?} must lie below workspace_max {:?} on every axis",
            limits.workspace_min.as_slice(),
            limits.workspace_max.as_slice()
        );
        let grasp = GraspCheck::handle(&task.handle, values.double("grasp_epsilon"));
        let dry_run = match values.boolean("dry_run") {
            false => None,
            true => {
                let topic = values.string("planned_path_topic");
                Some(DryRun {
                    paths: advertise(node, &topic, Path::type_name(), ros::reliable(100))?,
                    topic,
                    limits: limits.clone(),
                    frame: format!("{}_link0", names.arm_id),
                })
            }
        };
        let waypoints = advertise(
            node,
            &values.string("markers_topic"),
            MarkerArray::type_name(),
            ros::reliable(10),
        )?;
        let base_frame = format!("{}_link0", names.arm_id);
        let mut robot = FrankaRobot::new(node, &names, limits.clone(), grasp, dry_run.is_none())?;
        robot.set_lead(Duration::from_secs_f64(values.double("command_lead")));
        let rates = MinRates {
            arm: values.double("min_state_rate"),
            gripper: values.double("min_gripper_rate"),
        };
        let preflight = Preflight::new(
            node,
            context,
            names,
            values.string("handle_pose_topic"),
            rates,
        )?;
        let qos = ros::reliable(1000);
        let mut beliefs = subscribe(
            node,
            &values.string("belief_topic"),
            Belief::type_name(),
            qos.clone(),
        )?;
        let mut symbolic = subscribe(
            node,
            &values.string("symbolic_state_topic"),
            SymbolicState::type_name(),
            qos.clone(),
        )?;
        let mut failure_modes = subscribe(
            node,
            &values.string("failure_mode_topic"),
            FailureMode::type_name(),
            qos,
        )?;
        let judgements = Poll::new()?;
        let registry = judgements.registry();
        registry.register(&mut beliefs, Token(0), Interest::READABLE)?;
        registry.register(&mut symbolic, Token(1), Interest::READABLE)?;
        registry.register(&mut failure_modes, Token(2), Interest::READABLE)?;
        let events = advertise(
            node,
            &values.string("skill_events_topic"),
            SkillEvent::type_name(),
            ros::reliable(100),
        )?;
        let reset = match values.string("reset_service") {
            name if name.is_empty() => None,
            name => Some(
                node.create_client(
                    ServiceMapping::Enhanced,
                    &ros::name(&name)?,
                    &ResetEpisode::type_name(),
                    ros::reliable(10),
                    ros::reliable(10),
                )
                .map_err(|e| anyhow::anyhow!("reset client: {e:?}"))?,
            ),
        };
        Ok(Arm {
            task,
            robot,
            beliefs,
            symbolic,
            failure_modes,
            judgements,
            judgement_events: Events::with_capacity(8),
            events,
            reset,
            protocol: values.string("estimator") == "protocol",
            max_observations: values.integer("protocol_max_observations") as u64,
            timeout: Duration::from_secs_f64(values.double("judgement_timeout")),
            bags: None,
            preflight: Some(preflight),
            home_gripper: values.boolean("home_gripper"),
            task_start: Time::ZERO,
            dry_run,
            waypoints,
            limits,
            base_frame,
        })
    }

    pub(super) fn serve(mut self, jobs: Receiver<Job>, reports: Sender<Report>) {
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
        self.report_grasp(reports);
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
        let model = job.model.as_ref().map(|m| &m.model.state);
        let mut policy = Policy::new(job.strategy, model, self.task.skills.nominal.len())
            .map_err(Halt::Failed)?;
        let mut rng = episode_rng(goal.seed ^ EXECUTOR_STREAM, goal.episode);
        self.get_ready(reports)?;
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
        // A dry run's task starts too: the estimator's handle estimate then rests on this
        // episode's observations, not on whatever it last saw.
        self.task_start = self.event(SkillEvent::KIND_TASK, job.strategy.name(), true, -1, -1, "");
        if self.dry_run.is_some() {
            return self.plan(job, reports, result, &mut policy, &mut rng);
        }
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
            let choice = judged.choice(&mut policy, &state)?;
            let name = choice.skill_name(&self.task);
            let reason = policy.reason(&choice, &self.task);
            let _ = reports.send(Report::Feedback(judged.feedback(&name, reason)));
            let (kind, mode_id, target) = match &choice {
                Choice::Stop(why) => break why.clone(),
                Choice::Recovery { mode, target, .. } => {
                    result.recoveries.push(format!("({mode}, {target})"));
                    event_of(&choice)
                }
                _ => event_of(&choice),
            };
            self.draw_waypoints(&choice, &name, &policy, &belief, &rng);
            self.event(kind, &name, true, mode_id, target, "");
            result.skills.push(name.clone());
            let mut arm = Stoppable {
                robot: &mut self.robot,
                stop: &job.stop,
            };
            let ran = policy
                .run(&choice, &self.task, &mut arm, &belief, &mut rng)
                .and_then(|()| self.robot.catch_up());
            self.event(
                kind,
                &name,
                false,
                mode_id,
                target,
                if ran.is_ok() { "ran" } else { "stopped" },
            );
            self.report_grasp(reports);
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

    /// Publishes the waypoints `choice` will take the arm through: planned on a copy of the
    /// episode's random stream, so the run draws what it would have drawn.
    fn draw_waypoints(
        &self,
        choice: &Choice,
        name: &str,
        policy: &Policy,
        belief: &reskill::robot::task::Belief,
        rng: &ChaCha8Rng,
    ) {
        let mut planner = Planner::new(
            &self.limits,
            self.robot.tcp_pose(),
            self.robot.joints(),
            self.robot.gripper_width(),
        );
        let Ok(()) = policy.run(choice, &self.task, &mut planner, belief, &mut rng.clone());
        let (path, waypoints) = planner.take_waypoints();
        let stamp = ros::stamp(self.robot.now_ns());
        let _ = self.waypoints.publish(markers::waypoints(
            name,
            &self.base_frame,
            stamp,
            &path,
            &waypoints,
        ));
    }

    /// The pre-flight and the gripper's homing, before the first task that runs: once they pass,
    /// nothing.
    fn get_ready(&mut self, reports: &Sender<Report>) -> Result<(), Halt> {
        let Some(preflight) = self.preflight.as_mut() else {
            return Ok(());
        };
        let found = preflight.check(&mut self.robot, self.timeout);
        if !found.is_empty() {
            return Err(Halt::Failed(format!("pre-flight: {}", found.join("; "))));
        }
        if self.dry_run.is_some() {
            let _ = reports.send(Report::Log(
                LogLevel::Info,
                "pre-flight passed; a dry run leaves the gripper as it is".into(),
            ));
        } else if self.home_gripper {
            self.robot.home()?;
            let _ = reports.send(Report::Log(
                LogLevel::Info,
                format!(
                    "pre-flight passed; the gripper is homed (width {:.3} m)",
                    self.robot.gripper_width()
                ),
            ));
        }
        self.preflight = None;
        Ok(())
    }

    /// The dry run of a goal: the choice the strategy makes on the belief now and the nominal
    /// skills that would follow it, each planned from where the last one ends and published as
    /// a path; the arm is sent nothing. A plan the arm's limits would refuse aborts the goal.
    fn plan(
        &mut self,
        job: &Job,
        reports: &Sender<Report>,
        result: &mut ExecuteTaskResult,
        policy: &mut Policy,
        rng: &mut impl rand::Rng,
    ) -> Result<String, Halt> {
        let judged = self.judged(0, job, job.model.is_some())?;
        let state = WorldState(judged.belief.state);
        if state.hinge_angle() >= self.task.scene.door.success_angle {
            return Ok("dry run: the door is open already, so there is nothing to plan".into());
        }
        let belief = self.task.belief(state);
        let choice = judged.choice(policy, &state)?;
        let reason = policy.reason(&choice, &self.task);
        let skills = self.task.skills.nominal.len();
        let then = match &choice {
            Choice::Stop(why) => return Ok(format!("dry run: the strategy stops: {why}")),
            Choice::Nominal(j) | Choice::Retry(j) => j + 1..skills,
            Choice::Recovery { target, .. } => *target..skills,
            Choice::RecoverToPrev(j) => *j..skills,
            Choice::RecoverToStart => 0..skills,
        };
        if let Choice::Recovery { mode, target, .. } = &choice {
            result.recoveries.push(format!("({mode}, {target})"));
        }
        let dry = self.dry_run.as_ref().expect("a dry run");
        let start_ns = self.robot.now_ns();
        let mut planner = Planner::new(
            &dry.limits,
            self.robot.tcp_pose(),
            self.robot.joints(),
            self.robot.gripper_width(),
        );
        let mut poses = 0;
        let mut refusal = None;
        for (k, choice) in std::iter::once(choice)
            .chain(then.map(Choice::Nominal))
            .enumerate()
        {
            let Ok(()) = policy.run(&choice, &self.task, &mut planner, &belief, rng);
            let (path, refused) = planner.take_path(&dry.frame, start_ns);
            let name = choice.skill_name(&self.task);
            poses += path.poses.len();
            if dry.paths.publish(path).is_err() {
                return Err(Halt::Failed(format!(
                    "the path of {name} could not be published"
                )));
            }
            let why = match k {
                0 => reason.clone(),
                _ => "planned as if the skills before it succeed".into(),
            };
            let _ = reports.send(Report::Feedback(judged.feedback(&name, why)));
            if refusal.is_none() {
                refusal = refused.map(|(t, why)| format!("{name}, {t:.2} s into the plan: {why}"));
            }
            result.skills.push(name);
        }
        let plan = format!(
            "dry run, nothing sent to the arm: {} ({reason}); {} paths of {poses} poses on {}",
            result.skills.join(", "),
            result.skills.len(),
            dry.topic
        );
        match refusal {
            Some(why) => Err(Halt::Failed(format!(
                "{plan}; the arm would refuse it at {why}"
            ))),
            None => Ok(plan),
        }
    }

    /// Starts the goal's sim episode and waits for the arm's state from its start.
    fn reset_episode(&mut self, goal: &ExecuteTaskGoal) -> Result<(), Halt> {
        let request = ResetEpisodeRequest {
            seed: goal.seed,
            episode: goal.episode,
            handle: goal.handle.clone(),
            sigma: goal.sigma,
        };
        let Some(client) = &self.reset else {
            return Err(Halt::Failed("no sim to reset".into()));
        };
        let start = crate::executor::episodes::reset(client, request, self.timeout)
            .map_err(|e| Halt::Failed(e.to_string()))?;
        self.robot.wait_for_state(start).map_err(Halt::from)
    }

    /// Publishes a skill event stamped with the robot's time; that stamp.
    fn event(
        &self,
        kind: &str,
        skill: &str,
        start: bool,
        mode: i32,
        target: i32,
        outcome: &str,
    ) -> Time {
        let stamp = ros::stamp(self.robot.now_ns());
        let _ = self.events.publish(SkillEvent {
            header: Header {
                stamp,
                frame_id: String::new(),
            },
            kind: kind.into(),
            skill: skill.into(),
            start,
            failure_mode: mode,
            target,
            outcome: outcome.into(),
        });
        stamp
    }

    /// Logs why the latest grasp did not hold once the gripper's result has said so (it comes
    /// when the fingers stop, which may be after the skill's end). franka_gripper tells of a grasp
    /// outside its epsilon, which is no error of the task: the belief after the skill is judged
    /// as any other (the failure, its mode and a recovery).
    fn report_grasp(&mut self, reports: &Sender<Report>) {
        if let Some(why) = self.robot.take_grasp_missed() {
            let _ = reports.send(Report::Log(
                LogLevel::Warn,
                format!("the grasp did not hold: {why}"),
            ));
        }
    }

    /// Drops judgements of an earlier episode.
    fn drain_judgements(&mut self) {
        while let Ok(Some(_)) = self.beliefs.take() {}
        while let Ok(Some(_)) = self.symbolic.take() {}
        while let Ok(Some(_)) = self.failure_modes.take() {}
    }

    /// The first belief of this task after `actions` robot actions that the protocol decides
    /// on, judged by the monitor (when `judge`) and, on a failure, the classifier, with the job's
    /// model. The arm holds its target while they come. A belief is of this task when it names
    /// the task's start: one stamped after the start but made before the estimator had the start
    /// event (it comes after the reset) holds the counts of the task before.
    ///
    /// The decision is taken `JUDGEMENT_LAG` after its belief's stamp, and robot time runs on
    /// no further than that past any instant whose belief could be the one and has not been
    /// heard: both are robot times, so in lockstep the instant the next skill starts does not
    /// hang on how fast the judgements travelled (a busy machine would otherwise hold the arm
    /// longer), and episodes through the nodes repeat. A stream that stalls for
    /// `JUDGEMENT_STALL` is not waited on further: the arm holds on in robot time.
    fn judged(&mut self, actions: u32, job: &Job, judge: bool) -> Result<Judged, Halt> {
        self.robot.catch_up()?;
        let after = self.robot.now_ns();
        let needed = if self.protocol {
            4u64.saturating_pow(actions).min(self.max_observations)
        } else {
            1
        };
        let lag = (JUDGEMENT_LAG * 1e9) as i64;
        let sha = job.model.as_ref().map(|m| m.info.sha256.as_str());
        let deadline = Instant::now() + self.timeout;
        // The estimator's beliefs come in stamp order: all up to this one have been heard.
        let mut heard_ns = i64::MIN;
        let mut heard_observations = 0;
        let step_ns = (self.task.scene.physics.dt * 1e9) as i64;
        let lacking = |n: u64| (n as i64).saturating_mul(step_ns);
        // Robot time runs on to here whatever is heard: the belief decided on is stamped no
        // sooner than `earliest` below, and decided on `lag` after. The arm's commands up to it
        // may go ahead of its state.
        let sure_ns = after
            .saturating_add(lacking(needed.saturating_sub(3)))
            .saturating_add(lag);
        let mut belief: Option<Belief> = None;
        let mut symbolic: Option<SymbolicState> = None;
        let mut mode: Option<FailureMode> = None;
        let mut waiting = "belief";
        let mut stalled: Option<Instant> = None;
        while Instant::now() < deadline {
            if job.stop.load(Ordering::Relaxed) {
                return Err(Halt::Canceled);
            }
            while let Ok(Some((b, _))) = self.beliefs.take() {
                heard_ns = heard_ns.max(b.header.stamp.to_nanos());
                let of_this_action = b.actions == actions && b.task_start == self.task_start;
                heard_observations = if of_this_action {
                    u64::from(b.observations)
                } else {
                    0
                };
                if belief.is_none()
                    && of_this_action
                    && u64::from(b.observations) >= needed
                    && b.header.stamp.to_nanos() >= after
                {
                    if let Err(why) = crate::monitor::finite_state(&b.state) {
                        return Err(Halt::Failed(format!("belief refused: {why}")));
                    }
                    belief = Some(b);
                    waiting = "symbolic state";
                }
            }
            if let Some(b) = belief.as_ref().filter(|_| judge) {
                let stamp = b.header.stamp.to_nanos();
                while symbolic.is_none()
                    && let Ok(Some((s, _))) = self.symbolic.take()
                {
                    if s.header.stamp.to_nanos() == stamp && Some(s.model_sha256.as_str()) == sha {
                        if s.failure {
                            waiting = "failure mode";
                        }
                        symbolic = Some(s);
                    }
                }
                if symbolic.as_ref().is_some_and(|s| s.failure) {
                    while mode.is_none()
                        && let Ok(Some((m, _))) = self.failure_modes.take()
                    {
                        if m.header.stamp.to_nanos() == stamp
                            && Some(m.model_sha256.as_str()) == sha
                        {
                            mode = Some(m);
                        }
                    }
                }
            }
            let now = self.robot.now_ns();
            let hold = match &belief {
                Some(b) if now >= b.header.stamp.to_nanos() + lag => {
                    let judged =
                        !judge || mode.is_some() || symbolic.as_ref().is_some_and(|s| !s.failure);
                    if judged {
                        // The next skill starts from the state of this instant.
                        self.robot.catch_up()?;
                        return Ok(Judged {
                            belief: b.clone(),
                            symbolic,
                            mode,
                        });
                    }
                    true
                }
                Some(_) => false,
                // The belief decided on is stamped no sooner than one step per observation it
                // needs after the action (the sim perceives at most once a physics step; the
                // action's event is stamped a step or two before `after` at most), nor than one
                // per observation the latest belief heard still lacked: the arm runs on until
                // it could have come.
                None => {
                    let mut earliest = after + lacking(needed.saturating_sub(3));
                    if heard_observations > 0 {
                        let still = needed.saturating_sub(heard_observations);
                        earliest = earliest.max(heard_ns.saturating_add(lacking(still)));
                    }
                    heard_ns < now - lag && earliest <= now - lag
                }
            };
            if hold && stalled.get_or_insert_with(Instant::now).elapsed() < JUDGEMENT_STALL {
                let _ = self
                    .judgements
                    .poll(&mut self.judgement_events, Some(Duration::from_millis(1)));
                continue;
            }
            stalled = None;
            Stoppable {
                robot: &mut self.robot,
                stop: &job.stop,
            }
            .advance(HOLD_STEP)?;
            // Past `sure_ns` robot time runs on by what has been heard: a period at a time.
            if self.robot.command_ns() >= sure_ns {
                self.robot.catch_up()?;
            }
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
