//! The frames a viewer (RViz, Foxglove) draws. As a Panda's bring-up gives them (the sim stands
//! in for it): `/joint_states` with the arm's and the fingers' joints merged at 30 Hz
//! (franka_bringup's joint_state_publisher) and the URDF's joints as `/tf` and `/tf_static` (what
//! robot_state_publisher computes from them). The sim's door frames, and the estimator's
//! believed handle frame.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use reskill::robot::door::{swing, turn};
use reskill::robot::sim::DoorPlacement;
use reskill::robot::world;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::geometry_msgs::{self as geometry, Quaternion, Transform, TransformStamped};
use reskill_msgs::reskill_msgs::Belief;
use reskill_msgs::sensor_msgs::JointState;
use reskill_msgs::std_msgs::Header;
use urdf_rs::JointType;

/// The door's frames: the shut door (its frame F, see `reskill::robot::door`), the panel as it
/// swings about the hinge and the handle as it turns.
pub const DOOR: &str = "door";
pub const DOOR_PANEL: &str = "door_panel";
pub const DOOR_HANDLE: &str = "door_handle";
/// The handle as the estimator believes it: at the believed grasp point, in the door's
/// orientation at the believed yaw, swung and turned by the believed hinge and handle angles.
pub const BELIEVED_HANDLE: &str = "believed_handle";

enum Motion {
    Fixed,
    Revolute(Unit<Vector3<f64>>),
    Prismatic(Unit<Vector3<f64>>),
}

struct Joint {
    name: String,
    parent: String,
    child: String,
    origin: Isometry3<f64>,
    motion: Motion,
}

/// The URDF's kinematic tree: each joint's parent and child link, its origin and its axis.
pub struct RobotFrames {
    joints: Vec<Joint>,
}

impl RobotFrames {
    /// Reads the joints of `urdf`. A floating, planar or spherical joint is refused: no joint
    /// state gives its pose.
    pub fn from_urdf(urdf: &str) -> Result<Self, String> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| format!("the URDF: {e}"))?;
        let joints = robot
            .joints
            .into_iter()
            .map(|j| {
                let axis = Unit::try_new(Vector3::from(j.axis.xyz.0), 1e-9);
                let motion = match (&j.joint_type, axis) {
                    (JointType::Fixed, _) => Motion::Fixed,
                    (JointType::Revolute | JointType::Continuous, Some(a)) => Motion::Revolute(a),
                    (JointType::Prismatic, Some(a)) => Motion::Prismatic(a),
                    (JointType::Revolute | JointType::Continuous | JointType::Prismatic, None) => {
                        return Err(format!("joint {}: its axis is zero", j.name));
                    }
                    (other, _) => {
                        return Err(format!(
                            "joint {}: {other:?} joints are not supported",
                            j.name
                        ));
                    }
                };
                let [x, y, z] = j.origin.xyz.0;
                let [roll, pitch, yaw] = j.origin.rpy.0;
                Ok(Joint {
                    name: j.name,
                    parent: j.parent.link,
                    child: j.child.link,
                    origin: Isometry3::from_parts(
                        Translation3::new(x, y, z),
                        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
                    ),
                    motion,
                })
            })
            .collect::<Result<_, String>>()?;
        Ok(RobotFrames { joints })
    }

    /// The fixed joints, for `/tf_static`.
    pub fn fixed(&self, stamp: Time) -> Vec<TransformStamped> {
        self.joints
            .iter()
            .filter(|j| matches!(j.motion, Motion::Fixed))
            .map(|j| transform(&j.parent, &j.child, stamp, &j.origin))
            .collect()
    }

    /// The moving joints at `state`, stamped as it is, for `/tf`; a joint it does not name is
    /// left out, as robot_state_publisher does.
    pub fn moving(&self, state: &JointState) -> Vec<TransformStamped> {
        self.joints
            .iter()
            .filter_map(|j| {
                let at = state.name.iter().position(|n| *n == j.name)?;
                let q = *state.position.get(at)?;
                let motion = match j.motion {
                    Motion::Fixed => return None,
                    Motion::Revolute(axis) => Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&axis, q),
                    ),
                    Motion::Prismatic(axis) => {
                        Isometry3::translation(axis.x * q, axis.y * q, axis.z * q)
                    }
                };
                Some(transform(
                    &j.parent,
                    &j.child,
                    state.header.stamp,
                    &(j.origin * motion),
                ))
            })
            .collect()
    }
}

/// The door's frames at an instant: `door` in `base` where the shut door stands, `door_panel` in
/// it and `door_handle` in the panel, from the three poses in `base`.
pub fn door(
    base: &str,
    stamp: Time,
    shut: &Isometry3<f64>,
    panel: &Isometry3<f64>,
    handle: &Isometry3<f64>,
) -> Vec<TransformStamped> {
    vec![
        transform(base, DOOR, stamp, shut),
        transform(DOOR, DOOR_PANEL, stamp, &(shut.inverse() * panel)),
        transform(DOOR_PANEL, DOOR_HANDLE, stamp, &(panel.inverse() * handle)),
    ]
}

/// The believed handle frame of `b`, in the frame its belief is stamped in.
pub fn believed_handle(b: &Belief) -> TransformStamped {
    let s = &b.state;
    let door = DoorPlacement {
        position: [0.0; 3],
        yaw: s[world::DOOR_YAW],
    }
    .frame()
    .rotation;
    let rotation = door
        * UnitQuaternion::from_rotation_matrix(
            &(swing(s[world::HINGE_ANGLE]) * turn(s[world::HANDLE_ANGLE])),
        );
    let h = world::HANDLE;
    let pose = Isometry3::from_parts(Translation3::new(s[h], s[h + 1], s[h + 2]), rotation);
    transform(&b.header.frame_id, BELIEVED_HANDLE, b.header.stamp, &pose)
}

/// `child`'s pose `pose` in `parent`, as one edge of the TF tree.
pub fn transform(
    parent: &str,
    child: &str,
    stamp: Time,
    pose: &Isometry3<f64>,
) -> TransformStamped {
    let t = pose.translation.vector;
    let q = pose.rotation;
    TransformStamped {
        header: Header {
            stamp,
            frame_id: parent.to_string(),
        },
        child_frame_id: child.to_string(),
        transform: Transform {
            translation: geometry::Vector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        },
    }
}

/// What the view and `/clock` are published at: at most `rate` times a second of the stamps they
/// are drawn from (sim time when the sim runs faster than real time), as franka_bringup's
/// joint_state_publisher merges at 30 Hz.
pub struct Throttle {
    /// None: never (a rate of 0: no viewer, no clock).
    period_ns: Option<i64>,
    next_ns: Option<i64>,
}

impl Throttle {
    /// At most `rate` a second; 0: never.
    pub fn new(rate: f64) -> Self {
        Throttle {
            period_ns: (rate > 0.0).then(|| (1e9 / rate).round() as i64),
            next_ns: None,
        }
    }

    /// Whether the instant `now_ns` is due. The instants keep to the rate's schedule whatever
    /// the period of the stamps; a clock that jumps (back to a new episode, or ahead) starts the
    /// schedule again.
    pub fn due(&mut self, now_ns: i64) -> bool {
        let Some(period) = self.period_ns else {
            return false;
        };
        // Saturating: a rate as low as a parameter may be makes a period of i64::MAX.
        match self.next_ns {
            Some(next)
                if now_ns < next && now_ns > next.saturating_sub(period.saturating_mul(2)) =>
            {
                false
            }
            Some(next) if now_ns >= next && now_ns < next.saturating_add(period) => {
                self.next_ns = Some(next.saturating_add(period));
                true
            }
            _ => {
                self.next_ns = Some(now_ns.saturating_add(period));
                true
            }
        }
    }
}

/// franka_bringup's joint_state_publisher: the arm's joints, then the fingers', stamped as the
/// arm's; velocities and efforts only where both give them (a JointState's arrays are empty or as
/// long as its names).
pub fn merge_joint_states(arm: &JointState, fingers: &JointState) -> JointState {
    let both = |a: &[f64], f: &[f64]| {
        if a.len() == arm.name.len() && f.len() == fingers.name.len() {
            [a, f].concat()
        } else {
            Vec::new()
        }
    };
    JointState {
        header: arm.header.clone(),
        name: [arm.name.as_slice(), fingers.name.as_slice()].concat(),
        position: [arm.position.as_slice(), fingers.position.as_slice()].concat(),
        velocity: both(&arm.velocity, &fingers.velocity),
        effort: both(&arm.effort, &fingers.effort),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reskill::robot::kinematics::{READY, tcp_pose};
    use reskill::robot::sim::panda::PANDA_URDF;

    /// Composes the chain of `tfs` from `base` to `tip`, each frame's parent found by name.
    fn chain(tfs: &[TransformStamped], base: &str, tip: &str) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        let mut frame = tip.to_string();
        while frame != base {
            let t = tfs
                .iter()
                .find(|t| t.child_frame_id == frame)
                .unwrap_or_else(|| panic!("no transform to {frame}"));
            let (v, q) = (&t.transform.translation, &t.transform.rotation);
            let edge = Isometry3::from_parts(
                Translation3::new(v.x, v.y, v.z),
                UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
            );
            pose = edge * pose;
            frame = t.header.frame_id.clone();
        }
        pose
    }

    fn state(q: &[f64], finger: f64) -> JointState {
        let arm = JointState {
            name: (1..=7).map(|i| format!("panda_joint{i}")).collect(),
            position: q.to_vec(),
            ..Default::default()
        };
        let fingers = JointState {
            name: vec!["panda_finger_joint1".into(), "panda_finger_joint2".into()],
            position: vec![finger, finger],
            ..Default::default()
        };
        merge_joint_states(&arm, &fingers)
    }

    #[test]
    fn the_urdf_chain_gives_the_tcp_of_the_panda_kinematics() {
        let frames = RobotFrames::from_urdf(PANDA_URDF).unwrap();
        for shift in [0.0, 0.3, -0.5] {
            let q: Vec<f64> = READY.iter().map(|q| q + shift).collect();
            let mut tfs = frames.moving(&state(&q, 0.02));
            assert_eq!(tfs.len(), 9, "seven arm joints and two fingers");
            tfs.extend(frames.fixed(crate::ros::stamp(0)));
            let tcp = chain(&tfs, "panda_link0", "panda_hand_tcp");
            let expected = tcp_pose(&q.clone().try_into().unwrap());
            assert!((tcp.translation.vector - expected.translation.vector).norm() < 1e-9);
            assert!(tcp.rotation.angle_to(&expected.rotation) < 1e-9);
            let left = chain(&tfs, "panda_hand", "panda_leftfinger");
            assert!((left.translation.vector - Vector3::new(0.0, 0.02, 0.0584)).norm() < 1e-12);
        }
    }

    #[test]
    fn unnamed_joints_are_left_out_and_unsupported_ones_refused() {
        let frames = RobotFrames::from_urdf(PANDA_URDF).unwrap();
        let mut only_arm = state(&READY, 0.0);
        only_arm.name.truncate(7);
        only_arm.position.truncate(7);
        assert_eq!(frames.moving(&only_arm).len(), 7);
        let floating = PANDA_URDF.replace(
            r#"<joint name="panda_joint8" type="fixed">"#,
            r#"<joint name="panda_joint8" type="floating">"#,
        );
        let e = RobotFrames::from_urdf(&floating).err().unwrap();
        assert!(e.contains("panda_joint8") && e.contains("Floating"), "{e}");
        assert!(
            RobotFrames::from_urdf("<robot")
                .err()
                .unwrap()
                .contains("URDF")
        );
    }

    #[test]
    fn merged_states_come_at_the_rate_of_their_stamps_and_restart_with_the_clock() {
        let mut merged = Throttle::new(30.0);
        let ms = 1_000_000;
        let due: Vec<i64> = (0..200)
            .map(|t| t * ms)
            .filter(|&t| merged.due(t))
            .collect();
        assert_eq!(due, [0, 34 * ms, 67 * ms, 100 * ms, 134 * ms, 167 * ms]);
        // Stamps 10 ms apart (the sim's steps): 30 of them a second all the same.
        let mut merged = Throttle::new(30.0);
        let due = (0..1000).filter(|t| merged.due(t * 10 * ms)).count();
        assert_eq!(due, 300);
        assert!(merged.due(5 * ms), "a clock gone back starts again");
        assert!(!merged.due(6 * ms));
        // A rate of 0: no viewer, nothing due.
        let mut off = Throttle::new(0.0);
        assert!((0..1000).all(|t| !off.due(t * 10 * ms)));
        // The lowest rate a parameter takes: the first instant, then none; above the stamps'
        // rate (a clock of 1 kHz over 10 ms steps): every one.
        let mut rare = Throttle::new(1e-300);
        assert!(rare.due(1000 * ms) && (101..1000).all(|t| !rare.due(t * 10 * ms)));
        let mut fast = Throttle::new(1000.0);
        assert!((0..1000).all(|t| fast.due(t * 10 * ms)));
    }

    #[test]
    fn a_merged_state_keeps_velocities_only_where_both_give_them() {
        let mut arm = JointState {
            name: vec!["a".into()],
            position: vec![1.0],
            velocity: vec![0.5],
            ..Default::default()
        };
        let fingers = JointState {
            name: vec!["f".into()],
            position: vec![2.0],
            ..Default::default()
        };
        let m = merge_joint_states(&arm, &fingers);
        assert_eq!(
            (m.name, m.position),
            (vec!["a".into(), "f".into()], vec![1.0, 2.0])
        );
        assert!(m.velocity.is_empty(), "the fingers give no velocity");
        let mut fingers = fingers;
        fingers.velocity = vec![0.1];
        assert_eq!(merge_joint_states(&arm, &fingers).velocity, [0.5, 0.1]);
        arm.velocity.clear();
        assert!(merge_joint_states(&arm, &fingers).velocity.is_empty());
    }

    #[test]
    fn the_believed_handle_frame_is_the_handle_s_own_frame_at_the_believed_state() {
        use reskill::config::SceneConfig;
        use reskill::robot::door::{grasp_on_handle, point_in_door};
        let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
        let handle = scene.handle("lever1").unwrap();
        let (yaw, hinge, turned) = (0.1, 0.3, 0.4);
        let shut = DoorPlacement {
            position: [0.6, 0.05, 0.8],
            yaw,
        }
        .frame();
        let at = |on: Vector3<f64>| {
            let p = point_in_door(&scene.door, handle, hinge, turned, &on);
            shut.transform_point(&p.into()).coords
        };
        let grasp = grasp_on_handle(handle);
        let mut state = [0.0; world::DIM];
        state[world::HANDLE..world::HANDLE + 3].copy_from_slice(at(grasp).as_slice());
        state[world::DOOR_YAW] = yaw;
        state[world::HINGE_ANGLE] = hinge;
        state[world::HANDLE_ANGLE] = turned;
        let b = Belief {
            header: Header {
                stamp: crate::ros::stamp(7),
                frame_id: "panda_link0".into(),
            },
            names: world::NAMES.map(str::to_string),
            state,
            variance: [0.0; world::DIM],
            handle_covariance: [0.0; 9],
            observations: 1,
            actions: 0,
            task_start: crate::ros::stamp(0),
        };
        let t = believed_handle(&b);
        assert_eq!(
            (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
            ("panda_link0", BELIEVED_HANDLE)
        );
        let chain = chain(&[t], "panda_link0", BELIEVED_HANDLE);
        // The hub, seen from the believed frame at the grasp point, is where the door model puts it.
        let hub = chain.transform_point(&(-grasp).into()).coords;
        assert!(
            (hub - at(Vector3::zeros())).norm() < 1e-12,
            "{hub} against {}",
            at(Vector3::zeros())
        );
    }

    #[test]
    fn the_door_frames_compose_back_to_the_poses_they_came_from() {
        let shut = Isometry3::translation(0.6, 0.0, 0.8);
        let panel = shut * Isometry3::rotation(Vector3::y() * 0.3);
        let handle = panel * Isometry3::new(Vector3::new(0.0, 0.05, 0.0), Vector3::z() * 0.4);
        let tfs = door("panda_link0", crate::ros::stamp(0), &shut, &panel, &handle);
        let back = chain(&tfs, "panda_link0", DOOR_HANDLE);
        assert!((back.translation.vector - handle.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&handle.rotation) < 1e-12);
    }
}
