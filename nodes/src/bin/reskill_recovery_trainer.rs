//! Recovery training behind a ROS 2 action (see `reskill_nodes::trainer`).
//!
//! `reskill_recovery_trainer [--model FILE] [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::ros::{self, model_watch};
use reskill_nodes::trainer;

fn main() -> std::process::ExitCode {
    let cl = model_watch::command_line(std::env::args().skip(1));
    ros::main(trainer::NODE, &trainer::declared(), cl, |values, stop| {
        trainer::TrainerNode::new(values)?.run(stop)
    })
}
