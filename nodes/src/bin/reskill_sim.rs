//! The simulated Panda and door as a ROS 2 node (see `reskill_nodes::sim`).

fn main() -> std::process::ExitCode {
    match reskill_nodes::sim::main(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("reskill_sim: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
