//! The failure classifier as a ROS 2 node (see `reskill_nodes::classifier`).

fn main() -> std::process::ExitCode {
    match reskill_nodes::classifier::main(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("reskill_failure_classifier: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
