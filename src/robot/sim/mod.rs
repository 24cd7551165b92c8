//! The rapier scene: the Panda, its gripper and the latched door, stepped with a task-space
//! controller. A [`Sim`] implements [`Robot`](crate::robot::hardware::Robot) so the skills drive it
//! exactly as they would drive the real arm; [`Sim::snapshot`] and [`Sim::restore`] reset it.

pub mod door;
pub mod panda;

use crate::config::{HandleVariant, SceneConfig};
use crate::robot::hardware::Robot;
use crate::robot::kinematics::{self, Joints, N_JOINTS, TCP_OFFSET};
use crate::robot::world::{self, WorldState};
use door::Door;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use panda::Panda;
use rapier3d::prelude::*;

/// Errors in building the scene.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Panda(#[from] panda::PandaError),
}

/// Where the door stands: its frame (see [`door`]) in the robot base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DoorPlacement {
    /// Where the handle axis meets the door surface, at the nominal handle height (m).
    pub position: [f64; 3],
    /// Rotation of the door about the vertical from facing the robot squarely (rad).
    pub yaw: f64,
}

impl DoorPlacement {
    /// The door frame in the world: x along the door (world +y at zero yaw), y up, z into the
    /// door (world +x at zero yaw).
    pub fn frame(&self) -> Isometry3<f64> {
        let facing =
            UnitQuaternion::from_basis_unchecked(&[Vector3::y(), Vector3::z(), Vector3::x()]);
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw);
        let p = self.position;
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), yaw * facing)
    }
}

/// A solid of the door: its shape about its origin, placed at `pose` in its body's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    pub pose: Isometry3<f64>,
    pub shape: SolidShape,
}

/// A door solid's shape (m). A cylinder's axis is its local y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolidShape {
    /// Full extents along x, y, z.
    Box([f64; 3]),
    Ball(f64),
    Cylinder {
        length: f64,
        radius: f64,
    },
}

/// All the physics state that a snapshot copies.
#[derive(Clone)]
struct Physics {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    multibodies: MultibodyJointSet,
    impulse_joints: ImpulseJointSet,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    ccd: CCDSolver,
    soft_bodies: SoftBodySet,
}

/// What the controller is asked to do and its internal state.
#[derive(Clone, Debug)]
struct Command {
    /// TCP target in the base frame.
    tcp_target: Isometry3<f64>,
    /// Joint targets the motors track (the IK integrates these).
    q_target: Joints,
    /// Finger target (m from the centre) and force limit (N).
    finger_goal: f64,
    finger_force: f64,
    finger_speed: f64,
    /// The finger target the motors currently track, moving toward the goal at the speed.
    finger_now: f64,
}

/// A copy of everything that evolves during an episode.
#[derive(Clone)]
pub struct Snapshot {
    physics: Physics,
    command: Command,
    door: Door,
    time: f64,
    path_length: f64,
    last_tcp: Vector3<f64>,
}

/// The simulated Panda and door.
pub struct Sim {
    physics: Physics,
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    gravity: Vector,
    scene: SceneConfig,
    panda: Panda,
    door: Door,
    placement: DoorPlacement,
    command: Command,
    time: f64,
    path_length: f64,
    last_tcp: Vector3<f64>,
}

fn to_f64(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn pose_to_f64(p: &Pose) -> Isometry3<f64> {
    let q = p.rotation;
    Isometry3::from_parts(
        Translation3::from(to_f64(p.translation)),
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

fn pose_to_f32(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as Real, t.y as Real, t.z as Real),
        Rotation::from_xyzw(q.i as Real, q.j as Real, q.k as Real, q.w as Real).normalize(),
    )
}

impl Sim {
    /// Builds the scene: the arm at the configured start joints with the gripper open, the door
    /// shut and latched at `placement`, with the handle variant `handle`.
    pub fn new(
        scene: &SceneConfig,
        handle: &HandleVariant,
        placement: DoorPlacement,
    ) -> Result<Self, SimError> {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut multibodies = MultibodyJointSet::new();
        let panda = Panda::build(
            panda::PANDA_URDF,
            &mut bodies,
            &mut colliders,
            &mut multibodies,
            &scene.gripper,
        )?;
        panda.set_configuration(&scene.start_joints, 0.04, &mut bodies, &mut multibodies);
        let door = Door::build(
            &scene.door,
            handle,
            pose_to_f32(&placement.frame()),
            &mut bodies,
            &mut colliders,
            &mut multibodies,
        );
        let mut params = IntegrationParameters {
            dt: scene.physics.dt as Real,
            num_solver_iterations: scene.physics.solver_iterations,
            // Millimetre-scale contacts: tolerances scaled for a 10 cm world.
            length_unit: 0.1,
            ..Default::default()
        };
        params.contact_softness.natural_frequency = scene.physics.contact_frequency as Real;
        params.static_contact_softness.natural_frequency =
            2.0 * scene.physics.contact_frequency as Real;
        let tcp_target = kinematics::tcp_pose(&scene.start_joints);
        let mut sim = Sim {
            physics: Physics {
                bodies,
                colliders,
                multibodies,
                impulse_joints: ImpulseJointSet::new(),
                islands: IslandManager::new(),
                broad_phase: BroadPhaseBvh::new(),
                narrow_phase: NarrowPhase::new(),
                ccd: CCDSolver::new(),
                soft_bodies: SoftBodySet::default(),
            },
            pipeline: PhysicsPipeline::new(),
            params,
            gravity: Vector::new(0.0, 0.0, -9.81),
            scene: scene.clone(),
            panda,
            door,
            placement,
            command: Command {
                tcp_target,
                q_target: scene.start_joints,
                finger_goal: 0.04,
                finger_force: scene.gripper.move_force,
                finger_speed: scene.gripper.speed,
                finger_now: 0.04,
            },
            time: 0.0,
            path_length: 0.0,
            last_tcp: tcp_target.translation.vector,
        };
        sim.last_tcp = sim.measured_tcp().translation.vector;
        Ok(sim)
    }

    /// The scene configuration this simulator was built from.
    pub fn scene(&self) -> &SceneConfig {
        &self.scene
    }

    /// Where the door stands.
    pub fn placement(&self) -> DoorPlacement {
        self.placement
    }

    /// Puts the arm at joint angles `q` with each finger `finger` metres from the centre, at
    /// rest, and makes the controller hold that pose.
    pub fn set_arm(&mut self, q: &Joints, finger: f64) {
        let p = &mut self.physics;
        self.panda
            .set_configuration(q, finger, &mut p.bodies, &mut p.multibodies);
        let c = &mut self.command;
        c.q_target = *q;
        c.tcp_target = kinematics::tcp_pose(q);
        c.finger_goal = finger;
        c.finger_now = finger;
        self.last_tcp = self.measured_tcp().translation.vector;
    }

    /// Copies the evolving state.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            physics: self.physics.clone(),
            command: self.command.clone(),
            door: self.door.clone(),
            time: self.time,
            path_length: self.path_length,
            last_tcp: self.last_tcp,
        }
    }

    /// Returns to a snapshot taken from this simulator.
    pub fn restore(&mut self, s: &Snapshot) {
        self.physics = s.physics.clone();
        self.pipeline = PhysicsPipeline::new();
        self.command = s.command.clone();
        self.door = s.door.clone();
        self.time = s.time;
        self.path_length = s.path_length;
        self.last_tcp = s.last_tcp;
    }

    fn arm(&self) -> &Multibody {
        self.physics
            .multibodies
            .get(self.panda.multibody)
            .map(|(mb, _)| mb)
            .expect("the arm's multibody exists for the simulator's lifetime")
    }

    /// Measured joint angles of the arm.
    pub fn measured_joints(&self) -> Joints {
        self.panda.read_joints(self.arm())
    }

    /// The TCP pose measured from the simulated hand.
    pub fn measured_tcp(&self) -> Isometry3<f64> {
        let hand = pose_to_f64(self.physics.bodies[self.panda.hand_body].position());
        hand * Isometry3::translation(0.0, 0.0, TCP_OFFSET)
    }

    /// Finger opening: the sum of both fingers (m).
    pub fn gripper_opening(&self) -> f64 {
        let f = self.panda.read_fingers(self.arm());
        f[0] + f[1]
    }

    /// Whether both fingers touch the handle with something between them.
    pub fn holding_handle(&self) -> bool {
        self.gripper_opening() > self.scene.gripper.empty_width
            && self.panda.finger_colliders.iter().all(|&f| {
                self.physics
                    .narrow_phase
                    .contact_pair(f, self.door.handle_collider)
                    .is_some_and(|c| c.has_any_active_contact())
            })
    }

    /// Door opening (rad).
    pub fn hinge_angle(&self) -> f64 {
        self.door.hinge_angle(&self.physics.multibodies)
    }

    /// Handle rotation (rad).
    pub fn handle_angle(&self) -> f64 {
        self.door.handle_angle(&self.physics.multibodies)
    }

    /// True position of the handle's grasp point.
    pub fn handle_position(&self) -> Vector3<f64> {
        to_f64(self.door.grasp_point(&self.physics.bodies))
    }

    /// Where the handle's grasp point is at rest with the door shut.
    pub fn handle_rest_position(&self) -> Vector3<f64> {
        to_f64(self.door.rest_grasp_point())
    }

    /// The door frame as it stands when shut (the frame the handle is perceived in).
    pub fn door_frame(&self) -> Isometry3<f64> {
        self.placement.frame()
    }

    /// The door panel's and the handle's poses as they are now (their bodies' origins: the
    /// panel's at the shut door's frame, the handle's at its hub), for a viewer.
    pub fn door_poses(&self) -> (Isometry3<f64>, Isometry3<f64>) {
        let pose = |b: RigidBodyHandle| pose_to_f64(self.physics.bodies[b].position());
        (pose(self.door.panel_body), pose(self.door.handle_body))
    }

    /// The solids of the door panel and of the handle, each in its body's frame (the frames
    /// [`Sim::door_poses`] gives), for a viewer to draw.
    pub fn door_shapes(&self) -> (Vec<Solid>, Vec<Solid>) {
        let solids = |b: RigidBodyHandle| -> Vec<Solid> {
            self.physics.bodies[b]
                .colliders()
                .iter()
                .filter_map(|&c| {
                    let c = &self.physics.colliders[c];
                    let shape = c.shape();
                    let shape = if let Some(b) = shape.as_cuboid() {
                        let h = to_f64(b.half_extents);
                        SolidShape::Box([2.0 * h.x, 2.0 * h.y, 2.0 * h.z])
                    } else if let Some(b) = shape.as_ball() {
                        SolidShape::Ball(b.radius as f64)
                    } else {
                        let c = shape.as_cylinder()?;
                        SolidShape::Cylinder {
                            length: 2.0 * c.half_height as f64,
                            radius: c.radius as f64,
                        }
                    };
                    let pose = c
                        .position_wrt_parent()
                        .map_or(Isometry3::identity(), pose_to_f64);
                    Some(Solid { pose, shape })
                })
                .collect()
        };
        (solids(self.door.panel_body), solids(self.door.handle_body))
    }

    /// Distance travelled by the TCP since the start (m): the task's cost.
    pub fn path_length(&self) -> f64 {
        self.path_length
    }

    /// The commanded TCP target.
    pub fn tcp_target(&self) -> Isometry3<f64> {
        self.command.tcp_target
    }

    /// The true 18-D world state.
    pub fn world_state(&self) -> WorldState {
        let mut s = [0.0; world::DIM];
        s[world::JOINTS..world::JOINTS + N_JOINTS].copy_from_slice(&self.measured_joints());
        s[world::GRIPPER] = self.gripper_opening();
        let tcp = self.measured_tcp();
        s[world::TCP..world::TCP + 3].copy_from_slice(tcp.translation.vector.as_slice());
        s[world::HANDLE..world::HANDLE + 3].copy_from_slice(self.handle_position().as_slice());
        s[world::HANDLE_ANGLE] = self.handle_angle();
        s[world::HINGE_ANGLE] = self.hinge_angle();
        s[world::DOOR_YAW] = self.placement.yaw;
        let up_in_door = self.door_frame().rotation.inverse() * (tcp.rotation * Vector3::y());
        s[world::TCP_ROLL] = (-up_in_door.x).atan2(up_in_door.y);
        WorldState(s)
    }

    /// One physics step with the controller in the loop.
    pub fn step(&mut self) {
        let dt = self.scene.physics.dt;
        let k = &self.scene.controller;
        let q = self.measured_joints();
        let previous = self.command.q_target;
        let mut target = kinematics::ik_step(
            &previous,
            &self.command.tcp_target,
            &self.scene.start_joints,
            k.ik_damping,
            k.ik_max_step,
        );
        // A bounded lag bounds the force the arm exerts when something blocks it.
        for i in 0..N_JOINTS {
            target[i] = target[i].clamp(q[i] - k.max_joint_lag, q[i] + k.max_joint_lag);
        }
        let mut velocity = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            velocity[i] = ((target[i] - previous[i]) / dt)
                .clamp(-kinematics::VELOCITY[i], kinematics::VELOCITY[i]);
        }
        self.command.q_target = target;
        let c = &mut self.command;
        let max_move = c.finger_speed * dt;
        c.finger_now += (c.finger_goal - c.finger_now).clamp(-max_move, max_move);
        let (finger_now, finger_force) = (c.finger_now, c.finger_force);
        if let Some((mb, _)) = self.physics.multibodies.get_mut(self.panda.multibody) {
            self.panda.drive_arm(mb, &target, &velocity, k);
            self.panda.drive_fingers(mb, finger_now, finger_force);
        }
        self.door.update_latch(&mut self.physics.multibodies);

        let p = &mut self.physics;
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut p.islands,
            &mut p.broad_phase,
            &mut p.narrow_phase,
            &mut p.bodies,
            &mut p.colliders,
            &mut p.impulse_joints,
            &mut p.multibodies,
            &mut p.soft_bodies,
            &mut p.ccd,
            &(),
            &(),
        );
        self.time += dt;
        let tcp = self.measured_tcp().translation.vector;
        self.path_length += (tcp - self.last_tcp).norm();
        self.last_tcp = tcp;
    }
}

/// A copy that evolves on its own (the physics pipeline holds only scratch space, so the copy
/// gets a fresh one); the same inputs then give the same results in both.
impl Clone for Sim {
    fn clone(&self) -> Self {
        Sim {
            physics: self.physics.clone(),
            pipeline: PhysicsPipeline::new(),
            params: self.params,
            gravity: self.gravity,
            scene: self.scene.clone(),
            panda: self.panda.clone(),
            door: self.door.clone(),
            placement: self.placement,
            command: self.command.clone(),
            time: self.time,
            path_length: self.path_length,
            last_tcp: self.last_tcp,
        }
    }
}

impl Robot for Sim {
    type Error = std::convert::Infallible;

    fn tcp_pose(&self) -> Isometry3<f64> {
        self.measured_tcp()
    }

    fn joints(&self) -> Joints {
        self.measured_joints()
    }

    fn gripper_width(&self) -> f64 {
        self.gripper_opening()
    }

    fn set_tcp_target(&mut self, target: Isometry3<f64>) {
        self.command.tcp_target = target;
    }

    fn gripper_move(&mut self, width: f64, speed: f64) {
        let c = &mut self.command;
        c.finger_goal = (width / 2.0).clamp(0.0, 0.04);
        c.finger_speed = speed;
        c.finger_force = self.scene.gripper.move_force;
    }

    fn gripper_grasp(&mut self, width: f64, speed: f64, force: f64) {
        // Driving toward a target inside the object holds it with the force limit.
        let c = &mut self.command;
        c.finger_goal = (width / 2.0 - 0.01).clamp(-0.01, 0.04);
        c.finger_speed = speed;
        c.finger_force = force;
    }

    fn advance(&mut self, duration: f64) -> Result<(), Self::Error> {
        let steps = (duration / self.scene.physics.dt).round() as usize;
        for _ in 0..steps {
            self.step();
        }
        Ok(())
    }

    fn time(&self) -> f64 {
        self.time
    }
}
