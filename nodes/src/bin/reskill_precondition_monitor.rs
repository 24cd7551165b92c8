//! The precondition monitor as a ROS 2 node (see `reskill_nodes::monitor`).
//!
//! `reskill_precondition_monitor [--model FILE] [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::monitor;
use reskill_nodes::ros::{self, model_watch};

fn main() -> std::process::ExitCode {
    let cl = model_watch::command_line(std::env::args().skip(1));
    ros::main(monitor::NODE, &monitor::declared(), cl, |values, stop| {
        monitor::MonitorNode::new(values)?.run(stop)
    })
}
