//! The precondition monitor as a ROS 2 node (see `reskill_nodes::monitor`).

fn main() -> std::process::ExitCode {
    match reskill_nodes::monitor::main(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("reskill_precondition_monitor: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
