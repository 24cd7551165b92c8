//! `reskill view`: the view topics on a Foxglove WebSocket (see `reskill_nodes::view`).

use clap::Parser;
use std::sync::atomic::AtomicBool;

/// Serve what a viewer draws (the robot model, the frames, the markers, the beliefs and the
/// judgements) to the Foxglove app over a WebSocket, for a browser on a machine with no ROS:
/// in the app, open a connection to ws://HOST:PORT (Foxglove WebSocket) and load
/// config/view/foxglove-layout.json. Stops on Ctrl-C or SIGTERM.
#[derive(Parser, Debug)]
#[command(name = "reskill view")]
struct Args {
    /// The address to listen on (0.0.0.0: every interface, for a browser on another machine).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// The port to listen on (0: any free one, printed).
    #[arg(long, default_value_t = 8765)]
    port: u16,
}

fn run(args: Args, stop: &AtomicBool) -> anyhow::Result<()> {
    reskill_nodes::view::serve(&args.host, args.port, stop, |port| {
        println!(
            "serving the view on ws://{}:{port} (Foxglove: open connection, Foxglove WebSocket)",
            args.host
        );
    })
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    reskill_nodes::ros::command("reskill view", |stop| run(args, stop))
}
