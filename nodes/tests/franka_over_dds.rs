//! The nominal skills through `FrankaRobot` over DDS against a `reskill_sim` process: the
//! same skill code as in-process, only franka_ros2's names between them.

use nalgebra::{Isometry3, Quaternion, Translation3, Vector3};
use reskill::config::SceneConfig;
use reskill::episode::run_open_loop;
use reskill::estimator::handle_frame;
use reskill::skills::{self, SkillSet};
use reskill_msgs::geometry_msgs::PoseWithCovarianceStamped;
use reskill_msgs::reskill_msgs::{ResetEpisode, ResetEpisodeRequest, WorldState};
use reskill_msgs::{RosService, RosType};
use reskill_nodes::franka::{FrankaRobot, Names};
use reskill_nodes::ros;
use reskill_nodes::sim::unit;
use ros2_client::{Node, ServiceMapping};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// A `reskill_sim` process that ends with the test.
struct SimProcess(Child);

impl Drop for SimProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_sim(domain: u16, args: &[&str]) -> SimProcess {
    SimProcess(
        Command::new(env!("CARGO_BIN_EXE_reskill_sim"))
            .args(args)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .env("RUST_LOG", "error")
            .spawn()
            .expect("reskill_sim starts"),
    )
}

struct Client {
    _node: Node,
    robot: FrankaRobot,
    reset: ros2_client::Client<ResetEpisodeRequest, <ResetEpisode as RosService>::Response>,
    perception: ros2_client::Subscription<PoseWithCovarianceStamped>,
    truth: ros2_client::Subscription<WorldState>,
}

fn client(domain: u16) -> Client {
    // SAFETY of env: set before any thread of this test reads it.
    unsafe { std::env::set_var("ROS_DOMAIN_ID", domain.to_string()) };
    unsafe { std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST") };
    let context = ros::context().unwrap();
    let mut node = ros::node(
        &context,
        "franka_over_dds_test",
        &Default::default(),
        |_, _| Ok(()),
    )
    .unwrap();
    ros::spin(&mut node).unwrap();
    let robot = FrankaRobot::new(&mut node, &Names::default()).unwrap();
    let reset = node
        .create_client(
            ServiceMapping::Enhanced,
            &ros::name("/reskill/sim/reset").unwrap(),
            &ResetEpisode::type_name(),
            ros::reliable(10),
            ros::reliable(10),
        )
        .unwrap();
    let topic = |node: &mut Node, n: &str, ty| {
        node.create_topic(&ros::name(n).unwrap(), ty, &ros::reliable(10))
            .unwrap()
    };
    let hp = topic(
        &mut node,
        "/reskill/perception/handle_pose",
        PoseWithCovarianceStamped::type_name(),
    );
    let perception = node
        .create_subscription(&hp, Some(ros::reliable(100)))
        .unwrap();
    let ws = topic(
        &mut node,
        "/reskill/sim/world_state",
        WorldState::type_name(),
    );
    let truth = node
        .create_subscription(&ws, Some(ros::reliable(1000)))
        .unwrap();
    Client {
        _node: node,
        robot,
        reset,
        perception,
        truth,
    }
}

impl Client {
    /// Resets the sim to episode `index` of `seed`; returns the episode's start stamp (ns).
    fn reset(&mut self, seed: u64, index: u64, sigma: f64) -> i64 {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let id = self
                .reset
                .send_request(ResetEpisodeRequest {
                    seed,
                    episode: index,
                    handle: String::new(),
                    sigma,
                })
                .unwrap();
            let sent = Instant::now();
            while sent.elapsed() < Duration::from_secs(1) {
                if let Ok(Some((rid, resp))) = self.reset.receive_response()
                    && rid == id
                {
                    assert!(resp.success, "{}", resp.message);
                    return resp.state.header.stamp.to_nanos();
                }
                std::thread::sleep(Duration::from_micros(50));
            }
            assert!(
                Instant::now() < deadline,
                "no answer from /reskill/sim/reset"
            );
        }
    }

    /// The handle frame from the observation stamped `t` (the episode's first).
    fn observation(&mut self, t: i64) -> Isometry3<f64> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            while let Ok(Some((m, _))) = self.perception.take() {
                if m.header.stamp.to_nanos() == t {
                    let p = &m.pose.pose.position;
                    let o = &m.pose.pose.orientation;
                    let door = Isometry3::from_parts(
                        Translation3::identity(),
                        unit(Quaternion::new(o.w, o.x, o.y, o.z)),
                    );
                    return handle_frame(&door, &Vector3::new(p.x, p.y, p.z));
                }
            }
            assert!(
                Instant::now() < deadline,
                "no handle observation stamped {t}"
            );
            std::thread::sleep(Duration::from_micros(50));
        }
    }

    /// Whether the door is open at or after `t`.
    fn door_open(&mut self, t: i64) -> bool {
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut last = None;
        loop {
            while let Ok(Some((m, _))) = self.truth.take() {
                if m.header.stamp.to_nanos() >= t {
                    last = Some(m.door_open);
                }
            }
            if let Some(open) = last {
                return open;
            }
            assert!(Instant::now() < deadline, "no world state");
            std::thread::sleep(Duration::from_micros(50));
        }
    }

    fn episode(
        &mut self,
        skills: &SkillSet,
        scene: &SceneConfig,
        seed: u64,
        index: u64,
        sigma: f64,
    ) -> bool {
        let start = self.reset(seed, index, sigma);
        self.robot.wait_for_state(start).unwrap();
        let frame = self.observation(start);
        for skill in &skills.nominal {
            skills::execute(
                &mut self.robot,
                skill,
                &frame,
                &skills.timing,
                &scene.gripper,
            )
            .unwrap();
        }
        let end = self.robot.now_ns();
        self.door_open(end)
    }
}

#[test]
fn the_nominal_skills_over_dds_match_the_in_process_rollout() {
    let domain = 61;
    let _sim = start_sim(domain, &["--ros-args", "-p", "real_time_factor:=0.0"]);
    let mut c = client(domain);
    c.robot
        .connect(Duration::from_secs(20))
        .expect("the sim's state arrives");
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&scene.default_handle).unwrap().clone();
    // With the exact handle position the door opens.
    assert!(
        c.episode(&skills, &scene, 1, 0, 0.0),
        "exact estimate: the door stays shut"
    );
    let n = 100;
    let (mut dds, mut local, mut same) = (0, 0, 0);
    for i in 0..n {
        let over_dds = c.episode(&skills, &scene, 1, i, 0.02);
        let in_process = run_open_loop(&scene, &skills, &handle, 0.02, 1, i)
            .unwrap()
            .success;
        dds += over_dds as usize;
        local += in_process as usize;
        same += (over_dds == in_process) as usize;
    }
    eprintln!("sigma 2 cm, {n} episodes: over DDS {dds}, in-process {local}, same outcome {same}");
    // Lockstep at real_time_factor 0 applies every command at the step it was meant for, so
    // each episode is the in-process one.
    assert_eq!(
        same, n as usize,
        "over DDS {dds} successes, in-process {local}"
    );
}
