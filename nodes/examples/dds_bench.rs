//! Benchmarks of `reskill_sim` over DDS from Rust (the rclpy side is benches/ros_latency.py):
//!
//!   cargo run --release -p reskill_nodes --example dds_bench -- latency [COMMANDS]
//!   cargo run --release -p reskill_nodes --example dds_bench -- speed [EPISODES]
//!
//! `latency`: equilibrium poses published 10-13 ms apart at real_time_factor 1, each timed from
//! publish to the first `last_desired_pose` carrying it (p50, p99). `speed`: the same open-loop
//! episodes (sigma 2 cm, seed 1) in-process and over DDS at real_time_factor 0, each target sent
//! when the state of its instant has come and then up to 0.5 s ahead, wall time each.

use reskill::config::SceneConfig;
use reskill::robot::episode::run_open_loop;
use reskill::robot::skills::SkillSet;
use reskill_msgs::RosType;
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::std_msgs::Header;
use reskill_nodes::executor::episodes::SimEpisodes;
use reskill_nodes::franka::{GRASP_EPSILON, GraspCheck};
use reskill_nodes::ros;
use reskill_nodes::ros::process::NodeProcess;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn sim(rtf: &str) -> anyhow::Result<NodeProcess> {
    let exe = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/release/reskill_sim");
    Ok(NodeProcess::start(
        &exe,
        &["--ros-args", "-p", &format!("real_time_factor:={rtf}")],
        &[("RUST_LOG", "error".into())],
    )?)
}

/// A node named `name` with a sim client whose robot state has arrived.
fn client(name: &str) -> anyhow::Result<(ros2_client::Node, SimEpisodes)> {
    let context = ros::context()?;
    let mut node = ros::node(&context, name, &Default::default(), |_, _| Ok(()))?;
    ros::spin(&mut node)?;
    let scene = SceneConfig::load(&SceneConfig::default_file())?;
    let handle = scene
        .handle(&scene.default_handle)
        .ok_or_else(|| anyhow::anyhow!("the scene has no default handle"))?;
    let mut sim = SimEpisodes::new(&mut node, GraspCheck::handle(handle, GRASP_EPSILON))?;
    sim.robot.connect(Duration::from_secs(20))?;
    Ok((node, sim))
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn latency(n: usize) -> anyhow::Result<()> {
    let _sim = sim("1.0")?;
    let (mut node, sim) = client("reskill_latency_bench")?;
    let qos = ros::reliable(100);
    let eq = node
        .create_topic(
            &ros::name("/cartesian_impedance_example_controller/equilibrium_pose")?,
            PoseStamped::type_name(),
            &qos,
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let publisher = node
        .create_publisher::<PoseStamped>(&eq, None)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let dp = node
        .create_topic(
            &ros::name("/franka_robot_state_broadcaster/last_desired_pose")?,
            PoseStamped::type_name(),
            &qos,
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let desired = node
        .create_subscription::<PoseStamped>(&dp, Some(qos))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    std::thread::sleep(Duration::from_secs(2));
    let base =
        reskill_nodes::ros::pose::to_pose(&reskill::robot::hardware::Robot::tcp_pose(&sim.robot));
    let mut pending: HashMap<u64, Instant> = HashMap::new();
    let mut latencies = Vec::with_capacity(n);
    let mut next = Instant::now();
    let drain = |pending: &mut HashMap<u64, Instant>, latencies: &mut Vec<f64>| {
        while let Ok(Some((m, _))) = desired.take() {
            if let Some(t) = pending.remove(&m.pose.position.x.to_bits()) {
                latencies.push(t.elapsed().as_secs_f64());
            }
        }
    };
    for i in 0..n {
        while Instant::now() < next {
            drain(&mut pending, &mut latencies);
            std::thread::sleep(Duration::from_micros(50));
        }
        let mut pose = base;
        pose.position.x += if i % 2 == 0 { 0.001 } else { -0.001 } + i as f64 * 1e-9;
        pending.insert(pose.position.x.to_bits(), Instant::now());
        let _ = publisher.publish(PoseStamped {
            header: Header {
                stamp: ros::stamp(0),
                frame_id: "panda_link0".into(),
            },
            pose,
        });
        // 10-13 ms apart, so that commands meet the 10 ms physics step at every phase.
        next += Duration::from_micros(10_000 + (i as u64 * 7919) % 3000);
    }
    let end = Instant::now() + Duration::from_secs(1);
    while Instant::now() < end {
        drain(&mut pending, &mut latencies);
        std::thread::sleep(Duration::from_micros(100));
    }
    latencies.sort_by(f64::total_cmp);
    println!(
        "commands {n}, seen {} (the rest were superseded within one 10 ms step)\nlatency Rust -> controller target: p50 {:.2} ms, p99 {:.2} ms",
        latencies.len(),
        quantile(&latencies, 0.5) * 1e3,
        quantile(&latencies, 0.99) * 1e3
    );
    Ok(())
}

fn speed(n: u64) -> anyhow::Result<()> {
    let scene = SceneConfig::load(&SceneConfig::default_file())?;
    let skills = SkillSet::load(&SkillSet::default_file(), &scene)?;
    let handle = scene
        .handle(&scene.default_handle)
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("no default handle"))?;
    let t = Instant::now();
    let local = (0..n)
        .filter(|&i| run_open_loop(&scene, &skills, &handle, 0.02, 1, i).is_ok_and(|e| e.success))
        .count();
    let in_process = t.elapsed().as_secs_f64();
    let _sim = sim("0.0")?;
    let (_node, mut sim) = client("reskill_speed_bench")?;
    println!(
        "{n} episodes (8.5 s simulated each): in-process {in_process:.1} s ({:.0} episodes/min, one thread), successes {local}",
        n as f64 / in_process * 60.0
    );
    // Each target when the state of its instant has come, then sent up to 0.5 s ahead.
    for lead in [0.0, 0.5] {
        sim.robot.set_lead(Duration::from_secs_f64(lead));
        let t = Instant::now();
        let mut dds = 0;
        for i in 0..n {
            dds += sim.open_loop(&scene, &skills, 1, i, 0.02)? as usize;
        }
        let over_dds = t.elapsed().as_secs_f64();
        println!(
            "over DDS at real_time_factor 0, command lead {lead} s: {over_dds:.1} s ({:.0} episodes/min, {:.1}x real time), successes {dds}",
            n as f64 / over_dds * 60.0,
            n as f64 * 8.5 / over_dds
        );
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    // SAFETY: before any thread starts.
    unsafe {
        std::env::set_var("ROS_DOMAIN_ID", "88");
        std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    let count = args.get(1).map(|s| s.parse()).transpose()?;
    match args.first().map(String::as_str) {
        Some("latency") => latency(count.unwrap_or(10_000) as usize),
        Some("speed") => speed(count.unwrap_or(100)),
        _ => anyhow::bail!("usage: dds_bench latency [COMMANDS] | speed [EPISODES]"),
    }
}
