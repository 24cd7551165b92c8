//! Waypoint skills. A waypoint is 7-D: a 6-D TCP pose (position and axis-angle rotation) in the
//! skill's reference frame, plus the gripper (open or closed). Nominal skills are read from
//! config/skills.yaml and refer to the estimated handle frame; a recovery skill is the 21-D
//! parameterized form, three poses relative to the TCP pose it starts from.

use crate::config::{Check, ConfigError, GripperConfig, SceneConfig, parse_yaml, read_yaml};
use crate::robot::hardware::Robot;
use crate::robot::kinematics;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The nominal skills, in the order they open the door.
pub const NOMINAL: [&str; 3] = ["ReachAndGraspHandle", "RotateHandle", "PullHandle"];

/// Waypoints of a recovery skill.
pub const RECOVERY_WAYPOINTS: usize = 3;
/// Dimension of a recovery skill's parameters: three 6-D poses, then three gripper states.
pub const RECOVERY_DIM: usize = 7 * RECOVERY_WAYPOINTS;

/// Control period of the waypoint interpolation (s).
const CONTROL_PERIOD: f64 = 0.02;

/// A finger opening below this is a closed gripper (open is 0.08 m).
pub const CLOSED_BELOW: f64 = 0.07;

/// One waypoint: a TCP pose in the skill's frame and the gripper state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    pub pose: Isometry3<f64>,
    pub close_gripper: bool,
}

impl Waypoint {
    /// From `[x, y, z, rx, ry, rz, gripper]`, gripper >= 0.5 meaning closed.
    pub fn from_array(w: &[f64; 7]) -> Self {
        Waypoint {
            pose: Isometry3::from_parts(
                Translation3::new(w[0], w[1], w[2]),
                UnitQuaternion::from_scaled_axis(Vector3::new(w[3], w[4], w[5])),
            ),
            close_gripper: w[6] >= 0.5,
        }
    }
}

/// What a skill's waypoints are relative to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    /// The estimated handle frame.
    Handle,
    /// The TCP pose at the start of the skill.
    StartTcp,
    /// The robot base frame.
    Base,
}

/// A skill: a name and waypoints in a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Skill {
    pub name: String,
    pub frame: Frame,
    pub waypoints: Vec<Waypoint>,
}

impl Skill {
    /// A recovery skill from its 21 parameters: `theta[6k..6k+6]` is the k-th pose relative to
    /// the start TCP pose and `theta[18 + k]` the k-th gripper state.
    pub fn recovery(name: &str, theta: &[f64; RECOVERY_DIM]) -> Self {
        let waypoints = (0..RECOVERY_WAYPOINTS)
            .map(|k| {
                let p = &theta[6 * k..6 * k + 6];
                Waypoint::from_array(&[p[0], p[1], p[2], p[3], p[4], p[5], theta[18 + k]])
            })
            .collect();
        Skill {
            name: name.to_string(),
            frame: Frame::StartTcp,
            waypoints,
        }
    }
}

/// How long the parts of a waypoint take.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    pub move_time: f64,
    pub settle_time: f64,
    pub gripper_time: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SkillFile {
    timing: Timing,
    skills: Vec<SkillEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SkillEntry {
    name: String,
    waypoints: Vec<[f64; 7]>,
}

/// The nominal skills and their timing.
#[derive(Clone, Debug, PartialEq)]
pub struct SkillSet {
    pub timing: Timing,
    /// ReachAndGraspHandle, RotateHandle, PullHandle.
    pub nominal: Vec<Skill>,
}

impl SkillSet {
    /// The shipped skills (`config/skills.yaml`).
    pub fn default_file() -> PathBuf {
        crate::config::default_dir().join("skills.yaml")
    }

    /// Loads the skills and checks them against the scene: known names, finite values, and every
    /// waypoint reachable within the joint limits at the nominal door placement.
    pub fn load(file: &Path, scene: &SceneConfig) -> Result<Self, ConfigError> {
        Self::checked(file, read_yaml(file)?, scene)
    }

    /// [`SkillSet::load`] of `text`, read from `file`.
    pub fn from_str(file: &Path, text: &str, scene: &SceneConfig) -> Result<Self, ConfigError> {
        Self::checked(file, parse_yaml(file, text)?, scene)
    }

    fn checked(file: &Path, raw: SkillFile, scene: &SceneConfig) -> Result<Self, ConfigError> {
        let c = Check::new(file);
        let t = &raw.timing;
        c.positive("timing.move_time", t.move_time, 10.0)?;
        c.range("timing.settle_time", t.settle_time, 0.0, 10.0)?;
        c.positive("timing.gripper_time", t.gripper_time, 10.0)?;
        for (i, s) in raw.skills.iter().enumerate() {
            if !NOMINAL.contains(&s.name.as_str()) {
                return Err(c.fail(
                    &format!("skills[{i}].name"),
                    &s.name,
                    &format!("unknown skill (expected one of {})", NOMINAL.join(", ")),
                ));
            }
        }
        let mut nominal = Vec::new();
        for name in NOMINAL {
            let Some(entry) = raw.skills.iter().find(|s| s.name == name) else {
                return Err(c.fail(
                    "skills",
                    "(missing)",
                    &format!("skill {name} is not defined"),
                ));
            };
            if entry.waypoints.is_empty() {
                return Err(c.fail(
                    &format!("skills ({name}).waypoints"),
                    "[]",
                    "needs at least one waypoint",
                ));
            }
            for (k, w) in entry.waypoints.iter().enumerate() {
                let field = format!("skills ({name}).waypoints[{k}]");
                for (d, x) in w.iter().enumerate() {
                    if !x.is_finite() {
                        return Err(c.fail(&format!("{field}[{d}]"), x, "must be a finite number"));
                    }
                }
                if w[..3].iter().any(|x| x.abs() > 1.0) {
                    return Err(c.fail(
                        &field,
                        format!("{w:?}"),
                        "positions must be within 1 m of the handle",
                    ));
                }
                if !(w[6] == 0.0 || w[6] == 1.0) {
                    return Err(c.fail(
                        &format!("{field}[6]"),
                        w[6],
                        "the gripper must be 0 (open) or 1 (closed)",
                    ));
                }
            }
            nominal.push(Skill {
                name: name.to_string(),
                frame: Frame::Handle,
                waypoints: entry.waypoints.iter().map(Waypoint::from_array).collect(),
            });
        }
        let set = SkillSet {
            timing: raw.timing,
            nominal,
        };
        set.check_reachable(&c, scene)?;
        Ok(set)
    }

    /// Every waypoint must have an IK solution within the joint limits at the nominal placement.
    fn check_reachable(&self, c: &Check, scene: &SceneConfig) -> Result<(), ConfigError> {
        let Some(handle) = scene.handle(&scene.default_handle) else {
            return Ok(());
        };
        let placement = crate::robot::sim::DoorPlacement {
            position: scene.placement.handle_position,
            yaw: 0.0,
        };
        let frame = crate::robot::perception::handle_frame(
            &placement.frame(),
            &crate::robot::door::grasp_point(&placement.frame(), handle),
        );
        let mut q = scene.start_joints;
        for skill in &self.nominal {
            for (k, w) in skill.waypoints.iter().enumerate() {
                let target = frame * w.pose;
                let sol = kinematics::solve_ik(&q, &target, 400);
                if !sol.converged() {
                    let t = target.translation.vector;
                    return Err(c.fail(
                        &format!("skills ({}).waypoints[{k}]", skill.name),
                        format!("TCP at [{:.3}, {:.3}, {:.3}]", t.x, t.y, t.z),
                        &format!(
                            "not reachable within the Panda's joint limits (best IK leaves {:.3} m, {:.3} rad)",
                            sol.position_error, sol.orientation_error
                        ),
                    ));
                }
                q = sol.q;
            }
        }
        Ok(())
    }
}

fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    let r = a
        .rotation
        .try_slerp(&b.rotation, s, 1e-9)
        .unwrap_or(b.rotation);
    Isometry3::from_parts(Translation3::from(t), r)
}

/// Runs a skill open-loop: each waypoint is reached along a smooth straight-line interpolation,
/// held, and the gripper is switched when the waypoint asks for a change.
pub fn execute<R: Robot + ?Sized>(
    robot: &mut R,
    skill: &Skill,
    handle_frame: &Isometry3<f64>,
    timing: &Timing,
    gripper: &GripperConfig,
) -> Result<(), R::Error> {
    let start = robot.tcp_pose();
    let frame = match skill.frame {
        Frame::Handle => *handle_frame,
        Frame::StartTcp => start,
        Frame::Base => Isometry3::identity(),
    };
    let mut from = start;
    let mut closed = robot.gripper_width() < CLOSED_BELOW;
    let steps = ((timing.move_time / CONTROL_PERIOD).round() as usize).max(1);
    for w in &skill.waypoints {
        let to = frame * w.pose;
        for i in 1..=steps {
            let s = i as f64 / steps as f64;
            // Smoothstep: zero velocity at both ends of each segment.
            robot.set_tcp_target(interpolate(&from, &to, s * s * (3.0 - 2.0 * s)));
            robot.advance(CONTROL_PERIOD)?;
        }
        robot.advance(timing.settle_time)?;
        from = to;
        if w.close_gripper != closed {
            closed = w.close_gripper;
            if closed {
                robot.gripper_grasp(0.0, gripper.speed, gripper.grasp_force);
            } else {
                robot.gripper_move(0.08, gripper.speed);
            }
            robot.advance(timing.gripper_time)?;
        }
    }
    Ok(())
}
