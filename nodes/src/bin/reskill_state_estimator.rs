//! The state estimator as a ROS 2 node (see `reskill_nodes::estimator`).
//!
//! `reskill_state_estimator [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::estimator;
use reskill_nodes::ros::{self, params};

fn main() -> std::process::ExitCode {
    let cl = params::CommandLine::parse(std::env::args().skip(1));
    ros::main(
        estimator::NODE,
        &estimator::declared(),
        cl,
        |values, stop| estimator::EstimatorNode::new(values)?.run(stop),
    )
}
