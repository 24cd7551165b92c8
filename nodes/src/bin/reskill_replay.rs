//! `reskill replay`: bag replay evaluation without DDS (see `reskill_nodes::bag::replay`).

use clap::Parser;
use reskill_nodes::bag::{play, replay};
use reskill_nodes::estimator;
use reskill_nodes::ros::model_watch;
use reskill_nodes::ros::params::{self, CommandLine, Get};
use ros2_client::ParameterValue;
use std::path::PathBuf;

/// Replay a bag through the state estimator and a model's precondition monitor and failure
/// classifier, faster than real time and without DDS: the beliefs are estimated afresh from the
/// recorded observations and robot states (or, without them, the recorded beliefs are judged).
/// Per episode: the skills, where each precondition held, the failures detected with their
/// modes and the recovery the model would choose, the recorded outcome. In all: whether the
/// recorded beliefs and symbolic states are reproduced, and believed against true (the sim's
/// ground truth) per precondition and of failures.
#[derive(Parser, Debug)]
#[command(name = "reskill replay")]
struct Args {
    /// The bag (.mcap), as `reskill record` writes it.
    bag: PathBuf,
    /// The model file to judge with.
    #[arg(long)]
    model: PathBuf,
    /// The estimator's parameters (its section of a ROS 2 params file), after
    /// config/nodes.yaml; may be repeated. Without it, the estimator mode the bag was recorded
    /// with (its metadata's reskill.estimator) when it says.
    #[arg(long)]
    params: Vec<PathBuf>,
    /// Judge the recorded beliefs instead of estimating them afresh.
    #[arg(long)]
    recorded_beliefs: bool,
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
    let mut files = vec![reskill::config::default_dir().join("nodes.yaml")];
    files.extend(args.params.iter().cloned());
    let mut values = params::resolve(
        estimator::NODE,
        &estimator::declared(),
        &CommandLine {
            files,
            overrides: Vec::new(),
        },
    )?;
    let recorded_mode = bag.facts.get("reskill.estimator");
    if args.params.is_empty() && recorded_mode.is_none() && !args.recorded_beliefs {
        eprintln!(
            "reskill replay: {}: the bag does not say its estimator mode (no reskill.estimator in its metadata): estimating in {} mode (config/nodes.yaml; --params to choose)",
            args.bag.display(),
            values.string("estimator")
        );
    }
    if args.params.is_empty()
        && let Some(mode) = recorded_mode
    {
        let p = estimator::mode_parameter();
        let v = ParameterValue::String(mode.clone());
        (p.check)(&v).map_err(|e| {
            anyhow::anyhow!("{}: reskill.estimator {mode}: {e}", args.bag.display())
        })?;
        values.insert(p.name.to_string(), v);
    }
    let missing = replay::missing_inputs(&bag, &values);
    let estimate = !args.recorded_beliefs && missing.is_empty();
    if !args.recorded_beliefs && !missing.is_empty() {
        eprintln!(
            "reskill replay: {}: no {}: judging the recorded beliefs",
            args.bag.display(),
            missing.join(", ")
        );
    }
    let report = replay::replay(&bag, &model, estimate.then_some(&values))
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.bag.display()))?;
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
