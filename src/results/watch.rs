//! What an in-process evaluation episode shows as it runs: every physics step, every command to
//! the arm, every belief a skill is chosen on, every skill's start and end, the task's start and
//! end. `reskill evaluate --bag` writes it into a bag with the node set's topics.

use crate::results::policy::{Choice, Strategy};
use crate::robot::hardware::Robot;
use crate::robot::kinematics::Joints;
use crate::robot::sim::Sim;
use crate::robot::task::Belief;
use nalgebra::Isometry3;
use std::convert::Infallible;

/// Sees an episode; every method does nothing unless a watcher says otherwise.
pub trait Watch {
    /// The task starts (after the episode's reset) with `strategy`.
    fn started(&mut self, _sim: &Sim, _strategy: Strategy) {}
    /// A physics step has run.
    fn step(&mut self, _sim: &Sim) {}
    /// The equilibrium pose the arm is sent to.
    fn command(&mut self, _sim: &Sim, _target: &Isometry3<f64>) {}
    /// The belief the next skill is chosen on, after `actions` robot actions, with the
    /// estimate's sigma (m).
    fn belief(&mut self, _sim: &Sim, _belief: &Belief, _actions: u32, _sigma: f64) {}
    /// A skill starts or ends.
    fn skill(&mut self, _sim: &Sim, _choice: &Choice, _start: bool) {}
    /// The task ends, the door open or not.
    fn ended(&mut self, _sim: &Sim, _strategy: Strategy, _open: bool) {}
}

/// The watcher that sees nothing.
impl Watch for () {}

/// The simulator as the skills drive it, showing each step and command to `watch`. It steps as
/// the simulator's own `advance` does, so an episode is the same watched or not.
pub struct Watched<'a> {
    pub sim: &'a mut Sim,
    pub watch: &'a mut dyn Watch,
}

impl Robot for Watched<'_> {
    type Error = Infallible;

    fn tcp_pose(&self) -> Isometry3<f64> {
        Robot::tcp_pose(self.sim)
    }

    fn joints(&self) -> Joints {
        Robot::joints(self.sim)
    }

    fn gripper_width(&self) -> f64 {
        Robot::gripper_width(self.sim)
    }

    fn set_tcp_target(&mut self, target: Isometry3<f64>) {
        Robot::set_tcp_target(self.sim, target);
        self.watch.command(self.sim, &target);
    }

    fn gripper_move(&mut self, width: f64, speed: f64) {
        Robot::gripper_move(self.sim, width, speed);
    }

    fn gripper_grasp(&mut self, width: f64, speed: f64, force: f64) {
        Robot::gripper_grasp(self.sim, width, speed, force);
    }

    fn advance(&mut self, duration: f64) -> Result<(), Infallible> {
        let dt = self.sim.scene().physics.dt;
        for _ in 0..(duration / dt).round() as usize {
            self.sim.step();
            self.watch.step(self.sim);
        }
        Ok(())
    }

    fn time(&self) -> f64 {
        Robot::time(self.sim)
    }
}
