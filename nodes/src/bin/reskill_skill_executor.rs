//! The skill executor as a ROS 2 node (see `reskill_nodes::executor`).
//!
//! `reskill_skill_executor [--model FILE] [--dry-run] [--params FILE] [--ros-args -p name:=value ...]`
//!
//! `--dry-run` is `-p dry_run:=true`: goals are planned and their paths published, and the arm
//! is sent nothing.

use reskill_nodes::executor;
use reskill_nodes::ros::{self, model_watch};

fn main() -> std::process::ExitCode {
    let (dry, rest): (Vec<String>, Vec<String>) =
        std::env::args().skip(1).partition(|a| a == "--dry-run");
    let cl = model_watch::command_line(rest).map(|mut cl| {
        if !dry.is_empty() {
            cl.overrides.push(("dry_run".into(), "true".into()));
        }
        cl
    });
    ros::main(executor::NODE, &executor::declared(), cl, |values, stop| {
        executor::ExecutorNode::new(values)?.run(stop)
    })
}
