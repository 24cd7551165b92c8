//! The Panda in rapier: loaded from the URDF into a multibody, with torque-limited joint motors
//! on the arm and force-limited finger motors coupled into a parallel gripper.

use crate::config::{ControllerConfig, GripperConfig};
use crate::robot::kinematics::{EFFORT, Joints, N_JOINTS};
use rapier3d::prelude::*;
use rapier3d_urdf::urdf_rs::{self, Collision, Geometry};
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};

/// The URDF shipped with reskill (assets/panda.urdf).
pub const PANDA_URDF: &str = include_str!("../../../assets/panda.urdf");

/// Collision group of the robot's colliders.
pub const ROBOT_GROUP: Group = Group::GROUP_1;
/// Collision group of the door's colliders.
pub const DOOR_GROUP: Group = Group::GROUP_2;

/// Handles of the Panda inside the physics sets.
#[derive(Clone, Debug)]
pub struct Panda {
    /// Any joint of the arm: it names the robot's multibody.
    pub multibody: MultibodyJointHandle,
    /// Multibody link ids of the arm joints and the fingers.
    arm_links: [usize; N_JOINTS],
    finger_links: [usize; 2],
    pub hand_body: RigidBodyHandle,
    pub finger_colliders: [ColliderHandle; 2],
}

/// Errors in building the robot from its URDF.
#[derive(Debug, thiserror::Error)]
pub enum PandaError {
    #[error("panda URDF: {0}")]
    Urdf(String),
    #[error("panda URDF: missing {0}")]
    Missing(&'static str),
}

impl Panda {
    /// Loads the URDF into the sets, fixed at the world origin.
    pub fn build(
        urdf: &str,
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        multibodies: &mut MultibodyJointSet,
        gripper: &GripperConfig,
    ) -> Result<Self, PandaError> {
        let options = UrdfLoaderOptions {
            make_roots_fixed: true,
            // The real arm compensates gravity; so does the simulated one.
            rigid_body_blueprint: RigidBodyBuilder::dynamic()
                .gravity_scale(0.0)
                .can_sleep(false),
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(gripper.friction as Real)
                .collision_groups(InteractionGroups::new(
                    ROBOT_GROUP,
                    DOOR_GROUP,
                    InteractionTestMode::And,
                )),
            ..Default::default()
        };
        let mut model =
            urdf_rs::read_from_string(urdf).map_err(|e| PandaError::Urdf(e.to_string()))?;
        merge_capsules(&mut model);
        let robot = UrdfRobot::from_robot(&model, options, std::path::Path::new("."));
        let link_names: Vec<String> = robot
            .links
            .iter()
            .map(|l| model.links[l.urdf_link_index].name.clone())
            .collect();
        let joint_names: Vec<String> = robot
            .joints
            .iter()
            .map(|j| model.joints[j.urdf_joint_index].name.clone())
            .collect();
        let handles = robot.insert_using_multibody_joints(
            bodies,
            colliders,
            multibodies,
            UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
        );
        let joint = |name: &'static str| -> Result<MultibodyJointHandle, PandaError> {
            joint_names
                .iter()
                .position(|n| n == name)
                .and_then(|i| handles.joints[i].joint)
                .ok_or(PandaError::Missing(name))
        };
        let link_id = |name: &'static str| -> Result<usize, PandaError> {
            let h = joint(name)?;
            multibodies
                .get(h)
                .map(|(_, id)| id)
                .ok_or(PandaError::Missing(name))
        };
        let link = |name: &'static str| -> Result<usize, PandaError> {
            link_names
                .iter()
                .position(|n| n == name)
                .ok_or(PandaError::Missing(name))
        };
        const ARM: [&str; N_JOINTS] = [
            "panda_joint1",
            "panda_joint2",
            "panda_joint3",
            "panda_joint4",
            "panda_joint5",
            "panda_joint6",
            "panda_joint7",
        ];
        let mut arm_links = [0; N_JOINTS];
        for (l, name) in arm_links.iter_mut().zip(ARM) {
            *l = link_id(name)?;
        }
        let finger_links = [
            link_id("panda_finger_joint1")?,
            link_id("panda_finger_joint2")?,
        ];
        let multibody = joint("panda_joint1")?;
        let hand = &handles.links[link("panda_hand")?];
        let left = &handles.links[link("panda_leftfinger")?];
        let right = &handles.links[link("panda_rightfinger")?];
        let first = |l: &rapier3d_urdf::UrdfLinkHandle, name| {
            l.colliders
                .first()
                .map(|c| c.handle)
                .ok_or(PandaError::Missing(name))
        };
        let panda = Self {
            multibody,
            arm_links,
            finger_links,
            hand_body: hand.body,
            finger_colliders: [
                first(left, "panda_leftfinger collision")?,
                first(right, "panda_rightfinger collision")?,
            ],
        };
        // The two fingers move as one, as the Panda's do.
        let (mb, _) = multibodies
            .get_mut(multibody)
            .ok_or(PandaError::Missing("panda_joint1"))?;
        mb.add_dof_coupling(MultibodyDofCoupling {
            link1: finger_links[0],
            dof1: 0,
            axis1: 0,
            link2: finger_links[1],
            dof2: 0,
            axis2: 0,
            coeff: 1.0,
            offset: 0.0,
        });
        Ok(panda)
    }

    /// Puts the arm at `q` and the fingers at `finger` (m each), at rest.
    pub fn set_configuration(
        &self,
        q: &Joints,
        finger: f64,
        bodies: &mut RigidBodySet,
        multibodies: &mut MultibodyJointSet,
    ) {
        let Some((mb, _)) = multibodies.get_mut(self.multibody) else {
            return;
        };
        let current = self.read_joints(mb);
        let fingers = self.read_fingers(mb);
        let mut disp = vec![0.0; mb.ndofs()];
        for (i, &l) in self.arm_links.iter().enumerate() {
            if let Some(link) = mb.link(l) {
                disp[link.assembly_id()] = (q[i] - current[i]) as Real;
            }
        }
        for (k, &l) in self.finger_links.iter().enumerate() {
            if let Some(link) = mb.link(l) {
                disp[link.assembly_id()] = (finger - fingers[k]) as Real;
            }
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(bodies, true);
    }

    /// Measured arm joint angles.
    pub fn read_joints(&self, mb: &Multibody) -> Joints {
        let mut q = [0.0; N_JOINTS];
        for (i, &l) in self.arm_links.iter().enumerate() {
            q[i] = mb.link(l).map_or(0.0, |l| l.joint().coords()[3] as f64);
        }
        q
    }

    /// Measured arm joint velocities.
    pub fn read_velocities(&self, mb: &Multibody) -> Joints {
        let mut v = [0.0; N_JOINTS];
        for (i, &l) in self.arm_links.iter().enumerate() {
            v[i] = mb.link(l).map_or(0.0, |l| mb.joint_velocity(l)[0] as f64);
        }
        v
    }

    /// Measured finger positions (m from the centre, each).
    pub fn read_fingers(&self, mb: &Multibody) -> [f64; 2] {
        let mut f = [0.0; 2];
        for (k, &l) in self.finger_links.iter().enumerate() {
            f[k] = mb.link(l).map_or(0.0, |l| l.joint().coords()[0] as f64);
        }
        f
    }

    /// Drives the arm joints toward `target` with the configured stiffness, damping and the
    /// Panda's torque limits.
    pub fn drive_arm(
        &self,
        mb: &mut Multibody,
        target: &Joints,
        velocity: &Joints,
        k: &ControllerConfig,
    ) {
        for (i, &l) in self.arm_links.iter().enumerate() {
            if let Some(link) = mb.link_mut(l) {
                let data = &mut link.joint.data;
                data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                data.set_motor(
                    JointAxis::AngX,
                    target[i] as Real,
                    velocity[i] as Real,
                    k.stiffness[i] as Real,
                    k.damping[i] as Real,
                );
                data.set_motor_max_force(JointAxis::AngX, EFFORT[i] as Real);
            }
        }
    }

    /// Drives each finger toward `target` (m from the centre) with at most `force` (N).
    pub fn drive_fingers(&self, mb: &mut Multibody, target: f64, force: f64) {
        for &l in &self.finger_links {
            if let Some(link) = mb.link_mut(l) {
                let data = &mut link.joint.data;
                data.set_motor_model(JointAxis::LinX, MotorModel::ForceBased);
                data.set_motor(JointAxis::LinX, target as Real, 0.0, 4000.0, 60.0);
                data.set_motor_max_force(JointAxis::LinX, force as Real);
            }
        }
    }
}

/// URDF has no capsule, so the arm's links are written as a cylinder capped by two spheres of its
/// radius (what urdfdom, robot_state_publisher and RViz read). The simulator merges each such
/// triple back into rapier's capsule: the same surface as one convex shape, one contact manifold
/// instead of three.
fn merge_capsules(robot: &mut urdf_rs::Robot) {
    for link in &mut robot.links {
        let mut merged = Vec::with_capacity(link.collision.len());
        let mut rest = link.collision.as_slice();
        while let Some(first) = rest.first() {
            let capsule = match rest {
                [cylinder, a, b, ..] => capsule(cylinder, a, b),
                _ => None,
            };
            match capsule {
                Some(geometry) => {
                    merged.push(Collision {
                        geometry,
                        ..first.clone()
                    });
                    rest = &rest[3..];
                }
                None => {
                    merged.push(first.clone());
                    rest = &rest[1..];
                }
            }
        }
        link.collision = merged;
    }
}

/// The capsule that `cylinder` capped by spheres `a` and `b` of its radius, centred on its two
/// end faces, make.
fn capsule(cylinder: &Collision, a: &Collision, b: &Collision) -> Option<Geometry> {
    let Geometry::Cylinder { radius, length } = cylinder.geometry else {
        return None;
    };
    let o = &cylinder.origin;
    let rotation = nalgebra::Rotation3::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]);
    let axis = rotation * nalgebra::Vector3::z() * (length / 2.0);
    let centre = nalgebra::Vector3::from(*o.xyz);
    let cap = |c: &Collision, end: nalgebra::Vector3<f64>| {
        matches!(c.geometry, Geometry::Sphere { radius: r } if (r - radius).abs() < 1e-9)
            && (nalgebra::Vector3::from(*c.origin.xyz) - end).norm() < 1e-5
    };
    (cap(a, centre + axis) && cap(b, centre - axis)).then_some(Geometry::Capsule { radius, length })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capped_cylinders_become_the_arms_seven_capsules() {
        let mut robot = urdf_rs::read_from_string(PANDA_URDF).unwrap();
        merge_capsules(&mut robot);
        let shapes: Vec<&Geometry> = robot
            .links
            .iter()
            .flat_map(|l| l.collision.iter().map(|c| &c.geometry))
            .collect();
        let capsules = shapes
            .iter()
            .filter(|g| matches!(g, Geometry::Capsule { .. }))
            .count();
        assert_eq!(capsules, 7, "{shapes:?}");
        assert!(!shapes.iter().any(|g| matches!(g, Geometry::Sphere { .. })));
    }

    #[test]
    fn a_sphere_off_the_cylinders_end_is_left_alone() {
        let mut robot = urdf_rs::read_from_string(PANDA_URDF).unwrap();
        let link = robot
            .links
            .iter_mut()
            .find(|l| l.name == "panda_link1")
            .unwrap();
        link.collision[1].origin.xyz[2] += 0.001;
        merge_capsules(&mut robot);
        let link = robot
            .links
            .iter()
            .find(|l| l.name == "panda_link1")
            .unwrap();
        assert_eq!(link.collision.len(), 3);
    }
}
