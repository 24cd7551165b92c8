//! MetaReSkill, in the order it runs: the features learned over, the densities (Gaussian,
//! GMM), precondition chaining, failure discovery, failure modes, the skill graph and its value
//! of failures, the hand-engineered recoveries it can hold as edges, REPS, kNN recoveries, the
//! allocation of REPS queries, the training loop and the model file it ends with.

pub mod allocate;
pub mod cluster;
pub mod discovery;
pub mod features;
pub mod gaussian;
pub mod gmm;
pub mod graph;
pub mod heuristics;
pub mod model;
pub mod precondition;
pub mod recovery;
pub mod reps;
pub mod train;
