//! The `reskill` command line.

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use reskill::config::{ConfigError, SceneConfig};
use reskill::rollout::{self, Summary};
use reskill::skills::SkillSet;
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

#[derive(clap::Args)]
struct ConfigArgs {
    /// Scene file (physics, controller, gripper, door, placement, handles, perception).
    #[arg(long, value_name = "FILE", default_value_os_t = SceneConfig::default_file())]
    scene: PathBuf,
    /// Nominal skills file.
    #[arg(long, value_name = "FILE", default_value_os_t = SkillSet::default_file())]
    skills: PathBuf,
}

#[derive(Subcommand)]
enum Command {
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

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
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
            let b = reskill::bench::sim(&scene, &skills, handle, episodes, threads as usize)?;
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
            eprintln!("error: {e:#}");
            if e.downcast_ref::<InputError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
