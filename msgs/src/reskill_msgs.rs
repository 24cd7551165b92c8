//! reskill_msgs (`msgs/reskill_msgs`): the simulator's ground truth and episode reset, and the
//! learning nodes' belief, judgements, events, models, services and actions.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::Time;
use crate::std_msgs::Header;

/// The dimensions of the world state reskill learns over.
pub const STATE_DIM: usize = 18;

/// Ground truth of the simulated world, for evaluation only: a real robot has no such topic.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorldState {
    pub header: Header,
    /// The name of each dimension of `state`.
    pub names: [String; STATE_DIM],
    /// q1..q7, gripper, tcp xyz, handle xyz, handle angle, hinge angle, door yaw, tcp roll
    /// (base frame, m, rad).
    pub state: [f64; STATE_DIM],
    /// The run's seed, as given to `/reskill/sim/reset`.
    pub seed: u64,
    pub episode: u64,
    pub handle: String,
    /// The hinge is at or past the task's success angle.
    pub door_open: bool,
}

crate::messages!("reskill_msgs": WorldState = "WorldState");

/// reskill_msgs/srv/ResetEpisode: start an episode the in-process simulator would also run.
pub struct ResetEpisode;

/// Episode `episode` of a run seeded `seed`: the same door placement and perception draws as
/// the in-process simulator's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ResetEpisodeRequest {
    pub seed: u64,
    pub episode: u64,
    /// Handle variant (config/scene.yaml); empty: the scene's default.
    pub handle: String,
    /// Perception noise per axis (m); negative: the scene's default.
    pub sigma: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ResetEpisodeResponse {
    pub success: bool,
    /// Why not, when `success` is false.
    pub message: String,
    /// The world at the start of the episode.
    pub state: WorldState,
}

impl crate::RosService for ResetEpisode {
    type Request = ResetEpisodeRequest;
    type Response = ResetEpisodeResponse;
    const PACKAGE: &'static str = "reskill_msgs";
    const NAME: &'static str = "ResetEpisode";
}

crate::parts!(ResetEpisodeRequest, ResetEpisodeResponse);

/// The state estimator's belief over the world state (`/reskill/belief`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Belief {
    pub header: Header,
    pub names: [String; STATE_DIM],
    /// The most likely state, in `WorldState`'s layout.
    pub state: [f64; STATE_DIM],
    /// Per dimension (m^2, rad^2); 0: measured directly.
    pub variance: [f64; STATE_DIM],
    /// Row-major 3x3 covariance of the handle position (m^2).
    pub handle_covariance: [f64; 9],
    /// Handle observations the estimate rests on since its last reset.
    pub observations: u32,
    /// Robot actions (skill ends) counted since the task started.
    pub actions: u32,
    /// The stamp of that task's start event (zero before any).
    pub task_start: Time,
}

/// The precondition monitor's judgement of one belief (`/reskill/symbolic_state`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SymbolicState {
    pub header: Header,
    /// The model's preconditions: one per nominal skill, then the goal.
    pub names: Vec<String>,
    pub probability: Vec<f64>,
    pub holds: Vec<bool>,
    /// The nominal skill to run; -1: none.
    pub applicable_skill: i32,
    pub goal: bool,
    /// No skill's precondition holds and the goal's does not.
    pub failure: bool,
    pub state: [f64; STATE_DIM],
    pub model_sha256: String,
}

/// The failure mode of a failure state (`/reskill/failure_mode`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FailureMode {
    pub header: Header,
    pub mode: i32,
    /// p(mode | state) for every mode.
    pub posterior: Vec<f64>,
    pub state: [f64; STATE_DIM],
    pub model_sha256: String,
}

/// A skill starting or ending (`/reskill/skill_events`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SkillEvent {
    pub header: Header,
    /// [`SkillEvent::KIND_TASK`], [`SkillEvent::KIND_NOMINAL`] or [`SkillEvent::KIND_RECOVERY`].
    pub kind: String,
    pub skill: String,
    pub start: bool,
    /// A recovery's failure mode; else -1.
    pub failure_mode: i32,
    /// A recovery's target precondition; else -1.
    pub target: i32,
    pub outcome: String,
}

impl SkillEvent {
    pub const KIND_TASK: &'static str = "task";
    pub const KIND_NOMINAL: &'static str = "nominal";
    pub const KIND_RECOVERY: &'static str = "recovery";

    /// The end of a nominal or recovery skill: the robot acted.
    pub fn is_action(&self) -> bool {
        !self.start && (self.kind == Self::KIND_NOMINAL || self.kind == Self::KIND_RECOVERY)
    }

    /// The start of a task: a new episode.
    pub fn is_task_start(&self) -> bool {
        self.start && self.kind == Self::KIND_TASK
    }
}

/// One REPS query of recovery training.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingProgress {
    pub header: Header,
    pub query: u32,
    pub failure_mode: i32,
    pub target: i32,
    pub q_before: f64,
    pub q_after: f64,
    pub vof: f64,
    pub budget_used: u32,
    pub budget: u32,
}

/// A model file (`/reskill/model`, latched).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    pub path: String,
    /// Hex SHA-256 of the file's bytes.
    pub sha256: String,
    pub profile: String,
    pub vof: f64,
    pub failure_modes: u32,
    /// The file was read and checked.
    pub loaded: bool,
}

crate::messages!("reskill_msgs":
    Belief = "Belief",
    SymbolicState = "SymbolicState",
    FailureMode = "FailureMode",
    SkillEvent = "SkillEvent",
    TrainingProgress = "TrainingProgress",
    ModelInfo = "ModelInfo",
);

/// reskill_msgs/srv/ClassifyFailure: the failure mode of any state.
pub struct ClassifyFailure;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassifyFailureRequest {
    pub state: [f64; STATE_DIM],
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassifyFailureResponse {
    pub success: bool,
    pub message: String,
    /// -1 when not `success`.
    pub mode: i32,
    pub posterior: Vec<f64>,
    pub is_failure: bool,
}

impl crate::RosService for ClassifyFailure {
    type Request = ClassifyFailureRequest;
    type Response = ClassifyFailureResponse;
    const PACKAGE: &'static str = "reskill_msgs";
    const NAME: &'static str = "ClassifyFailure";
}

/// reskill_msgs/srv/LoadModel: make a model file the current one.
pub struct LoadModel;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LoadModelRequest {
    pub path: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LoadModelResponse {
    pub success: bool,
    pub message: String,
    pub model: ModelInfo,
}

impl crate::RosService for LoadModel {
    type Request = LoadModelRequest;
    type Response = LoadModelResponse;
    const PACKAGE: &'static str = "reskill_msgs";
    const NAME: &'static str = "LoadModel";
}

/// reskill_msgs/srv/DrawSkillGraph: a model's skill graph as a picture, SVG or DOT.
pub struct DrawSkillGraph;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DrawSkillGraphRequest {
    pub model: String,
    pub format: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DrawSkillGraphResponse {
    pub success: bool,
    pub message: String,
    pub graph: String,
}

impl crate::RosService for DrawSkillGraph {
    type Request = DrawSkillGraphRequest;
    type Response = DrawSkillGraphResponse;
    const PACKAGE: &'static str = "reskill_msgs";
    const NAME: &'static str = "DrawSkillGraph";
}

/// reskill_msgs/action/ExecuteTask: open the door with a strategy.
pub struct ExecuteTask;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExecuteTaskGoal {
    pub strategy: String,
    /// 0: the model's evaluation limit.
    pub max_skills: u32,
    /// First reset the sim episode with the four fields below.
    pub reset: bool,
    pub seed: u64,
    pub episode: u64,
    pub handle: String,
    pub sigma: f64,
    /// Record the episode into this new bag (an absolute path; empty: none).
    pub bag: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExecuteTaskResult {
    pub success: bool,
    pub message: String,
    pub cost_m: f64,
    pub skills: Vec<String>,
    pub recoveries: Vec<String>,
    pub model_sha256: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExecuteTaskFeedback {
    pub skill: String,
    pub reason: String,
    pub symbolic_state: SymbolicState,
    /// -1 unless a failure.
    pub failure_mode: i32,
    pub posterior: Vec<f64>,
}

impl crate::RosAction for ExecuteTask {
    type Goal = ExecuteTaskGoal;
    type Result = ExecuteTaskResult;
    type Feedback = ExecuteTaskFeedback;
    const PACKAGE: &'static str = "reskill_msgs";
    const NAME: &'static str = "ExecuteTask";
}

/// reskill_msgs/action/TrainRecoveries: `reskill train` behind an action.
pub struct TrainRecoveries;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecoveriesGoal {
    /// Empty: config/train.yaml.
    pub profile: String,
    /// Empty: the profile's.
    pub allocator: String,
    /// 0: the profile's.
    pub budget: u32,
    /// Negative: the profile's.
    pub seed: i64,
    pub resume: bool,
    pub out: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecoveriesResult {
    pub success: bool,
    pub message: String,
    pub model: ModelInfo,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainRecoveriesFeedback {
    pub progress: TrainingProgress,
}

impl crate::RosAction for TrainRecoveries {
    type Goal = TrainRecoveriesGoal;
    type Result = TrainRecoveriesResult;
    type Feedback = TrainRecoveriesFeedback;
    const PACKAGE: &'static str = "reskill_msgs";
    const NAME: &'static str = "TrainRecoveries";
}

crate::parts!(
    ClassifyFailureRequest,
    ClassifyFailureResponse,
    LoadModelRequest,
    LoadModelResponse,
    DrawSkillGraphRequest,
    DrawSkillGraphResponse,
    ExecuteTaskGoal,
    ExecuteTaskResult,
    ExecuteTaskFeedback,
    TrainRecoveriesGoal,
    TrainRecoveriesResult,
    TrainRecoveriesFeedback,
);
