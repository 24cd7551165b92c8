//! Poses between nalgebra and geometry_msgs, as every node that sends or reads one needs them.

use nalgebra::{Isometry3, Quaternion, UnitQuaternion};
use reskill_msgs::geometry_msgs::{Point, Pose};

/// A unit quaternion kept bit for bit when it already is one (so a pose sent over DDS drives
/// the arm exactly as the in-process target would), normalised otherwise.
pub fn unit(q: Quaternion<f64>) -> UnitQuaternion<f64> {
    if (q.norm_squared() - 1.0).abs() < 1e-12 {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::new_normalize(q)
    }
}

/// A pose as geometry_msgs has it.
pub fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: reskill_msgs::geometry_msgs::Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}
