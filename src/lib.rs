//! reskill: recovery-skill learning for a Franka Panda opening a latched door (MetaReSkill).

pub mod bench;
pub mod config;
pub mod episode;
pub mod estimator;
pub mod hardware;
pub mod kinematics;
pub mod rollout;
pub mod sim;
pub mod skills;
pub mod world;
