//! reskill: recovery-skill learning for a Franka Panda opening a latched door (MetaReSkill).
//!
//! Three parts, each a folder: [`robot`] (the arm, the door and the task the method learns on),
//! [`method`] (MetaReSkill, in the order it runs) and [`results`] (the strategies, their
//! evaluation and what is reported); [`config`] and [`input`] are the files all of them read, and
//! [`farm`] is where training's and evaluation's episodes run (this machine, or a Ray cluster
//! through [`ray`]).

pub mod cli;
pub mod config;
pub mod farm;
pub mod input;
pub mod method;
pub mod ray;
pub mod results;
pub mod robot;
