//! Configuration files (YAML): the scene (physics, controller, gripper, door, placement, handle
//! variants, perception) and the skills. Every value is checked on load; a bad one is reported
//! with the file, the field and the value.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A configuration error naming the file, the field and the offending value.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: field `{field}` = {value}: {reason}")]
    Invalid {
        file: PathBuf,
        field: String,
        value: String,
        reason: String,
    },
}

/// Collects the problems found while validating one file.
pub(crate) struct Check<'a> {
    file: &'a Path,
}

impl<'a> Check<'a> {
    pub(crate) fn new(file: &'a Path) -> Self {
        Self { file }
    }

    pub(crate) fn fail(
        &self,
        field: &str,
        value: impl std::fmt::Display,
        reason: &str,
    ) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    /// A finite number within [lo, hi].
    pub(crate) fn range(&self, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
        if !v.is_finite() {
            return Err(self.fail(field, v, "must be a finite number"));
        }
        if v < lo || v > hi {
            return Err(self.fail(field, v, &format!("must be within [{lo}, {hi}]")));
        }
        Ok(())
    }

    /// A finite number strictly greater than zero and at most `hi`.
    pub(crate) fn positive(&self, field: &str, v: f64, hi: f64) -> Result<(), ConfigError> {
        if !v.is_finite() {
            return Err(self.fail(field, v, "must be a finite number"));
        }
        if v <= 0.0 || v > hi {
            return Err(self.fail(field, v, &format!("must be > 0 and <= {hi}")));
        }
        Ok(())
    }
}

/// Reads and parses a YAML file into `T` (unknown fields are errors, so typos are caught).
pub(crate) fn read_yaml<T: for<'de> Deserialize<'de>>(file: &Path) -> Result<T, ConfigError> {
    let text = crate::input::read_text(file, crate::input::CONFIG).map_err(|source| {
        ConfigError::Read {
            file: file.to_path_buf(),
            source,
        }
    })?;
    parse_yaml(file, &text)
}

pub(crate) fn parse_yaml<T: for<'de> Deserialize<'de>>(
    file: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    serde_yaml_ng::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_path_buf(),
        message: e.to_string(),
    })
}

/// The directory holding the shipped configuration (`config/` of the source tree).
pub fn default_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config")
}

/// Physics integration settings.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics time step (s).
    pub dt: f64,
    /// Constraint solver iterations per step.
    pub solver_iterations: usize,
    /// Natural frequency of contact constraints (Hz); stiffer contacts keep fingers from sinking in.
    pub contact_frequency: f64,
}

/// Task-space tracking: IK on the commanded joint targets feeding torque-limited joint motors.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Joint motor stiffness per joint (N m / rad).
    pub stiffness: [f64; 7],
    /// Joint motor damping per joint (N m s / rad).
    pub damping: [f64; 7],
    /// Damping of the least-squares IK (m).
    pub ik_damping: f64,
    /// Largest task-space error the IK follows in one physics step (m or rad).
    pub ik_max_step: f64,
    /// Largest gap between a joint's target and its measured angle (rad): bounds the torque the
    /// arm exerts when blocked, as an impedance controller would.
    pub max_joint_lag: f64,
}

/// The parallel gripper.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GripperConfig {
    /// Grasp force (N).
    pub grasp_force: f64,
    /// Force limit of a plain move (N).
    pub move_force: f64,
    /// Finger speed (m/s).
    pub speed: f64,
    /// Friction coefficient of the finger pads.
    pub friction: f64,
    /// Below this opening (m) a closed gripper holds nothing.
    pub empty_width: f64,
}

/// The door, its hinge, the handle joint and the latch.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DoorConfig {
    pub width: f64,
    pub height: f64,
    pub thickness: f64,
    pub mass: f64,
    /// Horizontal distance from the hinge axis to the handle's rotation axis (m).
    pub hub_from_hinge: f64,
    /// Height of the handle axis above the bottom of the door (m).
    pub hub_height: f64,
    /// Hinge damping (N m s / rad).
    pub hinge_damping: f64,
    /// Door closer: a spring pulling the door shut (N m / rad).
    pub hinge_spring: f64,
    /// Upper limit of the hinge (rad).
    pub hinge_limit: f64,
    /// Handle return spring (N m / rad) and its preload at the closed position (N m).
    pub handle_spring: f64,
    pub handle_preload: f64,
    /// Dry friction of the handle joint (N m).
    pub handle_friction: f64,
    /// Friction coefficient of the handle's surface.
    pub handle_surface_friction: f64,
    /// Upper limit of the handle rotation (rad).
    pub handle_limit: f64,
    /// The latch holds the door shut while the handle is turned less than this (rad).
    pub latch_angle: f64,
    /// Hinge angle that counts as the door opened (rad).
    pub success_angle: f64,
}

/// Random placement of the door in front of the robot.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlacementConfig {
    /// Nominal position of the handle's grasp point in the robot base frame (m).
    pub handle_position: [f64; 3],
    /// Half-widths of the uniform position offsets per axis (m).
    pub position_range: [f64; 3],
    /// Half-width of the uniform yaw offset of the door about the vertical (rad).
    pub yaw_range: f64,
}

/// Shape of a handle.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum HandleKind {
    Lever,
    Knob,
}

/// A handle variant: the lever (or knob) that the robot grasps.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HandleVariant {
    pub name: String,
    pub kind: HandleKind,
    /// Lever length from the axis (m); for a knob, its radius.
    pub length: f64,
    /// Vertical thickness of the lever (m).
    pub thickness: f64,
    /// Depth of the lever along the door normal (m).
    pub depth: f64,
    /// Distance of the lever in front of the door surface (m).
    pub standoff: f64,
    /// Vertical offset of the handle axis from the nominal placement (m).
    pub height: f64,
    /// Distance from the axis to the point the perception reports and the skills grasp (m).
    pub grasp_offset: f64,
    /// Mass of the handle (kg).
    pub mass: f64,
}

/// Perception of the handle.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PerceptionConfig {
    /// Standard deviation of the handle position estimate per axis (m).
    pub sigma: f64,
}

/// The scene: everything the simulator needs.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    pub physics: PhysicsConfig,
    pub controller: ControllerConfig,
    pub gripper: GripperConfig,
    /// Arm configuration at the start of an episode (rad).
    pub start_joints: [f64; 7],
    pub door: DoorConfig,
    pub placement: PlacementConfig,
    /// Name of the handle used unless another is asked for.
    pub default_handle: String,
    pub handles: Vec<HandleVariant>,
    pub perception: PerceptionConfig,
}

impl SceneConfig {
    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let cfg: Self = read_yaml(file)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    pub fn from_str(file: &Path, text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = parse_yaml(file, text)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// The shipped scene (`config/scene.yaml`).
    pub fn default_file() -> PathBuf {
        default_dir().join("scene.yaml")
    }

    /// The handle variant called `name`.
    pub fn handle(&self, name: &str) -> Option<&HandleVariant> {
        self.handles.iter().find(|h| h.name == name)
    }

    fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let c = Check::new(file);
        let p = &self.physics;
        c.positive("physics.dt", p.dt, 0.02)?;
        if p.solver_iterations == 0 || p.solver_iterations > 64 {
            return Err(c.fail(
                "physics.solver_iterations",
                p.solver_iterations,
                "must be within [1, 64]",
            ));
        }
        c.positive("physics.contact_frequency", p.contact_frequency, 1000.0)?;
        let k = &self.controller;
        for i in 0..7 {
            c.positive(&format!("controller.stiffness[{i}]"), k.stiffness[i], 1e5)?;
            c.positive(&format!("controller.damping[{i}]"), k.damping[i], 1e4)?;
        }
        c.positive("controller.ik_damping", k.ik_damping, 1.0)?;
        c.positive("controller.ik_max_step", k.ik_max_step, 1.0)?;
        c.positive("controller.max_joint_lag", k.max_joint_lag, 3.0)?;
        let g = &self.gripper;
        c.positive("gripper.grasp_force", g.grasp_force, 140.0)?;
        c.positive("gripper.move_force", g.move_force, 140.0)?;
        c.positive("gripper.speed", g.speed, 0.2)?;
        c.positive("gripper.friction", g.friction, 5.0)?;
        c.range("gripper.empty_width", g.empty_width, 0.0, 0.08)?;
        for i in 0..7 {
            let (lo, hi) = (
                crate::robot::kinematics::LOWER[i],
                crate::robot::kinematics::UPPER[i],
            );
            c.range(&format!("start_joints[{i}]"), self.start_joints[i], lo, hi)?;
        }
        let d = &self.door;
        c.positive("door.width", d.width, 2.0)?;
        c.positive("door.height", d.height, 3.0)?;
        c.positive("door.thickness", d.thickness, 0.2)?;
        c.positive("door.mass", d.mass, 100.0)?;
        c.positive("door.hub_from_hinge", d.hub_from_hinge, d.width)?;
        c.positive("door.hub_height", d.hub_height, d.height)?;
        c.range("door.hinge_damping", d.hinge_damping, 0.0, 1e3)?;
        c.positive("door.hinge_limit", d.hinge_limit, 3.0)?;
        c.range("door.handle_spring", d.handle_spring, 0.0, 1e3)?;
        c.range("door.handle_preload", d.handle_preload, 0.0, 1e2)?;
        c.range("door.handle_friction", d.handle_friction, 0.0, 1e2)?;
        c.range("door.hinge_spring", d.hinge_spring, 0.0, 1e3)?;
        c.positive(
            "door.handle_surface_friction",
            d.handle_surface_friction,
            5.0,
        )?;
        c.positive("door.handle_limit", d.handle_limit, 3.0)?;
        c.positive("door.latch_angle", d.latch_angle, d.handle_limit)?;
        c.positive("door.success_angle", d.success_angle, d.hinge_limit)?;
        let pl = &self.placement;
        for i in 0..3 {
            c.range(
                &format!("placement.handle_position[{i}]"),
                pl.handle_position[i],
                -1.5,
                1.5,
            )?;
            c.range(
                &format!("placement.position_range[{i}]"),
                pl.position_range[i],
                0.0,
                0.5,
            )?;
        }
        c.range("placement.yaw_range", pl.yaw_range, 0.0, 1.0)?;
        if self.handles.is_empty() {
            return Err(c.fail("handles", "[]", "at least one handle variant is needed"));
        }
        for (i, h) in self.handles.iter().enumerate() {
            let f = |name: &str| format!("handles[{i}] ({}).{name}", h.name);
            if self.handles[..i].iter().any(|o| o.name == h.name) {
                return Err(c.fail(
                    &format!("handles[{i}].name"),
                    &h.name,
                    "duplicate handle name",
                ));
            }
            c.positive(&f("length"), h.length, 0.5)?;
            c.positive(&f("thickness"), h.thickness, 0.1)?;
            c.positive(&f("depth"), h.depth, 0.1)?;
            c.positive(&f("standoff"), h.standoff, 0.3)?;
            c.range(&f("height"), h.height, -0.3, 0.3)?;
            c.range(&f("grasp_offset"), h.grasp_offset, 0.0, h.length)?;
            c.positive(&f("mass"), h.mass, 10.0)?;
            if h.standoff <= h.depth / 2.0 {
                return Err(c.fail(
                    &f("standoff"),
                    h.standoff,
                    "must exceed half the depth (the handle would sit inside the door)",
                ));
            }
        }
        if self.handle(&self.default_handle).is_none() {
            return Err(c.fail(
                "default_handle",
                &self.default_handle,
                "no handle variant has this name",
            ));
        }
        c.range("perception.sigma", self.perception.sigma, 0.0, 0.5)?;
        Ok(())
    }
}
