//! reskill: recovery-skill learning for a Franka Panda opening a latched door (MetaReSkill).

pub mod allocate;
pub mod bench;
pub mod cluster;
pub mod config;
pub mod discovery;
pub mod episode;
pub mod estimator;
pub mod eval;
pub mod features;
pub mod gaussian;
pub mod gmm;
pub mod graph;
pub mod heuristics;
pub mod hardware;
pub mod kinematics;
pub mod model;
pub mod precondition;
pub mod recovery;
pub mod report;
pub mod reps;
pub mod rollout;
pub mod sim;
pub mod skills;
pub mod task;
pub mod train;
pub mod world;
