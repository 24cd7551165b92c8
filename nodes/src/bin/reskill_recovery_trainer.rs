//! Recovery training behind a ROS 2 action (see `reskill_nodes::trainer`).

fn main() -> std::process::ExitCode {
    match reskill_nodes::trainer::main(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("reskill_recovery_trainer: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
