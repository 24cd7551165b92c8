//! Episodes of `reskill_sim` driven over DDS, as a client sees them: reset through
//! `/reskill/sim/reset`, the handle frame from the episode's first observation on
//! `/reskill/perception/handle_pose`, the arm through [`FrankaRobot`], and the outcome from the
//! ground truth on `/reskill/sim/world_state`. Tests and benchmarks compare these episodes with
//! the in-process ones.

use crate::franka::{FrankaRobot, GraspCheck, Limits, Names};
use crate::ros;
use crate::ros::pose::unit;
use nalgebra::{Isometry3, Quaternion, Translation3, Vector3};
use reskill::config::SceneConfig;
use reskill::robot::perception::handle_frame;
use reskill::robot::skills::{self, SkillSet};
use reskill_msgs::geometry_msgs::PoseWithCovarianceStamped;
use reskill_msgs::reskill_msgs::{
    ResetEpisode, ResetEpisodeRequest, ResetEpisodeResponse, WorldState,
};
use reskill_msgs::{RosService, RosType};
use ros2_client::{Client, Node, ServiceMapping, Subscription};
use std::time::{Duration, Instant};

/// How long to wait for any one answer from the sim.
const TIMEOUT: Duration = Duration::from_secs(20);

/// Asks `/reskill/sim/reset` (through `client`) for an episode; returns its start stamp (ns).
pub fn reset(
    client: &Client<ResetEpisodeRequest, ResetEpisodeResponse>,
    request: ResetEpisodeRequest,
    timeout: Duration,
) -> anyhow::Result<i64> {
    // A request sent before discovery matched the server is lost: send again each second.
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let id = client
            .send_request(request.clone())
            .map_err(|e| anyhow::anyhow!("reset request: {e:?}"))?;
        let sent = Instant::now();
        while sent.elapsed() < Duration::from_secs(1) {
            if let Ok(Some((rid, resp))) = client.receive_response()
                && rid == id
            {
                anyhow::ensure!(resp.success, "reset refused: {}", resp.message);
                return Ok(resp.state.header.stamp.to_nanos());
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    anyhow::bail!("no answer from the sim's reset service within {timeout:?}: is reskill_sim up?")
}

/// A client of `reskill_sim`'s episodes.
pub struct SimEpisodes {
    pub robot: FrankaRobot,
    reset: Client<ResetEpisodeRequest, ResetEpisodeResponse>,
    perception: Subscription<PoseWithCovarianceStamped>,
    truth: Subscription<WorldState>,
}

fn poll<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> anyhow::Result<T> {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Some(v) = f() {
            return Ok(v);
        }
        if Instant::now() > deadline {
            anyhow::bail!("no {what} within {TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_micros(50));
    }
}

impl SimEpisodes {
    /// A client whose grasps are judged by `grasp`.
    pub fn new(node: &mut Node, grasp: GraspCheck) -> anyhow::Result<Self> {
        let robot = FrankaRobot::new(node, &Names::default(), Limits::default(), grasp, true)?;
        let reset = node
            .create_client(
                ServiceMapping::Enhanced,
                &ros::name("/reskill/sim/reset")?,
                &ResetEpisode::type_name(),
                ros::reliable(10),
                ros::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("reset client: {e:?}"))?;
        let topic = |node: &mut Node, n: &str, ty| {
            node.create_topic(&ros::name(n)?, ty, &ros::reliable(10))
                .map_err(|e| anyhow::anyhow!("topic {n}: {e:?}"))
        };
        let hp = topic(
            node,
            "/reskill/perception/handle_pose",
            PoseWithCovarianceStamped::type_name(),
        )?;
        let perception = node
            .create_subscription(&hp, Some(ros::reliable(100)))
            .map_err(|e| anyhow::anyhow!("perception: {e:?}"))?;
        let ws = topic(node, "/reskill/sim/world_state", WorldState::type_name())?;
        let truth = node
            .create_subscription(&ws, Some(ros::reliable(1000)))
            .map_err(|e| anyhow::anyhow!("world state: {e:?}"))?;
        Ok(SimEpisodes {
            robot,
            reset,
            perception,
            truth,
        })
    }

    /// Resets the sim to episode `index` of `seed`; returns the episode's start stamp (ns).
    pub fn reset(&mut self, seed: u64, index: u64, sigma: f64) -> anyhow::Result<i64> {
        let request = ResetEpisodeRequest {
            seed,
            episode: index,
            handle: String::new(),
            sigma,
        };
        reset(&self.reset, request, TIMEOUT)
    }

    /// The handle frame from the observation stamped `t` (an episode's first).
    pub fn observation(&mut self, t: i64) -> anyhow::Result<Isometry3<f64>> {
        poll("handle observation", || {
            while let Ok(Some((m, _))) = self.perception.take() {
                if m.header.stamp.to_nanos() == t {
                    let p = &m.pose.pose.position;
                    let o = &m.pose.pose.orientation;
                    let door = Isometry3::from_parts(
                        Translation3::identity(),
                        unit(Quaternion::new(o.w, o.x, o.y, o.z)),
                    );
                    return Some(handle_frame(&door, &Vector3::new(p.x, p.y, p.z)));
                }
            }
            None
        })
    }

    /// Whether the door is open at robot time `t` or later.
    pub fn door_open(&mut self, t: i64) -> anyhow::Result<bool> {
        let mut last = None;
        poll("world state", || {
            while let Ok(Some((m, _))) = self.truth.take() {
                if m.header.stamp.to_nanos() >= t {
                    last = Some(m.door_open);
                }
            }
            last
        })
    }

    /// Episode `index` of `seed` with perception noise `sigma`: the nominal skills, open-loop
    /// on the first observation, as `episode::run_open_loop` runs them in-process, their
    /// targets sent ahead by the robot's lead ([`FrankaRobot::set_lead`]). Whether the door
    /// opened.
    pub fn open_loop(
        &mut self,
        scene: &SceneConfig,
        skills: &SkillSet,
        seed: u64,
        index: u64,
        sigma: f64,
    ) -> anyhow::Result<bool> {
        let start = self.reset(seed, index, sigma)?;
        self.robot.wait_for_state(start)?;
        let frame = self.observation(start)?;
        for skill in &skills.nominal {
            skills::execute(
                &mut self.robot,
                skill,
                &frame,
                &skills.timing,
                &scene.gripper,
            )?;
            // The next skill starts from the state at this one's end.
            self.robot.catch_up()?;
        }
        let end = self.robot.now_ns();
        self.door_open(end)
    }
}
