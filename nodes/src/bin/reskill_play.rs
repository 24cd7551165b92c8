//! `reskill play`: a rosbag2 MCAP bag published over DDS (see `reskill_nodes::bag::play`).

use clap::Parser;
use reskill_nodes::bag::play;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

/// Publish a rosbag2-format MCAP bag over DDS in recorded order and pace (times --rate), with
/// the recorded QoS and /clock carrying the recorded time.
#[derive(Parser, Debug)]
#[command(name = "reskill play")]
struct Args {
    /// The bag (.mcap).
    bag: PathBuf,
    /// Playback speed: 2 plays twice as fast as recorded.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    rate: f64,
    /// Play again from the start until Ctrl-C.
    #[arg(long = "loop")]
    repeat: bool,
    /// Seconds to wait before playing, for subscribers to match the new publishers (messages
    /// sent before that are lost to them, as with any volatile publisher).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    delay: f64,
}

fn run(args: Args, stop: &AtomicBool) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.rate.is_finite() && args.rate > 0.0,
        "--rate {}: must be a number > 0",
        args.rate
    );
    anyhow::ensure!(
        args.delay.is_finite() && args.delay >= 0.0,
        "--delay {}: must be a number of seconds >= 0",
        args.delay
    );
    let bag = play::read(&args.bag)?;
    for w in &bag.warnings {
        eprintln!("reskill play: {}: {w}", args.bag.display());
    }
    let delay = std::time::Duration::from_secs_f64(args.delay);
    let n = play::play(&bag, args.rate, args.repeat, delay, stop)?;
    println!("{n} messages played from {}", args.bag.display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    reskill_nodes::ros::command("reskill play", |stop| run(args, stop))
}
