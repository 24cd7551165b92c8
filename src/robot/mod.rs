//! The robot and the task: the simulated Panda and door, the arm's and the door's kinematics, the `Robot`
//! trait any arm implements, the waypoint skills, the 18-D world state, the door task, one
//! episode of it, and the simulated perception of the handle.

pub mod door;
pub mod episode;
pub mod hardware;
pub mod kinematics;
pub mod perception;
pub mod sim;
pub mod skills;
pub mod task;
pub mod world;
