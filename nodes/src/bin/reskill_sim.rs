//! The simulated Panda and door as a ROS 2 node (see `reskill_nodes::sim`).
//!
//! `reskill_sim [--params FILE] [--ros-args -p name:=value ...]`

use reskill_nodes::ros::{self, params};
use reskill_nodes::sim;

fn main() -> std::process::ExitCode {
    let cl = params::CommandLine::parse(std::env::args().skip(1));
    ros::main(sim::NODE, &sim::declared(), cl, |values, stop| {
        sim::SimNode::new(values)?.run(stop)
    })
}
