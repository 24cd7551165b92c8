//! The evaluation and its results: each strategy's choice of skill (learned, the hand-engineered
//! heuristics, or both in one graph), the paper's evaluation protocol, paired statistics, the
//! reports, the skill graph's picture, open-loop rollouts, the simulator benchmark, and the watch
//! that sees an episode step by step.

pub mod bench;
pub mod eval;
pub mod graph_picture;
pub mod policy;
pub mod report;
pub mod rollout;
pub mod stats;
pub mod watch;
