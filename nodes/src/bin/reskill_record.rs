//! `reskill record`: the node set's topics into a rosbag2 MCAP bag (see `reskill_nodes::bag::record`).

use clap::Parser;
use reskill_nodes::bag::record;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// Record reskill's topics (the node set's and the arm's, franka_ros2's names) over DDS into a
/// rosbag2-format MCAP bag that ROS 2 tools, Foxglove and the MCAP readers open. Stops on
/// Ctrl-C, SIGTERM or after --duration; a recorder that dies leaves a bag whose completed
/// chunks (flushed every second) still read.
#[derive(Parser, Debug)]
#[command(name = "reskill record")]
struct Args {
    /// The bag to write (.mcap).
    #[arg(long)]
    out: PathBuf,
    /// Topics to record (comma-separated or repeated); all that reskill knows when absent.
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Stop after this many seconds.
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
}

fn run(args: Args, stop: &AtomicBool) -> anyhow::Result<()> {
    let topics = record::select(&args.topics)?;
    let duration = match args.duration {
        Some(d) if d.is_finite() && d > 0.0 => Some(Duration::from_secs_f64(d)),
        Some(d) => anyhow::bail!("--duration {d}: must be a number of seconds > 0"),
        None => None,
    };
    let counts = record::record(&args.out, &topics, duration, stop)?;
    let total: u64 = counts.iter().map(|(_, n)| n).sum();
    println!("{total} messages in {}", args.out.display());
    for (topic, n) in counts {
        println!("  {topic}: {n}");
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    reskill_nodes::ros::command("reskill record", |stop| run(args, stop))
}
