//! The door's kinematics, shared by the simulator and the state estimator: where a point on
//! the handle is for given hinge and handle angles. Laid out in the door frame F of the shut
//! door (origin where the handle axis meets the door surface at the nominal handle height, x
//! along the door toward its free edge, y up, z into the door); the handle turns about z at its
//! hub, the door about y at its hinge (positive: the lever down, the door toward the robot).

use crate::config::{DoorConfig, HandleVariant};
use nalgebra::{Isometry3, Point3, Rotation3, Vector3};

/// The handle's hub (where its axis meets the door surface) in F.
pub fn hub(handle: &HandleVariant) -> Vector3<f64> {
    Vector3::new(0.0, handle.height, 0.0)
}

/// A point on the hinge axis in F.
pub fn hinge_axis(cfg: &DoorConfig) -> Vector3<f64> {
    Vector3::new(-cfg.hub_from_hinge, 0.0, 0.0)
}

/// The handle's turn about its axis.
pub fn turn(angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), angle)
}

/// The door's swing about its hinge.
pub fn swing(angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), angle)
}

/// The grasp point in the handle's own frame (origin at the hub, F's axes at rest).
pub fn grasp_on_handle(handle: &HandleVariant) -> Vector3<f64> {
    Vector3::new(-handle.grasp_offset, 0.0, -handle.standoff)
}

/// Where `on_handle` (a point in the handle's frame) is in F with the door opened by `hinge`
/// and the handle turned by `turn` (rad): the two joints' rotations applied to its rest position.
pub fn point_in_door(
    cfg: &DoorConfig,
    handle: &HandleVariant,
    hinge: f64,
    turned: f64,
    on_handle: &Vector3<f64>,
) -> Vector3<f64> {
    let axis = hinge_axis(cfg);
    axis + swing(hinge) * (hub(handle) + turn(turned) * on_handle - axis)
}

/// Where the handle's grasp point is in F with the door opened by `hinge` and the handle
/// turned by `turn` (rad).
pub fn grasp_point_in_door(
    cfg: &DoorConfig,
    handle: &HandleVariant,
    hinge: f64,
    turn: f64,
) -> Vector3<f64> {
    point_in_door(cfg, handle, hinge, turn, &grasp_on_handle(handle))
}

/// Where the handle's grasp point is with the door shut, given the door frame in the world.
pub fn grasp_point(door_frame: &Isometry3<f64>, handle: &HandleVariant) -> Vector3<f64> {
    door_frame
        .transform_point(&Point3::from(hub(handle) + grasp_on_handle(handle)))
        .coords
}
