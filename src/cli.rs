//! Command-line arguments `reskill` shares with the executables it runs on the ROS side, and
//! the error line they all print.

use crate::config::SceneConfig;
use crate::robot::skills::SkillSet;
use std::path::PathBuf;

/// Where the task's configuration comes from.
#[derive(clap::Args, Debug)]
pub struct ConfigArgs {
    /// Scene file (physics, controller, gripper, door, placement, handles, perception).
    #[arg(long, value_name = "FILE", default_value_os_t = SceneConfig::default_file())]
    pub scene: PathBuf,
    /// Nominal skills file.
    #[arg(long, value_name = "FILE", default_value_os_t = SkillSet::default_file())]
    pub skills: PathBuf,
}

/// Evaluate a model with the paper's protocol for every strategy: learned recovery, learned with
/// the heuristics as edges of its graph, the paper's heuristics (retry, recover-to-prev,
/// recover-to-start), the learned fixed-target ablations (learned-to-prev, learned-to-start),
/// no-recovery and open-loop; learned and learned+heuristics against each other strategy paired
/// by episode, and where each recovers.
#[derive(clap::Args, Debug)]
pub struct EvaluateArgs {
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Seeds (default from the model's profile).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Episodes per seed (default from the model's profile).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Evaluate on another handle variant than the one trained on.
    #[arg(long)]
    pub handle: Option<String>,
    #[arg(long)]
    pub json: bool,
    /// Also write every episode into a rosbag2 MCAP bag in this folder
    /// (STRATEGY-SEED-EPISODE.mcap, with the node set's topics and the episode's facts in its
    /// metadata; a bag already there is an error). It runs reskill_evaluate, built beside
    /// reskill.
    #[arg(long, value_name = "DIR")]
    pub bag: Option<PathBuf>,
    /// Run the episodes on the Ray cluster at this address (host:port of its head), through the
    /// reskill Python package's driver (RESKILL_PYTHON names its interpreter): the same result,
    /// bit for bit.
    #[arg(long, value_name = "ADDRESS", conflicts_with = "bag")]
    pub ray: Option<String>,
    #[command(flatten)]
    pub task: ConfigArgs,
}

/// An error as `reskill` and its executables print it: the error, then each cause its text does
/// not already end with. reskill's errors end their own message with their cause, so a chain
/// printer (`{:#}`) would print that cause twice; a cause added by `anyhow::Context` is kept.
pub fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain() {
        let cause = cause.to_string();
        if message.ends_with(&cause) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&cause);
    }
    message
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigError;

    #[test]
    fn an_error_names_each_cause_once() {
        let missing = std::path::Path::new("/nonexistent/scene.yaml");
        let e = anyhow::Error::from(SceneConfig::load(missing).unwrap_err());
        assert!(matches!(
            e.downcast_ref::<ConfigError>(),
            Some(ConfigError::Read { .. })
        ));
        let m = error_message(&e.context("loading the task"));
        assert!(
            m.starts_with("loading the task: /nonexistent/scene.yaml: cannot read: "),
            "{m}"
        );
        assert_eq!(m.matches("(os error 2)").count(), 1, "{m}");
        // A cause the message does not end with is printed after it.
        let e = anyhow::Error::from(std::io::Error::other("disk full")).context("writing out.json");
        assert_eq!(error_message(&e), "writing out.json: disk full");
    }
}
