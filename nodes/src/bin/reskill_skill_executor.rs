//! The skill executor as a ROS 2 node (see `reskill_nodes::executor`).
//!
//! `reskill_skill_executor [--model FILE] [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::executor;
use reskill_nodes::ros::{self, model_watch};

fn main() -> std::process::ExitCode {
    let cl = model_watch::command_line(std::env::args().skip(1));
    ros::main(executor::NODE, &executor::declared(), cl, |values, stop| {
        executor::ExecutorNode::new(values)?.run(stop)
    })
}
