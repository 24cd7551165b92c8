//! The door's state without door sensing: the handle and hinge angles from what a real cell
//! has. While the fingers hold the handle, the arm's kinematics give them (the TCP turning about
//! the handle axis is the handle's turn, its arc about the hinge axis the door's swing, with the
//! door's geometry from the scene's door model placed where the handle detector saw the handle);
//! between grasps the detector's reports of where the handle is, and the door's own behaviour as
//! the process model: a released lever springs back, an open door's closer swings it shut, and
//! a shut door stays latched until the handle is turned past the latch. A task starts at a shut
//! door with the handle at rest.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use reskill::config::{DoorConfig, HandleVariant};
use reskill::robot::door;

/// Below this hinge angle (rad) a door whose handle is at rest is latched again, as the latch
/// re-engages only on a (nearly) shut door.
const LATCH_ENGAGE: f64 = 0.01;
/// Spread (rad) of an angle the kinematics of the held handle give: the play of the grasp.
const HELD_SIGMA: f64 = 0.03;
/// Spread (rad) of an angle the door's behaviour fixes: a released lever, a latched door.
const AT_REST_SIGMA: f64 = 0.01;
/// The fingers hold the handle when closed on something no wider than the handle's thickness
/// plus this (m) ...
const GRASP_MARGIN: f64 = 0.015;
/// ... with the TCP within this (m) of where the door model puts the grasp point.
const HOLD_DISTANCE: f64 = 0.05;
/// How far a released, open door may swing beyond what its closer does (rad^2/s).
const SWING_NOISE: f64 = 0.05;

/// The scene's door model: the door and handle geometry, and the gripper's empty width.
#[derive(Clone, Debug)]
pub struct DoorModel {
    pub door: DoorConfig,
    pub handle: HandleVariant,
    /// A closed gripper narrower than this (m) holds nothing.
    pub empty_width: f64,
}

/// An angle's mean and variance (rad, rad^2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Angle {
    pub mean: f64,
    pub variance: f64,
}

impl Angle {
    fn at_rest() -> Self {
        Angle {
            mean: 0.0,
            variance: AT_REST_SIGMA * AT_REST_SIGMA,
        }
    }

    fn held(mean: f64) -> Self {
        Angle {
            mean,
            variance: HELD_SIGMA * HELD_SIGMA,
        }
    }
}

/// The grasp, as it was when the fingers closed on the handle.
#[derive(Clone, Copy, Debug)]
struct Hold {
    /// Where the TCP is in the handle's frame.
    point: Vector3<f64>,
    /// The TCP's up axis in the handle's frame.
    up: Vector3<f64>,
}

/// What the arm measures at one instant, in the arm's base frame.
#[derive(Clone, Copy, Debug)]
pub struct Proprioception {
    pub tcp: Vector3<f64>,
    pub tcp_rotation: UnitQuaternion<f64>,
    /// The finger opening (m).
    pub gripper: f64,
}

/// The handle and hinge angles, tracked.
#[derive(Clone, Debug)]
pub struct DoorTracker {
    model: DoorModel,
    turn: Angle,
    hinge: Angle,
    latched: bool,
    /// The shut door's frame in the arm's base frame: its rotation from the detector, its
    /// origin from the handle estimate while the door is shut and the handle at rest.
    rotation: Option<UnitQuaternion<f64>>,
    origin: Option<Vector3<f64>>,
    hold: Option<Hold>,
    last_ns: Option<i64>,
}

/// The angle about the door frame's y axis (the hinge's) from its x axis to `v`.
fn swing_angle(v: &Vector3<f64>) -> f64 {
    (-v.z).atan2(v.x)
}

/// The angle about the z axis (the handle's) from its y axis to `up`.
fn turn_angle(up: &Vector3<f64>) -> f64 {
    (-up.x).atan2(up.y)
}

impl DoorTracker {
    pub fn new(model: DoorModel) -> Self {
        DoorTracker {
            model,
            turn: Angle::at_rest(),
            hinge: Angle::at_rest(),
            latched: true,
            rotation: None,
            origin: None,
            hold: None,
            last_ns: None,
        }
    }

    /// A new task at `stamp_ns`: the door shut and latched, the handle at rest, its place to be
    /// seen again.
    pub fn restart(&mut self, stamp_ns: i64) {
        *self = DoorTracker::new(self.model.clone());
        self.last_ns = Some(stamp_ns);
    }

    /// The handle's turn and the door's swing.
    pub fn angles(&self) -> (Angle, Angle) {
        (self.turn, self.hinge)
    }

    /// The door's behaviour from the last update to `stamp_ns`, while nothing holds the handle.
    fn predict(&mut self, stamp_ns: i64) {
        let dt = self
            .last_ns
            .map_or(0.0, |t| (stamp_ns - t).max(0) as f64 * 1e-9);
        self.last_ns = Some(self.last_ns.map_or(stamp_ns, |t| t.max(stamp_ns)));
        if self.hold.is_some() {
            return;
        }
        self.turn = Angle::at_rest();
        if self.latched {
            self.hinge = Angle::at_rest();
            return;
        }
        let d = &self.model.door;
        // The closer's first-order response: the damping over the spring is its time constant.
        let decay = if d.hinge_spring > 0.0 {
            (-dt * d.hinge_spring / d.hinge_damping.max(1e-6)).exp()
        } else {
            1.0
        };
        self.hinge.mean *= decay;
        self.hinge.variance = self.hinge.variance * decay * decay + SWING_NOISE * dt;
        self.relatch();
    }

    /// A shut door with the handle at rest is latched again.
    fn relatch(&mut self) {
        if self.hinge.mean < LATCH_ENGAGE && self.turn.mean < self.model.door.latch_angle {
            self.latched = true;
            self.hinge = Angle::at_rest();
        }
    }

    /// The shut door's orientation, as the handle detector reports it.
    pub fn door_rotation(&mut self, rotation: UnitQuaternion<f64>) {
        self.rotation = Some(rotation);
    }

    /// How far an unlatched, free door is open by where the handle estimate (`handle`, with
    /// covariance `r`) puts the grasp point. Taken when it is surer than the door's behaviour:
    /// the same estimate taken twice changes nothing, and the estimate (not each detection, in
    /// arrival order) makes a replayed bag's beliefs the recorded ones.
    fn detect(&mut self, origin: &Vector3<f64>, handle: &Vector3<f64>, r: &Matrix3<f64>) {
        let Some(rotation) = self.rotation else {
            return;
        };
        let (d, h) = (&self.model.door, &self.model.handle);
        let axis = door::hinge_axis(d);
        let seen = rotation.inverse() * (handle - origin) - axis;
        let rest = door::grasp_point_in_door(d, h, 0.0, 0.0) - axis;
        let radius = rest.x.hypot(rest.z).max(1e-3);
        let variance = r.trace() / 3.0 / (radius * radius);
        if variance < self.hinge.variance {
            self.hinge = Angle {
                mean: (swing_angle(&seen) - swing_angle(&rest)).clamp(0.0, d.hinge_limit),
                variance,
            };
            self.relatch();
        }
    }

    /// The arm's state at `stamp_ns` with the handle estimate then (the grasp point, in the
    /// arm's base frame, and its covariance): the angles from the kinematics while the fingers
    /// hold the handle, else from the door's behaviour and the estimate.
    pub fn update(
        &mut self,
        arm: &Proprioception,
        handle: Option<&(Vector3<f64>, Matrix3<f64>)>,
        stamp_ns: i64,
    ) {
        self.predict(stamp_ns);
        let Some(rotation) = self.rotation else {
            return;
        };
        let at_rest = self.latched && self.hold.is_none();
        if let Some((handle, _)) = handle.filter(|_| at_rest) {
            let rest = door::grasp_point_in_door(&self.model.door, &self.model.handle, 0.0, 0.0);
            self.origin = Some(handle - rotation * rest);
        }
        let Some(origin) = self.origin else {
            return;
        };
        if let Some((handle, r)) = handle.filter(|_| !self.latched && self.hold.is_none()) {
            self.detect(&origin, handle, r);
        }
        let (d, h) = (&self.model.door, &self.model.handle);
        let tcp = rotation.inverse() * (arm.tcp - origin);
        let up = rotation.inverse() * (arm.tcp_rotation * Vector3::y());
        let closed_on_it =
            arm.gripper > self.model.empty_width && arm.gripper < h.thickness + GRASP_MARGIN;
        let (turned, opened) = (self.turn.mean, self.hinge.mean);
        let grasp = door::grasp_point_in_door(d, h, opened, turned);
        match self.hold {
            None if closed_on_it && (tcp - grasp).norm() < HOLD_DISTANCE => {
                // Into the handle's frame now: the door swung by `opened`, the handle turned by
                // `turned` (`door::point_in_door` undone).
                let (unturn, unswing) =
                    (door::turn(turned).inverse(), door::swing(opened).inverse());
                let axis = door::hinge_axis(d);
                self.hold = Some(Hold {
                    point: unturn * (unswing * (tcp - axis) + axis - door::hub(h)),
                    up: unturn * (unswing * up),
                });
            }
            Some(_) if !closed_on_it => self.hold = None,
            _ => {}
        }
        if let Some(hold) = self.hold {
            self.follow(&hold, &tcp, &up);
        }
    }

    /// The angles of the held handle from the TCP's pose `tcp`, `up` in the shut door's frame.
    fn follow(&mut self, hold: &Hold, tcp: &Vector3<f64>, up: &Vector3<f64>) {
        let (d, h) = (&self.model.door, &self.model.handle);
        let axis = door::hinge_axis(d);
        let mut opened = self.hinge.mean;
        let mut turned = self.turn.mean;
        // The turn given the swing, then the swing given the turn, twice: each depends little
        // on the other.
        for _ in 0..2 {
            // The turn twice: by the TCP's roll (biased when the lever twists in the fingers)
            // and by where the TCP went about the hub (biased by the hub's place, known to the
            // handle estimate's precision); their mean errs less than either.
            let unswing = door::swing(opened).inverse();
            let by_roll = turn_angle(&(unswing * up)) - turn_angle(&hold.up);
            let (x, v) = (hold.point, unswing * (tcp - axis) + axis - door::hub(h));
            let by_place = (x.x * v.y - x.y * v.x).atan2(x.x * v.x + x.y * v.y);
            turned = (0.5 * (by_roll + by_place)).clamp(0.0, d.handle_limit);
            if self.latched && turned >= d.latch_angle {
                self.latched = false;
            }
            opened = if self.latched {
                0.0
            } else {
                let held = door::point_in_door(d, h, 0.0, turned, &hold.point) - axis;
                (swing_angle(&(tcp - axis)) - swing_angle(&held)).clamp(0.0, d.hinge_limit)
            };
        }
        self.turn = Angle::held(turned);
        self.hinge = if self.latched {
            Angle::at_rest()
        } else {
            Angle::held(opened)
        };
        if opened < LATCH_ENGAGE && turned < d.latch_angle {
            self.latched = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reskill::config::SceneConfig;
    use reskill::robot::episode::{episode_rng, sample_placement};
    use reskill::robot::hardware::Robot;
    use reskill::robot::kinematics::Joints;
    use reskill::robot::perception::{SimulatedEstimator, handle_frame};
    use reskill::robot::sim::Sim;
    use reskill::robot::skills::SkillSet;
    use std::convert::Infallible;

    const SIGMA: f64 = 0.02;

    /// The sim with the tracker fed as the estimator feeds it: the arm's state every step, a
    /// noisy handle detection every 10th, the handle estimate off by a fixed error.
    struct Tracked {
        sim: Sim,
        tracker: DoorTracker,
        rng: rand_chacha::ChaCha8Rng,
        estimate_error: Vector3<f64>,
        /// The latest detection and its covariance.
        estimate: (Vector3<f64>, Matrix3<f64>),
        steps: u64,
        /// The angles' errors at each skill's end, where the strategy decides.
        at_ends: Vec<(f64, f64)>,
    }

    impl Tracked {
        fn feed(&mut self) {
            let ns = (self.sim.time() * 1e9).round() as i64;
            let rotation = self.sim.door_frame().rotation;
            if self.steps.is_multiple_of(10) {
                let seen = SimulatedEstimator::new(SIGMA)
                    .estimate(&self.sim.handle_position(), &mut self.rng);
                self.estimate = (seen, Matrix3::identity() * SIGMA * SIGMA);
                self.tracker.door_rotation(rotation);
            }
            let tcp = self.sim.measured_tcp();
            let arm = Proprioception {
                tcp: tcp.translation.vector,
                tcp_rotation: tcp.rotation,
                gripper: self.sim.gripper_opening(),
            };
            // While the door is shut the handle estimate is off by a fixed error; else it is the
            // latest detection.
            let handle = if self.tracker.latched {
                (
                    self.sim.handle_position() + self.estimate_error,
                    self.estimate.1,
                )
            } else {
                self.estimate
            };
            self.tracker.update(&arm, Some(&handle), ns);
        }
    }

    impl Robot for Tracked {
        type Error = Infallible;
        fn tcp_pose(&self) -> nalgebra::Isometry3<f64> {
            self.sim.tcp_pose()
        }
        fn joints(&self) -> Joints {
            self.sim.joints()
        }
        fn gripper_width(&self) -> f64 {
            self.sim.gripper_width()
        }
        fn set_tcp_target(&mut self, target: nalgebra::Isometry3<f64>) {
            self.sim.set_tcp_target(target)
        }
        fn gripper_move(&mut self, width: f64, speed: f64) {
            self.sim.gripper_move(width, speed)
        }
        fn gripper_grasp(&mut self, width: f64, speed: f64, force: f64) {
            self.sim.gripper_grasp(width, speed, force)
        }
        fn advance(&mut self, duration: f64) -> Result<(), Infallible> {
            let steps = (duration / self.sim.scene().physics.dt).round() as u64;
            for _ in 0..steps {
                self.sim.step();
                self.steps += 1;
                self.feed();
            }
            Ok(())
        }
        fn time(&self) -> f64 {
            self.sim.time()
        }
    }

    /// The nominal skills open-loop on a noisy handle estimate, then the gripper opened and the
    /// door left to its closer: the tracked angles against the sim's, and whether the tracker
    /// believed the door open when the skills ended against whether it was.
    fn episode(scene: &SceneConfig, skills: &SkillSet, index: u64) -> (Tracked, bool, bool) {
        let handle = scene.handle(&scene.default_handle).unwrap().clone();
        let mut rng = episode_rng(41, index);
        let placement = sample_placement(scene, &mut rng);
        let sim = Sim::new(scene, &handle, placement).unwrap();
        let estimate_error = SimulatedEstimator::new(SIGMA).estimate(&Vector3::zeros(), &mut rng);
        let frame = handle_frame(
            &sim.door_frame(),
            &(sim.handle_rest_position() + estimate_error),
        );
        let mut tracker = DoorTracker::new(DoorModel {
            door: scene.door.clone(),
            handle,
            empty_width: scene.gripper.empty_width,
        });
        tracker.restart(0);
        let mut arm = Tracked {
            sim,
            tracker,
            rng,
            estimate_error: estimate_error * 0.5,
            estimate: (Vector3::zeros(), Matrix3::identity()),
            steps: 0,
            at_ends: Vec::new(),
        };
        arm.feed();
        for skill in &skills.nominal {
            let Ok(()) = reskill::robot::skills::execute(
                &mut arm,
                skill,
                &frame,
                &skills.timing,
                &scene.gripper,
            );
            let (turn, hinge) = arm.tracker.angles();
            arm.at_ends.push((
                turn.mean - arm.sim.handle_angle(),
                hinge.mean - arm.sim.hinge_angle(),
            ));
        }
        let success = scene.door.success_angle;
        let opened = arm.sim.hinge_angle() >= success;
        let believed = arm.tracker.angles().1.mean >= success;
        arm.gripper_move(0.08, 0.1);
        let Ok(()) = arm.advance(3.0);
        (arm, opened, believed)
    }

    #[test]
    fn the_kinematics_of_the_held_handle_track_the_door_and_its_behaviour_the_rest() {
        let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
        let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
        let (mut opened, mut agreed) = (0, 0);
        for index in 0..16 {
            let (arm, open, believed) = episode(&scene, &skills, index);
            println!(
                "episode {index}: open {open}, believed {believed}, errors at the skills' ends {:.3?}",
                arm.at_ends
            );
            // The swing follows the door where the strategy decides.
            assert!(
                arm.at_ends.iter().all(|e| e.1.abs() < 0.12),
                "episode {index}"
            );
            opened += usize::from(open);
            agreed += usize::from(open == believed);
            // Released, the door swung shut and latched; the tracker knows.
            let (turn, hinge) = arm.tracker.angles();
            assert!(
                arm.tracker.hold.is_none() && arm.tracker.latched,
                "episode {index}"
            );
            assert!(turn.mean == 0.0 && hinge.mean == 0.0, "episode {index}");
            assert!(arm.sim.hinge_angle() < 0.02, "episode {index}");
        }
        assert!((4..16).contains(&opened), "{opened} of 16 opened");
        assert_eq!(agreed, 16);
    }
}
