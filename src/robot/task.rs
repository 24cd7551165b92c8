//! The door task as the learning stack sees it: a scene, the nominal skills and a handle, and the
//! moves the strategies are made of (perceive the handle, run a nominal skill on an estimate,
//! run a learned recovery or one of the paper's hand-engineered ones).

use crate::config::{HandleVariant, SceneConfig};
use crate::robot::door::grasp_point_in_door;
use crate::robot::episode::sample_placement;
use crate::robot::hardware::Robot;
use crate::robot::kinematics;
use crate::robot::perception::{SimulatedEstimator, handle_frame};
use crate::robot::sim::{DoorPlacement, Sim, SimError};
use crate::robot::skills::{self, RECOVERY_DIM, Skill, SkillSet};
use crate::robot::world::{self, WorldState};
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::Rng;

/// Everything needed to set up and act in an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub scene: SceneConfig,
    pub skills: SkillSet,
    pub handle: HandleVariant,
}

/// What the robot believes: the true state with the handle where the estimate puts it.
#[derive(Clone, Copy, Debug)]
pub struct Belief {
    pub state: WorldState,
    pub frame: Isometry3<f64>,
}

impl Belief {
    /// The handle frame where the handle is believed to be now (the frame the state's features
    /// are measured in), rather than at rest.
    pub fn current_handle_frame(&self) -> Isometry3<f64> {
        let handle = Vector3::from(self.state.handle());
        Isometry3::from_parts(Translation3::from(handle), self.frame.rotation)
    }
}

impl Task {
    /// A fresh episode: a random door placement drawn from `rng`.
    pub fn new_sim<R: Rng + ?Sized>(&self, rng: &mut R) -> Result<Sim, SimError> {
        let placement = sample_placement(&self.scene, rng);
        Sim::new(&self.scene, &self.handle, placement)
    }

    /// Perceives the handle with the estimator's current noise. One error offsets both what the
    /// robot believes of the handle now and the handle's rest pose the skills are anchored at.
    pub fn perceive<R: Rng + ?Sized>(
        &self,
        sim: &Sim,
        estimator: &SimulatedEstimator,
        rng: &mut R,
    ) -> Belief {
        let truth = sim.handle_position();
        let error = estimator.estimate(&truth, rng) - truth;
        let mut state = sim.world_state();
        state.0[world::HANDLE..world::HANDLE + 3].copy_from_slice((truth + error).as_slice());
        Belief {
            state,
            frame: handle_frame(&sim.door_frame(), &(sim.handle_rest_position() + error)),
        }
    }

    /// The exact belief (training uses the exact state, as the authors do).
    pub fn exact(&self, sim: &Sim) -> Belief {
        Belief {
            state: sim.world_state(),
            frame: handle_frame(&sim.door_frame(), &sim.handle_rest_position()),
        }
    }

    /// The belief a state estimate stands for: the handle frame anchored where the estimated
    /// handle would be at rest, from the door's yaw and the handle and hinge angles in the state
    /// (what a robot that perceives the handle, not its rest pose, has). With the true state it
    /// is the exact belief; an error in the estimate moves the frame by the same vector, as
    /// `perceive` moves it.
    pub fn belief(&self, state: WorldState) -> Belief {
        let yaw = state.0[world::DOOR_YAW];
        let door = DoorPlacement {
            position: [0.0; 3],
            yaw,
        }
        .frame();
        let g = |hinge, turn| grasp_point_in_door(&self.scene.door, &self.handle, hinge, turn);
        let moved = g(state.hinge_angle(), state.handle_angle()) - g(0.0, 0.0);
        let rest = Vector3::from(state.handle()) - door.rotation * moved;
        Belief {
            state,
            frame: handle_frame(&door, &rest),
        }
    }

    /// Runs nominal skill `i` relative to the believed handle frame.
    pub fn run_nominal<R: Robot + ?Sized>(
        &self,
        robot: &mut R,
        i: usize,
        belief: &Belief,
    ) -> Result<(), R::Error> {
        skills::execute(
            robot,
            &self.skills.nominal[i],
            &belief.frame,
            &self.skills.timing,
            &self.scene.gripper,
        )
    }

    /// Runs a skill that does not refer to the handle.
    pub fn run_unanchored<R: Robot + ?Sized>(
        &self,
        robot: &mut R,
        skill: &Skill,
    ) -> Result<(), R::Error> {
        skills::execute(
            robot,
            skill,
            &Isometry3::identity(),
            &self.skills.timing,
            &self.scene.gripper,
        )
    }

    /// Runs a recovery skill with parameters `theta` from the current TCP pose.
    pub fn run_recovery<R: Robot + ?Sized>(
        &self,
        robot: &mut R,
        theta: &[f64; RECOVERY_DIM],
    ) -> Result<(), R::Error> {
        self.run_unanchored(robot, &Skill::recovery("recovery", theta))
    }

    /// The TCP pose every episode starts from.
    pub fn start_pose(&self) -> Isometry3<f64> {
        kinematics::tcp_pose(&self.scene.start_joints)
    }

    /// Moves the TCP by `offset` (in its own frame) before anything else happens: used to vary
    /// the states the first skill starts from.
    pub fn displace_tcp(&self, sim: &mut Sim, offset: Vector3<f64>) {
        let t = &self.skills.timing;
        let target = sim.tcp_target() * Isometry3::translation(offset.x, offset.y, offset.z);
        sim.set_tcp_target(target);
        let Ok(()) = sim.advance(t.move_time + t.settle_time);
    }

    /// Whether the door is open (the true task success).
    pub fn door_open(&self, sim: &Sim) -> bool {
        sim.hinge_angle() >= self.scene.door.success_angle
    }
}
