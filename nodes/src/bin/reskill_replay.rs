//! `reskill replay`: bag replay evaluation without DDS (see `reskill_nodes::replay`).

use clap::Parser;
use reskill_nodes::{model_watch, play, replay};
use std::path::PathBuf;

/// Replay a bag's beliefs through a model's precondition monitor and failure classifier, faster
/// than real time and without DDS: per episode the skills, where each precondition held, the
/// failures detected with their modes and the recovery the model would choose, the recorded
/// outcome; in all, whether the recorded symbolic states are reproduced, and believed against
/// true (the sim's ground truth) per precondition and of failures.
#[derive(Parser, Debug)]
#[command(name = "reskill replay")]
struct Args {
    /// The bag (.mcap), as `reskill record` writes it.
    bag: PathBuf,
    /// The model file to judge with.
    #[arg(long)]
    model: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn run(args: Args) -> anyhow::Result<()> {
    let model =
        model_watch::load(&args.model, "", "").map_err(|e| anyhow::anyhow!("--model: {e}"))?;
    let bag = play::read(&args.bag)?;
    for w in &bag.warnings {
        eprintln!("reskill replay: {}: {w}", args.bag.display());
    }
    let report =
        replay::replay(&bag, &model).map_err(|e| anyhow::anyhow!("{}: {e}", args.bag.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", replay::text(&report));
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    reskill_nodes::ros::command("reskill replay", |_| run(args))
}
