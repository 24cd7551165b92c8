//! Panda kinematics from the published modified-DH parameters, in f64: forward kinematics of the
//! tool centre point (TCP), its geometric Jacobian, and damped-least-squares inverse kinematics.
//!
//! This is independent of the URDF and of rapier: the simulator's multibody is checked against it,
//! and the task-space controller uses it to turn end-effector targets into joint targets.

use nalgebra::{Isometry3, Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::FRAC_PI_2;

/// Arm joints of the Panda.
pub const N_JOINTS: usize = 7;
/// Joint angles of the arm (rad).
pub type Joints = [f64; N_JOINTS];

const DH_A: Joints = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
const DH_D: Joints = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
const DH_ALPHA: Joints = [
    0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2,
];
/// Flange offset along joint 7's axis (m).
pub const FLANGE: f64 = 0.107;
/// Hand TCP offset along the flange z axis (m).
pub const TCP_OFFSET: f64 = 0.1034;
/// The hand is mounted rotated by -45 degrees about the flange z axis.
pub const HAND_YAW: f64 = -std::f64::consts::FRAC_PI_4;

/// Joint position limits (rad).
pub const LOWER: Joints = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
pub const UPPER: Joints = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits (rad/s).
pub const VELOCITY: Joints = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Joint torque limits (N m).
pub const EFFORT: Joints = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];

/// The Panda's "ready" configuration, used to resolve redundancy.
pub const READY: Joints = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

fn rot_x(a: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a)
}

fn rot_z(a: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
}

/// Modified DH link transform: Rx(alpha) Tx(a) Rz(theta) Tz(d).
fn dh(alpha: f64, a: f64, theta: f64, d: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), rot_x(alpha))
        * Isometry3::translation(a, 0.0, 0.0)
        * Isometry3::from_parts(Translation3::new(0.0, 0.0, d), rot_z(theta))
}

/// The transform from joint frame 7 to the TCP (flange, hand yaw, TCP offset).
fn flange_to_tcp() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(0.0, 0.0, FLANGE), rot_z(HAND_YAW))
        * Isometry3::translation(0.0, 0.0, TCP_OFFSET)
}

/// Frames of joints 1..7 in the base frame (each frame's z axis is its joint axis).
pub fn joint_frames(q: &Joints) -> [Isometry3<f64>; N_JOINTS] {
    let mut frames = [Isometry3::identity(); N_JOINTS];
    let mut t = Isometry3::identity();
    for i in 0..N_JOINTS {
        t *= dh(DH_ALPHA[i], DH_A[i], q[i], DH_D[i]);
        frames[i] = t;
    }
    frames
}

/// Pose of the hand frame (flange rotated by the hand yaw) in the base frame.
pub fn hand_pose(q: &Joints) -> Isometry3<f64> {
    joint_frames(q)[N_JOINTS - 1]
        * Isometry3::from_parts(Translation3::new(0.0, 0.0, FLANGE), rot_z(HAND_YAW))
}

/// Pose of the TCP in the base frame.
pub fn tcp_pose(q: &Joints) -> Isometry3<f64> {
    joint_frames(q)[N_JOINTS - 1] * flange_to_tcp()
}

/// Geometric Jacobian of the TCP (rows: linear velocity, angular velocity; base frame).
pub fn jacobian(q: &Joints) -> SMatrix<f64, 6, N_JOINTS> {
    let frames = joint_frames(q);
    let p_tcp = (frames[N_JOINTS - 1] * flange_to_tcp()).translation.vector;
    let mut j = SMatrix::<f64, 6, N_JOINTS>::zeros();
    for (i, f) in frames.iter().enumerate() {
        let z = f.rotation * Vector3::z();
        let lin = z.cross(&(p_tcp - f.translation.vector));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}

/// Pose error from `current` to `target`: translation and rotation vector, both in the base frame.
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Damped-least-squares step toward `target`, with a null-space pull toward `rest`.
///
/// `max_step` bounds the task-space error followed in one step (m and rad), which keeps the
/// linearisation valid far from the target.
pub fn ik_step(
    q: &Joints,
    target: &Isometry3<f64>,
    rest: &Joints,
    damping: f64,
    max_step: f64,
) -> Joints {
    let j = jacobian(q);
    let mut e = pose_error(&tcp_pose(q), target);
    let norm = e.norm();
    if norm > max_step {
        e *= max_step / norm;
    }
    let jjt = j * j.transpose() + Matrix6::identity() * (damping * damping);
    let Some(inv) = jjt.try_inverse() else {
        return *q;
    };
    let pinv = j.transpose() * inv;
    let dq_task = pinv * e;
    // Null-space motion toward the rest posture resolves the arm's redundancy.
    let mut dq_rest = SMatrix::<f64, N_JOINTS, 1>::zeros();
    for i in 0..N_JOINTS {
        dq_rest[i] = 0.05 * (rest[i] - q[i]);
    }
    let null = SMatrix::<f64, N_JOINTS, N_JOINTS>::identity() - pinv * j;
    let dq = dq_task + null * dq_rest;
    let mut out = *q;
    for i in 0..N_JOINTS {
        out[i] = (q[i] + dq[i]).clamp(LOWER[i], UPPER[i]);
    }
    out
}

/// Result of solving inverse kinematics to convergence.
#[derive(Clone, Copy, Debug)]
pub struct IkSolution {
    pub q: Joints,
    /// Remaining position error (m).
    pub position_error: f64,
    /// Remaining orientation error (rad).
    pub orientation_error: f64,
}

impl IkSolution {
    /// Whether the solution reaches the target within 1 mm and 0.01 rad.
    pub fn converged(&self) -> bool {
        self.position_error < 1e-3 && self.orientation_error < 1e-2
    }
}

/// Solves IK from `seed` by iterating damped-least-squares steps within the joint limits.
pub fn solve_ik(seed: &Joints, target: &Isometry3<f64>, iterations: usize) -> IkSolution {
    let mut q = *seed;
    for _ in 0..iterations {
        q = ik_step(&q, target, seed, 0.01, 0.05);
    }
    let e = pose_error(&tcp_pose(&q), target);
    IkSolution {
        q,
        position_error: e.fixed_rows::<3>(0).norm(),
        orientation_error: e.fixed_rows::<3>(3).norm(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ready_pose_matches_known_tcp() {
        // The ready pose puts the TCP ~0.307 m ahead and ~0.59 m above the base, pointing down.
        let t = tcp_pose(&READY);
        let p = t.translation.vector;
        assert!((p.x - 0.3069).abs() < 1e-3, "x = {}", p.x);
        assert!(p.y.abs() < 1e-9, "y = {}", p.y);
        assert!((p.z - 0.4869).abs() < 1e-3, "z = {}", p.z);
        let approach = t.rotation * Vector3::z();
        assert!((approach - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.3];
        let j = jacobian(&q);
        let h = 1e-6;
        for i in 0..N_JOINTS {
            let mut qp = q;
            qp[i] += h;
            let e = pose_error(&tcp_pose(&q), &tcp_pose(&qp)) / h;
            for r in 0..6 {
                assert!((e[r] - j[(r, i)]).abs() < 1e-5, "J[{r},{i}]");
            }
        }
    }

    #[test]
    fn ik_reaches_a_reachable_pose() {
        let q_goal = [0.2, 0.1, -0.1, -1.9, 0.1, 2.0, 0.5];
        let target = tcp_pose(&q_goal);
        let sol = solve_ik(&READY, &target, 300);
        assert!(sol.converged(), "{sol:?}");
    }
}
