//! The `reskill` command line.

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use reskill::cli::{ConfigArgs, EvaluateArgs};
use reskill::config::{ConfigError, SceneConfig};
use reskill::farm::{Local, TaskFiles};
use reskill::method::model::Model;
use reskill::method::train::{self, AllocatorName, TrainConfig};
use reskill::results::eval;
use reskill::results::policy::Strategy;
use reskill::results::rollout::{self, Summary};
use reskill::robot::skills::SkillSet;
use reskill::robot::task::Task;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "reskill",
    version,
    about = "Recovery-skill learning for a Franka Panda opening a latched door (MetaReSkill)",
    long_about = "reskill simulates a Franka Panda opening a latched door with a lever handle \
                  (rapier physics) and learns recovery skills for the failures of its nominal \
                  skills. Configuration lives in config/ (scene.yaml, skills.yaml)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start reskill's ROS 2 node set (the simulated Panda unless --no-sim, the state
    /// estimator, precondition monitor, failure classifier, skill executor and recovery
    /// trainer), keep it up and stop it on Ctrl-C; with --train/--evaluate, run the main job
    /// through the nodes. `reskill launch --help` lists its options (it runs reskill_launch,
    /// built beside reskill).
    #[command(disable_help_flag = true)]
    Launch {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Record reskill's topics over DDS into a rosbag2-format MCAP bag. `reskill record --help`
    /// lists its options (it runs reskill_record, built beside reskill).
    #[command(disable_help_flag = true)]
    Record {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Serve what a viewer draws (robot, frames, markers) to the Foxglove app over a WebSocket,
    /// for a browser with no ROS. `reskill view --help` lists its options (it runs reskill_view).
    #[command(disable_help_flag = true)]
    View {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Publish a rosbag2-format MCAP bag over DDS, with /clock and the recorded QoS. `reskill
    /// play --help` lists its options (it runs reskill_play, built beside reskill).
    #[command(disable_help_flag = true)]
    Play {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Replay a bag's beliefs through a model's precondition monitor and failure classifier,
    /// without DDS. `reskill replay --help` lists its options (it runs reskill_replay).
    #[command(disable_help_flag = true)]
    Replay {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Run the nominal skills open-loop under handle-position uncertainty and report the success
    /// rate (with its 95 % Wilson interval), failures by kind and the mean cost.
    Rollout {
        /// Number of episodes.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
        episodes: u64,
        /// Standard deviation of the handle position estimate per axis (m); default from the scene.
        #[arg(long, allow_negative_numbers = true)]
        sigma: Option<f64>,
        /// Random seed: the same seed gives the same episodes whatever the thread count.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Handle variant (see the scene's `handles`); default from the scene.
        #[arg(long)]
        handle: Option<String>,
        /// Worker threads (default: all cores).
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
        threads: Option<u16>,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// Learn recovery skills: chain preconditions, discover and cluster failures, then spend the
    /// budget of REPS queries on the recoveries the allocator picks. Checkpoints after every
    /// query; `--resume` continues a killed run and ends with the same model.
    Train {
        /// Training profile (config/train.yaml is `quick`, config/train-paper.yaml is `paper`).
        #[arg(long, value_name = "FILE", default_value_os_t = TrainConfig::default_file())]
        config: PathBuf,
        /// Model file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Allocator: metareskill, round-robin or ucb (default from the profile).
        #[arg(long)]
        allocator: Option<AllocatorName>,
        /// Budget in REPS queries (default from the profile).
        #[arg(long)]
        budget: Option<usize>,
        /// Random seed (default from the profile).
        #[arg(long)]
        seed: Option<u64>,
        /// Let the allocator plan over the hand-engineered edges too (the profile's
        /// `graph: heuristic_edges: true`).
        #[arg(long)]
        heuristic_edges: bool,
        /// Continue from the checkpoint next to --out.
        #[arg(long)]
        resume: bool,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
        /// Run the rollouts on the Ray cluster at this address (host:port of its head), through
        /// the reskill Python package's driver (RESKILL_PYTHON names its interpreter): the same
        /// model, byte for byte.
        #[arg(long, value_name = "ADDRESS")]
        ray: Option<String>,
        #[command(flatten)]
        task: ConfigArgs,
    },
    /// Evaluate a model with the paper's protocol for every strategy: learned recovery, learned
    /// with the heuristics as edges of its graph, the paper's heuristics (retry, recover-to-prev,
    /// recover-to-start), the learned fixed-target ablations (learned-to-prev, learned-to-start),
    /// no-recovery and open-loop; learned and learned+heuristics against each other strategy
    /// paired by episode, and where each recovers.
    Evaluate(EvaluateArgs),
    /// Write the results table (Markdown) and plots (SVG): VoF against REPS queries per
    /// allocator, and the queries spent per recovery.
    Report {
        /// Trained model files (any allocators and seeds).
        #[arg(long, value_name = "FILE", num_args = 1.., required = true)]
        models: Vec<PathBuf>,
        /// An evaluation saved from `reskill evaluate --json`.
        #[arg(long, value_name = "FILE")]
        evaluation: Option<PathBuf>,
        /// Directory for results.md, vof.svg and allocation.svg.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Also draw each model's skill graph (as the paper's Fig. 1) into DIR/STEM-graph.svg
        /// and DIR/STEM-graph.dot (Graphviz), STEM the model file's name.
        #[arg(long)]
        graph: bool,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Simulator speed: steps per CPU second, real-time factor, CPU time per open-loop episode,
    /// speed-up on several threads, peak memory.
    Sim {
        /// Episodes per measurement.
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        episodes: u64,
        /// Threads for the parallel measurement.
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=1024))]
        threads: u16,
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        config: ConfigArgs,
    },
}

/// A failure caused by the user's input: exit status 2.
#[derive(Debug, thiserror::Error)]
enum InputError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Model(#[from] reskill::method::model::ModelError),
    #[error("{0}")]
    Flag(String),
}

fn load(config: &ConfigArgs) -> Result<(SceneConfig, SkillSet), InputError> {
    let scene = SceneConfig::load(&config.scene)?;
    let skills = SkillSet::load(&config.skills, &scene)?;
    Ok((scene, skills))
}

fn handle<'a>(
    scene: &'a SceneConfig,
    name: Option<&str>,
) -> Result<&'a reskill::config::HandleVariant, InputError> {
    let name = name.unwrap_or(&scene.default_handle);
    scene.handle(name).ok_or_else(|| {
        let known: Vec<&str> = scene.handles.iter().map(|h| h.name.as_str()).collect();
        InputError::Flag(format!(
            "--handle {name}: unknown handle (known: {})",
            known.join(", ")
        ))
    })
}

fn progress(len: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} episodes (eta {eta})",
        )
        .expect("the progress template is valid"),
    );
    bar
}

fn task(config: &ConfigArgs, handle_name: &str) -> Result<Task, InputError> {
    let (scene, skills) = load(config)?;
    let handle = handle(&scene, Some(handle_name))?.clone();
    Ok(Task {
        scene,
        skills,
        handle,
    })
}

/// Runs `exe`, built beside this one, with `args`: the nodes live in the ROS side of the
/// workspace, and the learning stack has no ROS.
fn ros_command(exe: &str, args: Vec<std::ffi::OsString>) -> anyhow::Result<()> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe()?.with_file_name(exe);
    let e = std::process::Command::new(&exe).args(args).exec();
    Err(anyhow::anyhow!(
        "{}: {e} (cargo build --release builds it beside reskill)",
        exe.display()
    ))
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Launch { args } => return ros_command("reskill_launch", args),
        Command::Record { args } => return ros_command("reskill_record", args),
        Command::View { args } => return ros_command("reskill_view", args),
        Command::Play { args } => return ros_command("reskill_play", args),
        Command::Replay { args } => return ros_command("reskill_replay", args),
        Command::Train {
            config,
            out,
            allocator,
            budget,
            seed,
            heuristic_edges,
            resume,
            json,
            ray,
            task: task_args,
        } => {
            let overrides = train::Overrides {
                allocator,
                budget,
                seed,
                heuristic_edges,
            };
            let cfg = TrainConfig::load_with(&config, &overrides).map_err(InputError::from)?;
            let task = task(&task_args, &cfg.handle)?;
            let bar = progress(cfg.allocation.budget as u64, json);
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} REPS queries {msg}",
                )
                .expect("the progress template is valid"),
            );
            bar.set_message("(chaining preconditions, discovering failures)");
            let start = std::time::Instant::now();
            let mut timing = Vec::new();
            let mut on_round = |log: &train::RoundLog, wall| {
                bar.set_position(log.query as u64 + 1);
                bar.set_message(format!("VoF {:.3}", log.vof));
                timing.push(wall);
                std::ops::ControlFlow::Continue(())
            };
            let state = match &ray {
                Some(address) => {
                    let files = TaskFiles::read(&task_args.scene, &task_args.skills, &cfg.handle)
                        .map_err(InputError::from)?;
                    reskill::ray::train(address, files, &cfg, &out, resume, &mut on_round)
                }
                None => train::train(&Local, &task, &cfg, &out, resume, &mut on_round),
            };
            bar.finish_and_clear();
            let state = state?;
            let mut summary = state.summary();
            summary["model"] = serde_json::json!(out);
            summary["query_wall_s"] = serde_json::json!(timing);
            summary["wall_s"] = serde_json::json!(start.elapsed().as_secs_f64());
            summary["peak_rss_mib"] = serde_json::json!(reskill::results::bench::process_usage().1);
            if json {
                println!("{summary}");
            } else {
                println!("model written to {}", out.display());
                let acc: Vec<String> = state
                    .chain
                    .preconditions
                    .iter()
                    .zip(&state.chain.holdout_accuracy)
                    .map(|(p, a)| format!("{} {:.1} %", p.name, 100.0 * a))
                    .collect();
                println!("preconditions (held-out accuracy): {}", acc.join(", "));
                println!(
                    "failures: {} discovered, {} failure modes",
                    state.discovery.failures.len(),
                    state.failure_modes.len()
                );
                println!(
                    "VoF {:.3} -> {:.3} over {} REPS queries",
                    summary["initial_vof"],
                    summary["vof"],
                    state.log.len()
                );
                // Wall times are known for the queries this process ran (all but resumed ones).
                let first_timed = state.log.len() - timing.len();
                for (n, l) in state.log.iter().enumerate() {
                    let wall = n
                        .checked_sub(first_timed)
                        .map_or(String::new(), |t| format!(", {:.1} s", timing[t]));
                    println!(
                        "  query {:3} (budget used {}): recovery ({}, {}) q {:.2} -> {:.2} (upper {:.2}) VoF {:.3}{wall}",
                        l.query,
                        l.query + 1,
                        l.failure_mode,
                        l.target,
                        l.q_before,
                        l.q,
                        l.q_upper,
                        l.vof
                    );
                }
            }
        }
        // Bags are written with the node set's message types, on the ROS side: it gets the
        // arguments as they were given.
        Command::Evaluate(EvaluateArgs { bag: Some(_), .. }) => {
            return ros_command("reskill_evaluate", std::env::args_os().skip(2).collect());
        }
        Command::Evaluate(EvaluateArgs {
            model,
            seeds,
            episodes,
            handle: name,
            json,
            bag: None,
            ray,
            task: task_args,
        }) => {
            let model_file = model;
            let model = Model::load_complete(&model_file).map_err(InputError::from)?;
            let state = model.state;
            let seeds = seeds.unwrap_or(state.config.evaluation.seeds);
            let episodes = episodes.unwrap_or(state.config.evaluation.episodes);
            if seeds == 0 || episodes == 0 {
                return Err(
                    InputError::Flag("--seeds and --episodes must be at least 1".into()).into(),
                );
            }
            let task = task(&task_args, name.as_deref().unwrap_or(&state.config.handle))?;
            let strategies = Strategy::runnable_on(&state);
            if !strategies.contains(&Strategy::LearnedWithHeuristics) {
                eprintln!(
                    "note: learned+heuristics not evaluated: {} has no hand-engineered edges in its skill graph (train it again to have them)",
                    model_file.display()
                );
            }
            let result = match &ray {
                Some(address) => {
                    let files =
                        TaskFiles::read(&task_args.scene, &task_args.skills, &task.handle.name)
                            .map_err(InputError::from)?;
                    reskill::ray::evaluate(
                        address,
                        files,
                        &model_file,
                        &strategies,
                        seeds,
                        episodes,
                    )
                    .map_err(|e| anyhow::anyhow!(e))?
                }
                None => {
                    let bar = progress((seeds * episodes * strategies.len()) as u64, json);
                    let result =
                        eval::evaluate(&task, &state, &strategies, seeds, episodes, &|| bar.inc(1));
                    bar.finish_and_clear();
                    result?
                }
            };
            if json {
                println!("{}", serde_json::to_string(&result)?);
            } else {
                print!("{}", reskill::results::report::evaluation_text(&result));
            }
        }
        Command::Report {
            models,
            evaluation,
            out,
            graph,
        } => {
            let mut runs = Vec::new();
            let mut pictures = Vec::new();
            for m in &models {
                let model = Model::load_complete(m).map_err(InputError::from)?;
                let stem = m
                    .file_stem()
                    .map_or("model".into(), |s| s.to_string_lossy());
                runs.push(reskill::results::report::Run::of(&stem, &model.state));
                if graph {
                    let values = model.state.graph.value_iteration().map_err(|e| {
                        InputError::Flag(format!("{}: its skill graph: {e}", m.display()))
                    })?;
                    pictures.push((
                        format!("{stem}-graph"),
                        reskill::results::graph_picture::svg(&model.state, &values),
                        reskill::results::graph_picture::dot(&model.state, &values),
                    ));
                }
            }
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            for (name, svg, dot) in &pictures {
                std::fs::write(out.join(format!("{name}.svg")), svg)?;
                std::fs::write(out.join(format!("{name}.dot")), dot)?;
            }
            let mut md = String::from("# reskill results\n\n");
            if let Some(e) = evaluation {
                let text = reskill::input::read_text(&e, reskill::input::EVALUATION)
                    .with_context(|| format!("reading {}", e.display()))?;
                let eval: reskill::results::eval::Evaluation = serde_json::from_str(&text)
                    .map_err(|err| {
                        InputError::Flag(format!(
                            "{}: not an evaluation from `reskill evaluate --json`: {err}",
                            e.display()
                        ))
                    })?;
                md.push_str(&reskill::results::report::results_table(&eval));
                md.push('\n');
                md.push_str(&reskill::results::report::paired_table(&eval));
                md.push('\n');
                md.push_str(&reskill::results::report::recovery_tables(&eval));
                md.push('\n');
            }
            md.push_str(&reskill::results::report::runs_table(&runs));
            md.push('\n');
            md.push_str(&reskill::results::report::comparison_table(&runs));
            md.push_str("\n![VoF](vof.svg)\n\n![allocation](allocation.svg)\n");
            std::fs::write(out.join("results.md"), &md)?;
            std::fs::write(
                out.join("vof.svg"),
                reskill::results::report::vof_plot(&runs),
            )?;
            std::fs::write(
                out.join("allocation.svg"),
                reskill::results::report::allocation_plot(&runs),
            )?;
            print!("{md}");
        }
        Command::Rollout {
            episodes,
            sigma,
            seed,
            handle: name,
            threads,
            json,
            config,
        } => {
            let (scene, skills) = load(&config)?;
            let handle = handle(&scene, name.as_deref())?;
            let sigma = sigma.unwrap_or(scene.perception.sigma);
            if !sigma.is_finite() || !(0.0..=0.5).contains(&sigma) {
                return Err(InputError::Flag(format!(
                    "--sigma {sigma}: must be a number within [0, 0.5] m"
                ))
                .into());
            }
            let mut pool = rayon::ThreadPoolBuilder::new();
            if let Some(t) = threads {
                pool = pool.num_threads(t as usize);
            }
            let pool = pool.build().context("starting the worker threads")?;
            let bar = progress(episodes, json);
            let result = pool.install(|| {
                rollout::open_loop(&scene, &skills, handle, sigma, seed, episodes, &|| {
                    bar.inc(1)
                })
            });
            bar.finish_and_clear();
            let summary = Summary::of(&result?);
            if json {
                let mut v = serde_json::to_value(&summary)?;
                v["handle"] = handle.name.clone().into();
                v["sigma"] = sigma.into();
                v["seed"] = seed.into();
                println!("{v}");
            } else {
                println!(
                    "open loop: handle {}, sigma {sigma:.3} m, {} episodes, seed {seed}",
                    handle.name, summary.episodes
                );
                println!(
                    "success {:.1} % ({} of {}; 95 % interval {:.1}-{:.1} %)",
                    100.0 * summary.success_rate,
                    summary.successes,
                    summary.episodes,
                    100.0 * summary.success_ci95[0],
                    100.0 * summary.success_ci95[1]
                );
                let failures: Vec<String> = summary
                    .failures
                    .iter()
                    .map(|(k, n)| format!("{k} {n}"))
                    .collect();
                println!("failures: {}", failures.join(", "));
                println!("mean cost {:.3} m", summary.mean_cost_m);
            }
        }
        Command::Bench {
            what:
                BenchCommand::Sim {
                    episodes,
                    threads,
                    json,
                    config,
                },
        } => {
            let (scene, skills) = load(&config)?;
            let handle = handle(&scene, None)?;
            let b =
                reskill::results::bench::sim(&scene, &skills, handle, episodes, threads as usize)?;
            if json {
                println!("{}", serde_json::to_string(&b)?);
            } else {
                println!(
                    "simulator benchmark: {} open-loop episodes, physics dt {} s",
                    b.episodes, b.physics_dt_s
                );
                println!(
                    "  {:.0} physics steps per CPU second (one thread)",
                    b.steps_per_cpu_second
                );
                println!("  {:.0}x real time (one thread)", b.real_time_factor);
                println!("  {:.4} s CPU per episode", b.cpu_s_per_episode);
                println!(
                    "  {:.2}x speed-up on {} threads",
                    b.parallel_speedup, b.threads
                );
                println!("  peak memory {:.1} MiB", b.peak_rss_mib);
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", reskill::cli::error_message(&e));
            if e.downcast_ref::<InputError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
