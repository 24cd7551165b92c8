//! What every reskill node does the same way on ROS 2: the DDS context (ROS_DOMAIN_ID, and
//! ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeping DDS on this machine), the node with its
//! declared parameters and the parameter services, QoS profiles, time stamps and rosout.

pub mod action;
pub mod model_watch;
pub mod params;
pub mod pose;
pub mod process;
pub mod shell;
pub mod stamps;
pub mod wake;

use crate::ros::params::Values;
use reskill_msgs::builtin_interfaces::Time;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{
    Context, Name, Node, NodeName, NodeOptions, ParameterValue, QosProfile, ros2::LogLevel,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How many samples the judging nodes' readers keep: a lockstep sim sent its commands ahead
/// runs through a skill (seconds of sim time, hundreds of samples) without waiting for them.
pub const JUDGING_DEPTH: usize = 1000;

/// Reliable, volatile, the last `depth` samples: commands and state streams (rclpy's default).
pub fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(10)),
        })
        .history(History::KeepLast { depth })
}

/// Reliable and transient local, depth 1: latched facts (`/robot_description`).
pub fn latched() -> QosProfile {
    reliable(1).durability(Durability::TransientLocal)
}

/// ROS_DOMAIN_ID from the environment (0 when unset), checked.
pub fn domain_id() -> anyhow::Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(s) if s.trim().is_empty() => Ok(0),
        Ok(s) => match s.trim().parse::<u16>() {
            Ok(d) if d <= 232 => Ok(d),
            _ => anyhow::bail!("ROS_DOMAIN_ID={s}: expected a domain id from 0 to 232"),
        },
    }
}

/// A DDS context on ROS_DOMAIN_ID; with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (as ROS 2
/// nodes honour it) DDS stays on the loopback interface.
pub fn context() -> anyhow::Result<Context> {
    let domain = domain_id()?;
    if let Some(warning) = ephemeral_overlap(domain) {
        eprintln!("{warning}");
    }
    let mut builder = DomainParticipantBuilder::new(domain);
    if std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").is_ok_and(|r| r == "LOCALHOST") {
        builder = builder
            .with_only_networks([std::net::Ipv4Addr::LOCALHOST])
            .same_host_loopback(true);
    }
    let participant = builder
        .build()
        .map_err(|e| anyhow::anyhow!("DDS participant: {e}"))?;
    Context::from_domain_participant(participant).map_err(|e| anyhow::anyhow!("ROS context: {e}"))
}

/// Why `domain` is a poor choice on this machine, if it is: its well-known DDS ports lie in the
/// kernel's ephemeral port range, where any process's outgoing socket may take one, and a node
/// whose user-traffic port was taken is never seen by a Fast DDS peer (rclpy). ROS 2 advises
/// domains 0-101 on Linux for this reason.
fn ephemeral_overlap(domain: u16) -> Option<String> {
    let range = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok()?;
    let mut bounds = range.split_whitespace().map(|b| b.parse::<u32>().ok());
    let (low, high) = (bounds.next()??, bounds.next()??);
    // RTPS's ports of a domain: 7400 + 250 d, and two more per participant (20 here is plenty).
    let first = 7400 + 250 * u32::from(domain);
    let last = first + 11 + 2 * 20;
    (last >= low && first <= high).then(|| {
        format!(
            "ROS_DOMAIN_ID={domain}: its DDS ports ({first}-{last}) lie in this machine's ephemeral port range ({low}-{high}), where another socket may take one and leave a node unseen by other ROS 2 peers; use a domain from 0 to 101"
        )
    })
}

/// A node named `name` in the root namespace with `values` declared as its parameters (served
/// to `ros2 param` and rclpy), refusing later sets that `check` refuses. (ros2-client passes
/// the declarations through the validator too; `values` were checked before.)
pub fn node(
    context: &Context,
    name: &str,
    values: &Values,
    check: fn(&str, &ParameterValue) -> Result<(), String>,
) -> anyhow::Result<Node> {
    let running = Arc::new(AtomicBool::new(false));
    let declared = running.clone();
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true)
        .parameter_validator(Box::new(move |k, v| {
            if declared.load(Ordering::Relaxed) {
                check(k, v)
            } else {
                Ok(())
            }
        }));
    for (k, v) in values {
        options = options.declare_parameter(k, v.clone());
    }
    let node_name = NodeName::new("/", name).map_err(|e| anyhow::anyhow!("node name: {e:?}"))?;
    let node = context
        .new_node(node_name, options)
        .map_err(|e| anyhow::anyhow!("node {name}: {e:?}"))?;
    running.store(true, Ordering::Relaxed);
    Ok(node)
}

/// Runs the node's spinner (discovery, parameter services) on a thread of its own.
pub fn spin(node: &mut Node) -> anyhow::Result<()> {
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("spinner: {e:?}"))?;
    std::thread::Builder::new()
        .name("ros-spinner".into())
        .spawn(move || {
            if let Err(e) = smol::block_on(spinner.spin()) {
                log::error!("spinner stopped: {e:?}");
            }
        })?;
    Ok(())
}

/// An absolute name from a parameter such as `/franka_gripper/grasp`.
pub fn name(full: &str) -> anyhow::Result<Name> {
    let (ns, base) = full.rsplit_once('/').unwrap_or(("", full));
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| anyhow::anyhow!("ROS name {full}: {e:?}"))
}

/// The ROS types (`package/msg/Name`) that `context`'s discovery has seen published on `topic`.
pub fn published_types(context: &Context, topic: &str) -> Vec<String> {
    let dds_topic = format!("rt{topic}");
    let mut types: Vec<String> = context
        .domain_participant()
        .discovered_writers()
        .into_iter()
        .filter(|w| w.publication_topic_data.topic_name == dds_topic)
        .map(|w| ros_type_name(&w.publication_topic_data.type_name))
        .collect();
    types.sort();
    types.dedup();
    types
}

/// `package/msg/Name` for DDS's `package::msg::dds_::Name_` (other names as they are).
fn ros_type_name(dds: &str) -> String {
    dds.strip_suffix('_')
        .map(|s| s.replacen("::dds_::", "::", 1))
        .filter(|s| s.split("::").count() == 3)
        .map_or(dds.to_string(), |s| s.replace("::", "/"))
}

/// The wall clock (ns since the epoch), as DDS stamps a sample's source timestamp.
pub fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// A stamp of `nanos` nanoseconds.
pub fn stamp(nanos: i64) -> Time {
    Time::from_nanos(nanos)
}

/// Logs to rosout (stamped `stamp`) and to stderr.
pub fn log(node: &Node, stamp: Time, level: LogLevel, msg: &str) {
    use ros2_client::RosoutRaw;
    node.rosout_raw(stamp, level, node.base_name(), msg, file!(), "", line!());
    eprintln!("[{}] {msg}", node.base_name());
}

/// A node's `main`: its parameters from the command line `cl`, SIGINT and SIGTERM to stop, then
/// `run`. Whatever goes wrong ends the process with status 2 and says what it was.
pub fn main(
    node: &str,
    declared: &[crate::ros::params::Declared],
    cl: Result<crate::ros::params::CommandLine, crate::ros::params::ParamError>,
    run: impl FnOnce(Values, &AtomicBool) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    command(node, |stop| {
        let values = crate::ros::params::resolve(node, declared, &cl?)?;
        run(values, stop)
    })
}

/// A command's `main` (`reskill launch`, `reskill record`, each node's): SIGINT and SIGTERM
/// set the flag `run` watches; an error ends the process with status 2 and says what it was.
pub fn command(
    name: &str,
    run: impl FnOnce(&AtomicBool) -> anyhow::Result<()>,
) -> std::process::ExitCode {
    let result = (|| -> anyhow::Result<()> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
            .map_err(|e| anyhow::anyhow!("signal handler: {e}"))?;
        run(&stop)
    })();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {}", reskill::cli::error_message(&e));
            std::process::ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn dds_type_names_read_as_ros_ones() {
        assert_eq!(
            super::ros_type_name("sensor_msgs::msg::dds_::JointState_"),
            "sensor_msgs/msg/JointState"
        );
        assert_eq!(super::ros_type_name("SomeVendorType"), "SomeVendorType");
    }

    #[test]
    fn domains_whose_ports_reach_the_ephemeral_range_are_named() {
        let range = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").unwrap();
        let low: u32 = range.split_whitespace().next().unwrap().parse().unwrap();
        // The ports of domain d start at 7400 + 250 d.
        let first_overlapping = (low.saturating_sub(7400 + 51)).div_ceil(250) as u16;
        assert!(super::ephemeral_overlap(first_overlapping.saturating_sub(1)).is_none());
        let w = super::ephemeral_overlap(first_overlapping).expect("named");
        assert!(
            w.contains(&format!("ROS_DOMAIN_ID={first_overlapping}")) && w.contains("0 to 101"),
            "{w}"
        );
    }
}
