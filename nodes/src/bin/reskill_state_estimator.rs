//! The state estimator as a ROS 2 node (see `reskill_nodes::estimator`).

fn main() -> std::process::ExitCode {
    match reskill_nodes::estimator::main(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("reskill_state_estimator: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
