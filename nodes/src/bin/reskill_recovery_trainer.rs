//! Recovery training behind a ROS 2 action (see `reskill_nodes::trainer`).
//!
//! `reskill_recovery_trainer [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::{params, ros, trainer};

fn main() -> std::process::ExitCode {
    let cl = params::CommandLine::parse(std::env::args().skip(1));
    ros::main(trainer::NODE, &trainer::declared(), cl, |values, stop| {
        trainer::TrainerNode::new(values)?.run(stop)
    })
}
