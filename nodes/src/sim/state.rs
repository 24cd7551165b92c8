//! What the simulated arm and world publish at an instant: the arm's state (joints, fingers,
//! TCP pose) and the ground truth of the world, for the judge.

use crate::ros::pose::to_pose;
use reskill::robot::hardware::Robot;
use reskill::robot::sim::Sim;
use reskill::robot::world;
use reskill_msgs::geometry_msgs::PoseStamped;
use reskill_msgs::reskill_msgs::WorldState;
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::Header;

/// What the arm publishes at an instant: its joint states, its fingers' and its TCP pose.
pub struct ArmState {
    pub joints: JointState,
    pub fingers: JointState,
    pub tcp: PoseStamped,
}

impl ArmState {
    pub fn of(sim: &Sim, joint_names: &[String], finger_names: &[String], header: &Header) -> Self {
        let state = |name: &[String], position: Vec<f64>| JointState {
            header: header.clone(),
            name: name.to_vec(),
            position,
            velocity: vec![],
            effort: vec![],
        };
        let finger = sim.gripper_width() / 2.0;
        ArmState {
            joints: state(joint_names, sim.measured_joints().to_vec()),
            fingers: state(finger_names, vec![finger, finger]),
            tcp: PoseStamped {
                header: header.clone(),
                pose: to_pose(&sim.measured_tcp()),
            },
        }
    }
}

/// The ground truth of `sim` in the episode (`seed`, `index`) on `handle`.
pub fn truth(sim: &Sim, header: Header, handle: &str, seed: u64, index: u64) -> WorldState {
    WorldState {
        header,
        names: world::NAMES.map(str::to_string),
        state: sim.world_state().0,
        seed,
        episode: index,
        handle: handle.to_string(),
        door_open: sim.hinge_angle() >= sim.scene().door.success_angle,
    }
}
