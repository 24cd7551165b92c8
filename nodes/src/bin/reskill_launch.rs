//! `reskill launch`: starts reskill's node set and keeps it up (see `reskill_nodes::launch`).

use clap::Parser;
use reskill_nodes::launch::{self, NodeSet, Options};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Start reskill's nodes (reskill_sim, the state estimator, precondition monitor, failure
/// classifier, skill executor and recovery trainer), wait until they are up and matched,
/// restart any that dies, and stop them all on Ctrl-C or SIGTERM. With --train and/or
/// --evaluate, run that job through the nodes and stop.
#[derive(Parser, Debug)]
#[command(name = "reskill launch")]
struct Args {
    /// ROS 2 params file for every node (each reads its own section), after config/sim.yaml
    /// and config/nodes.yaml (and config/evaluation.yaml with --evaluate); may be repeated.
    #[arg(long)]
    params: Vec<PathBuf>,
    /// Model file the learning nodes start with (else they wait for one on /reskill/model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Do not start reskill_sim: the arm is a real Panda under franka_ros2 on this domain
    /// (adds config/no-sim.yaml: no sim reset); the wait for the set checks the cell.
    #[arg(long)]
    no_sim: bool,
    /// Folder for the nodes' logs (and the model --train writes).
    #[arg(long, default_value = "target/launch")]
    logs: PathBuf,
    /// Train recoveries with this profile through /reskill/train_recoveries first.
    #[arg(long)]
    train: Option<PathBuf>,
    /// Evaluate every strategy through /reskill/execute_task (and in-process, to compare).
    #[arg(long)]
    evaluate: bool,
    /// Seeds of the evaluation.
    #[arg(long, default_value_t = 2)]
    seeds: usize,
    /// Episodes per seed and strategy.
    #[arg(long, default_value_t = 15)]
    episodes: usize,
    /// With --evaluate: the executor records each episode into a bag in this folder
    /// (STRATEGY-SEED-EPISODE.mcap, the episode's facts in its metadata).
    #[arg(long, requires = "evaluate")]
    bag: Option<PathBuf>,
    /// The estimator takes the handle and hinge angles from the sim's ground truth (door
    /// sensing, config/door-sensing.yaml) instead of tracking them from the arm and the handle
    /// detector; to compare the two.
    #[arg(long, conflicts_with = "no_sim")]
    door_sensing: bool,
    /// The executor plans goals instead of running them (config/dry-run.yaml): each skill's
    /// waypoints on /reskill/planned_path (nav_msgs/Path) and the recovery it would choose in
    /// the goal's feedback and result; the arm is sent nothing.
    #[arg(long, conflicts_with_all = ["evaluate", "train"])]
    dry_run: bool,
    /// Seconds to wait for the set to be up and matched (with --no-sim, for the cell too:
    /// franka_ros2's state topics, a controller on the equilibrium pose, the handle detector).
    #[arg(long, default_value_t = 60.0, value_parser = positive_seconds)]
    wait: f64,
    /// Also serve what a viewer draws to the Foxglove app on this port (reskill view, on
    /// 127.0.0.1): open ws://127.0.0.1:PORT in Foxglove.
    #[arg(long, value_name = "PORT")]
    view: Option<u16>,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

fn run(args: Args, stop: &AtomicBool) -> anyhow::Result<()> {
    let started = Instant::now();
    let bin = std::env::current_exe()?
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default();
    let config = reskill::config::default_dir();
    let mut params = vec![config.join("sim.yaml"), config.join("nodes.yaml")];
    if args.evaluate {
        params.push(config.join("evaluation.yaml"));
    }
    if args.door_sensing {
        params.push(config.join("door-sensing.yaml"));
    }
    if args.no_sim {
        params.push(config.join("no-sim.yaml"));
    }
    if args.dry_run {
        params.push(config.join("dry-run.yaml"));
    }
    params.extend(args.params);
    let opts = Options {
        params,
        model: args.model.clone(),
        no_sim: args.no_sim,
        logs: args.logs.clone(),
        train: args.train.clone(),
        evaluate: args.evaluate.then_some((args.seeds, args.episodes)),
        view: args.view,
        bin,
    };
    anyhow::ensure!(
        !(args.evaluate && args.train.is_none() && args.model.is_none()),
        "--evaluate needs a model: --model FILE or --train PROFILE"
    );
    let mut set = NodeSet::start(&opts)?;
    set.wait_until_matched(&opts, Duration::from_secs_f64(args.wait), stop)?;
    println!(
        "reskill nodes up and matched in {:.1} s (logs in {}){}",
        started.elapsed().as_secs_f64(),
        opts.logs.display(),
        if opts.model.is_none() {
            "; no model loaded"
        } else {
            ""
        }
    );
    let mut model = opts.model.clone();
    if let Some(profile) = &opts.train {
        let out = opts.logs.join("model.json");
        launch::train(&mut set, profile, &out, stop)?;
        model = Some(out);
    }
    if let (Some((seeds, episodes)), Some(model)) = (opts.evaluate, &model) {
        println!(
            "evaluating every strategy through /reskill/execute_task ({seeds} seeds x {episodes} episodes each)"
        );
        let compared = launch::evaluate(
            &mut set,
            model,
            (seeds, episodes),
            args.bag.as_deref(),
            stop,
        )?;
        let table = launch::table(&compared) + "\n" + &launch::confusion_table(&compared);
        println!("\n{table}");
        std::fs::write(opts.logs.join("evaluation.md"), &table)?;
        std::fs::write(
            opts.logs.join("evaluation.json"),
            serde_json::to_string_pretty(&launch::json(&compared))?,
        )?;
        println!(
            "model {}, logs and evaluation.md/.json in {}; {:.0} s in all",
            model.display(),
            opts.logs.display(),
            started.elapsed().as_secs_f64()
        );
    }
    if opts.train.is_none() && !args.evaluate {
        while !stop.load(Ordering::Relaxed) {
            set.watch()?;
            std::thread::sleep(Duration::from_millis(200));
        }
        println!("stopping the nodes");
    }
    set.stop();
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    // A job keeps DDS on this machine unless told otherwise: it needs no other host.
    if (args.train.is_some() || args.evaluate)
        && std::env::var_os("ROS_AUTOMATIC_DISCOVERY_RANGE").is_none()
    {
        // SAFETY: before any thread starts.
        unsafe { std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST") };
    }
    reskill_nodes::ros::command("reskill launch", |stop| run(args, stop))
}
