//! The failure classifier as a ROS 2 node (see `reskill_nodes::classifier`).
//!
//! `reskill_failure_classifier [--model FILE] [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::classifier;
use reskill_nodes::ros::{self, model_watch};

fn main() -> std::process::ExitCode {
    let cl = model_watch::command_line(std::env::args().skip(1));
    ros::main(
        classifier::NODE,
        &classifier::declared(),
        cl,
        |values, stop| classifier::ClassifierNode::new(values)?.run(stop),
    )
}
