//! `reskill evaluate --bag DIR`: the in-process evaluation, every episode also written into a
//! bag (see `reskill_nodes::bag::evaluation`). `reskill evaluate --bag` runs it.

use clap::Parser;
use reskill::cli::EvaluateArgs;
use reskill::config::SceneConfig;
use reskill::results::eval::{self, Episode};
use reskill::results::policy::Strategy;
use reskill::results::watch::Watch;
use reskill::robot::skills::SkillSet;
use reskill::robot::task::Task;
use reskill_nodes::bag::evaluation::EvaluationBags;
use reskill_nodes::ros::model_watch;
use std::sync::Mutex;

/// Evaluate a model in-process with the paper's protocol for every strategy, as `reskill
/// evaluate` does, and write every episode into a rosbag2 MCAP bag in --bag: the node set's
/// topics (commands, joint states, belief, symbolic state, failure mode, skill events, ground
/// truth), stamped in sim time, with the episode's seed, index, strategy and outcome in the
/// bag's metadata.
#[derive(Parser, Debug)]
#[command(name = "reskill evaluate")]
struct Args {
    #[command(flatten)]
    evaluate: EvaluateArgs,
}

fn run(Args { evaluate: args }: Args) -> anyhow::Result<()> {
    let Some(dir) = args.bag else {
        anyhow::bail!("--bag DIR: where the bags go (without it, reskill evaluate runs alone)");
    };
    let model =
        model_watch::load(&args.model, "", "").map_err(|e| anyhow::anyhow!("--model: {e}"))?;
    let state = &model.model.state;
    let seeds = args.seeds.unwrap_or(state.config.evaluation.seeds);
    let episodes = args.episodes.unwrap_or(state.config.evaluation.episodes);
    anyhow::ensure!(
        seeds > 0 && episodes > 0,
        "--seeds and --episodes must be at least 1"
    );
    let scene = SceneConfig::load(&args.task.scene)?;
    let skills = SkillSet::load(&args.task.skills, &scene)?;
    let name = args.handle.as_deref().unwrap_or(&state.config.handle);
    let handle = scene.handle(name).cloned().ok_or_else(|| {
        let known: Vec<&str> = scene.handles.iter().map(|h| h.name.as_str()).collect();
        anyhow::anyhow!(
            "--handle {name}: unknown handle (known: {})",
            known.join(", ")
        )
    })?;
    let task = Task {
        scene,
        skills,
        handle,
    };
    std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("--bag {}: {e}", dir.display()))?;
    let bags = EvaluationBags {
        dir: dir.clone(),
        task: &task,
        model: &model,
        errors: Mutex::new(Vec::new()),
    };
    let strategies = Strategy::runnable_on(state);
    // A bag already there is said before the evaluation runs, and never written over.
    for &strategy in &strategies {
        for e in 0..(seeds * episodes) as u64 {
            let path = bags.path(&Episode {
                strategy,
                sigma: state.config.sigma,
                max_skills: state.config.evaluation.max_skills,
                seed: e / episodes as u64,
                index: e % episodes as u64,
            });
            anyhow::ensure!(
                !path.exists(),
                "{}: the file exists already, and a bag is never written over",
                path.display()
            );
        }
    }
    let watch_for = |e: &Episode| -> Box<dyn Watch + '_> { bags.watch_for(e) };
    let result = eval::evaluate_watched(
        &task,
        state,
        &strategies,
        seeds,
        episodes,
        &|| {},
        &watch_for,
    )?;
    let errors = bags.errors.into_inner().unwrap_or_default();
    if let Some(first) = errors.first() {
        anyhow::bail!("{} bags not written: {first}", errors.len());
    }
    if args.json {
        println!("{}", serde_json::to_string(&result)?);
    } else {
        print!("{}", reskill::results::report::evaluation_text(&result));
        println!(
            "{} episodes' bags in {}",
            seeds * episodes * strategies.len(),
            dir.display()
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    reskill_nodes::ros::command("reskill evaluate", |_| run(args))
}
