//! The door: a panel on a damped vertical hinge, a handle (lever or knob) on a sprung revolute
//! joint, and a latch that holds the door shut until the handle is turned far enough.
//!
//! Geometry is laid out in the door frame F: origin where the handle axis meets the door
//! surface (at the nominal handle height), x along the door toward its free edge, y up, z into
//! the door. Levers point from the axis toward the hinge (-x); turning the handle pushes the
//! lever down (positive rotation about z); the door opens toward the robot (positive rotation
//! about y at the hinge).

use super::panda::{DOOR_GROUP, ROBOT_GROUP};
use crate::config::{DoorConfig, HandleKind, HandleVariant};
use rapier3d::prelude::*;

/// The latch re-engages only when the door is (nearly) shut.
const LATCH_ENGAGE_ANGLE: f64 = 0.01;

/// Handles of the door inside the physics sets.
#[derive(Clone, Debug)]
pub struct Door {
    pub multibody: MultibodyJointHandle,
    hinge_link: usize,
    handle_link: usize,
    pub panel_body: RigidBodyHandle,
    pub handle_body: RigidBodyHandle,
    pub handle_collider: ColliderHandle,
    /// The grasp point in the handle body's frame.
    grasp_local: Vector,
    /// The grasp point in the world with the handle at rest and the door shut.
    rest_grasp: Vector,
    latch_angle: f64,
    hinge_limit: f64,
    latched: bool,
}

fn cuboid_density(mass: f64, half: [f64; 3]) -> Real {
    (mass / (8.0 * half[0] * half[1] * half[2])) as Real
}

fn v(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as Real, y as Real, z as Real)
}

impl Door {
    /// Builds the door with its frame at `pose` (the door frame F in the world).
    pub fn build(
        cfg: &DoorConfig,
        handle: &HandleVariant,
        pose: Pose,
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        multibodies: &mut MultibodyJointSet,
    ) -> Self {
        let groups = InteractionGroups::new(DOOR_GROUP, ROBOT_GROUP, InteractionTestMode::And);
        let frame = bodies.insert(RigidBodyBuilder::fixed().pose(pose));
        let panel = bodies.insert(RigidBodyBuilder::dynamic().pose(pose).can_sleep(false));
        let half = [cfg.width / 2.0, cfg.height / 2.0, cfg.thickness / 2.0];
        colliders.insert_with_parent(
            ColliderBuilder::cuboid(half[0] as Real, half[1] as Real, half[2] as Real)
                .translation(v(
                    -cfg.hub_from_hinge + half[0],
                    -cfg.hub_height + half[1],
                    half[2],
                ))
                .density(cuboid_density(cfg.mass, half))
                .friction(0.5)
                .collision_groups(groups),
            panel,
            bodies,
        );

        // The handle body's origin sits on its axis, at the door surface.
        let hub = v(0.0, handle.height, 0.0);
        let handle_body = bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(pose * Pose::from_translation(hub))
                .can_sleep(false),
        );
        let stem_radius = 0.008;
        let (grip, stem_from) = match handle.kind {
            HandleKind::Lever => {
                let h = [
                    handle.length / 2.0,
                    handle.thickness / 2.0,
                    handle.depth / 2.0,
                ];
                let grip = ColliderBuilder::cuboid(h[0] as Real, h[1] as Real, h[2] as Real)
                    .translation(v(-h[0], 0.0, -handle.standoff))
                    .density(cuboid_density(handle.mass, h));
                (grip, handle.standoff - h[2])
            }
            HandleKind::Knob => {
                let r = handle.length;
                let grip = ColliderBuilder::ball(r as Real)
                    .translation(v(0.0, 0.0, -handle.standoff))
                    .density(
                        (handle.mass / (4.0 / 3.0 * std::f64::consts::PI * r.powi(3))) as Real,
                    );
                (grip, handle.standoff - 0.8 * r)
            }
        };
        let handle_collider = colliders.insert_with_parent(
            grip.friction(cfg.handle_surface_friction as Real)
                .collision_groups(groups),
            handle_body,
            bodies,
        );
        // The stem joins the grip to the door; it is part of the handle body.
        let stem_half = (stem_from / 2.0).max(1e-3);
        colliders.insert_with_parent(
            ColliderBuilder::cylinder(stem_half as Real, stem_radius as Real)
                .rotation(Vector::X * std::f32::consts::FRAC_PI_2)
                .translation(v(0.0, 0.0, -stem_half))
                .density(100.0)
                .collision_groups(groups),
            handle_body,
            bodies,
        );

        let hinge_anchor = v(-cfg.hub_from_hinge, 0.0, 0.0);
        let hinge = RevoluteJointBuilder::new(Vector::Y)
            .local_anchor1(hinge_anchor)
            .local_anchor2(hinge_anchor)
            .limits([0.0, 0.0])
            .contacts_enabled(false);
        let multibody = multibodies
            .insert(frame, panel, hinge, true)
            .expect("a fresh door panel joins the door frame");
        let turn = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(hub)
            .local_anchor2(Vector::ZERO)
            .limits([0.0, cfg.handle_limit as Real])
            .contacts_enabled(false);
        let handle_joint = multibodies
            .insert(panel, handle_body, turn, true)
            .expect("a fresh handle joins the door panel");

        let hinge_link = multibodies.get(multibody).map_or(0, |(_, l)| l);
        let (mb, handle_link) = multibodies
            .get_mut(handle_joint)
            .expect("the handle joint was just inserted");
        let hinge_dof = mb.link(hinge_link).map_or(0, |l| l.assembly_id());
        let handle_dof = mb.link(handle_link).map_or(0, |l| l.assembly_id());
        mb.damping_mut()[hinge_dof] = cfg.hinge_damping as Real;
        mb.frictions_mut()[handle_dof] = cfg.handle_friction as Real;
        if let Some(link) = mb.link_mut(hinge_link) {
            link.joint.set_spring(3, cfg.hinge_spring as Real, 0.0);
        }
        if let Some(link) = mb.link_mut(handle_link) {
            // Preloaded return spring: its rest angle lies below the lower limit.
            let rest = if cfg.handle_spring > 0.0 {
                -cfg.handle_preload / cfg.handle_spring
            } else {
                0.0
            };
            link.joint
                .set_spring(3, cfg.handle_spring as Real, rest as Real);
        }

        Door {
            multibody,
            hinge_link,
            handle_link,
            panel_body: panel,
            handle_body,
            handle_collider,
            grasp_local: v(-handle.grasp_offset, 0.0, -handle.standoff),
            rest_grasp: (pose * Pose::from_translation(hub)).transform_point(v(
                -handle.grasp_offset,
                0.0,
                -handle.standoff,
            )),
            latch_angle: cfg.latch_angle,
            hinge_limit: cfg.hinge_limit,
            latched: true,
        }
    }

    fn angle(&self, multibodies: &MultibodyJointSet, link: usize) -> f64 {
        multibodies
            .get(self.multibody)
            .and_then(|(mb, _)| mb.link(link))
            .map_or(0.0, |l| l.joint().coords()[3] as f64)
    }

    /// Door opening (rad).
    pub fn hinge_angle(&self, multibodies: &MultibodyJointSet) -> f64 {
        self.angle(multibodies, self.hinge_link)
    }

    /// Handle rotation (rad).
    pub fn handle_angle(&self, multibodies: &MultibodyJointSet) -> f64 {
        self.angle(multibodies, self.handle_link)
    }

    /// World position of the handle's grasp point.
    pub fn grasp_point(&self, bodies: &RigidBodySet) -> Vector {
        bodies[self.handle_body]
            .position()
            .transform_point(self.grasp_local)
    }

    /// Where the grasp point is with the handle at rest and the door shut: the point the skills'
    /// handle frame is anchored at, whatever the handle and door are doing now.
    pub fn rest_grasp_point(&self) -> Vector {
        self.rest_grasp
    }

    /// Engages or releases the latch: the door is held shut while the handle is turned less
    /// than the latch angle and the door is (nearly) closed.
    pub fn update_latch(&mut self, multibodies: &mut MultibodyJointSet) {
        let latched = self.handle_angle(multibodies) < self.latch_angle
            && self.hinge_angle(multibodies) < LATCH_ENGAGE_ANGLE;
        if latched == self.latched {
            return;
        }
        self.latched = latched;
        let upper = if latched {
            0.0
        } else {
            self.hinge_limit as Real
        };
        if let Some((mb, _)) = multibodies.get_mut(self.multibody)
            && let Some(link) = mb.link_mut(self.hinge_link)
        {
            link.joint.data.set_limits(JointAxis::AngX, [0.0, upper]);
        }
    }
}
