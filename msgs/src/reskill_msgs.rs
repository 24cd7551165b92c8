//! reskill_msgs: the simulator's ground truth and episode reset (`msgs/reskill_msgs`).

use serde::{Deserialize, Serialize};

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
