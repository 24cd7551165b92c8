//! reskill: recovery-skill learning for a Franka Panda opening a latched door (MetaReSkill).
//!
//! Three parts, each a folder: [`robot`] (the arm, the door and the task the method learns on),
//! [`method`] (MetaReSkill, in the order it runs) and [`results`] (the strategies, their
//! evaluation and what is reported); [`config`] and [`input`] are the files all of them read.

pub mod cli;
pub mod config;
pub mod input;
pub mod method;
pub mod results;
pub mod robot;
