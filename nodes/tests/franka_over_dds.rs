//! The nominal skills through `FrankaRobot` over DDS against a `reskill_sim` process: the
//! same skill code as in-process, only franka_ros2's names between them.

use reskill::config::SceneConfig;
use reskill::robot::episode::run_open_loop;
use reskill::robot::skills::SkillSet;
use reskill_nodes::executor::episodes::SimEpisodes;
use reskill_nodes::franka::{GRASP_EPSILON, GraspCheck};
use reskill_nodes::ros;
use reskill_nodes::ros::process::NodeProcess;
use std::path::Path;
use std::time::Duration;

/// This test's own ROS domain.
const DOMAIN: u16 = 61;

#[test]
fn the_nominal_skills_over_dds_match_the_in_process_rollout() {
    // SAFETY: set before this test starts any thread that reads the environment.
    unsafe {
        std::env::set_var("ROS_DOMAIN_ID", DOMAIN.to_string());
        std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
    }
    let _sim = NodeProcess::start(
        Path::new(env!("CARGO_BIN_EXE_reskill_sim")),
        &["--ros-args", "-p", "real_time_factor:=0.0"],
        &[("RUST_LOG", "error".into())],
    )
    .expect("reskill_sim starts");
    let context = ros::context().unwrap();
    let mut node = ros::node(
        &context,
        "franka_over_dds_test",
        &Default::default(),
        |_, _| Ok(()),
    )
    .unwrap();
    ros::spin(&mut node).unwrap();
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&scene.default_handle).unwrap().clone();
    let grasp = GraspCheck::handle(&handle, GRASP_EPSILON);
    let mut sim = SimEpisodes::new(&mut node, grasp).unwrap();
    sim.robot
        .connect(Duration::from_secs(20))
        .expect("the sim's state arrives");
    // With the exact handle position the door opens.
    assert!(
        sim.open_loop(&scene, &skills, 1, 0, 0.0).unwrap(),
        "exact estimate: the door stays shut"
    );
    let n = 100;
    let (mut dds, mut local, mut same) = (0, 0, 0);
    for i in 0..n {
        // The second half sends each skill's targets up to half a second ahead, as the
        // evaluation does: the sim keeps each until its stamp.
        if i == n / 2 {
            sim.robot.set_lead(Duration::from_secs_f64(0.5));
        }
        let over_dds = sim.open_loop(&scene, &skills, 1, i, 0.02).unwrap();
        let in_process = run_open_loop(&scene, &skills, &handle, 0.02, 1, i)
            .unwrap()
            .success;
        dds += over_dds as usize;
        local += in_process as usize;
        same += (over_dds == in_process) as usize;
    }
    eprintln!("sigma 2 cm, {n} episodes: over DDS {dds}, in-process {local}, same outcome {same}");
    // Lockstep at real_time_factor 0 applies every command at the step it was meant for, sent
    // ahead or not, so each episode is the in-process one.
    assert_eq!(
        same, n as usize,
        "over DDS {dds} successes, in-process {local}"
    );
}
