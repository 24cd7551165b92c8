//! One episode of the door task: sample a door placement, perceive the handle, run skills on the
//! simulator, and record the true state around every skill, the cost and how it failed.

use crate::config::{HandleVariant, SceneConfig};
use crate::robot::hardware::Robot;
use crate::robot::perception::{SimulatedEstimator, handle_frame};
use crate::robot::sim::{DoorPlacement, Sim, SimError};
use crate::robot::skills::{self, SkillSet};
use crate::robot::world::WorldState;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Tracking error beyond which the arm counts as blocked (m).
const BLOCKED_ERROR: f64 = 0.02;

/// How a nominal execution failed, judged from the true state after each skill.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FailureKind {
    /// The fingers closed without the handle between them.
    MissedGrasp,
    /// The handle was not turned past the latch.
    HandleNotTurned,
    /// The grasp was lost while pulling, before the door was open.
    SlipWhilePulling,
    /// The arm could not reach its target (something was in the way).
    Blocked,
    /// The door did not open for another reason.
    Other,
}

impl FailureKind {
    pub const ALL: [FailureKind; 5] = [
        FailureKind::MissedGrasp,
        FailureKind::HandleNotTurned,
        FailureKind::SlipWhilePulling,
        FailureKind::Blocked,
        FailureKind::Other,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FailureKind::MissedGrasp => "missed-grasp",
            FailureKind::HandleNotTurned => "handle-not-turned",
            FailureKind::SlipWhilePulling => "slip-while-pulling",
            FailureKind::Blocked => "blocked",
            FailureKind::Other => "other",
        }
    }
}

/// Where and how an episode failed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Failure {
    /// The skill after which the failure was first seen.
    pub stage: String,
    pub kind: FailureKind,
}

/// The true state before and after one skill.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkillRecord {
    pub skill: String,
    pub start: WorldState,
    pub end: WorldState,
}

/// The record of one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Episode {
    pub index: u64,
    pub handle: String,
    pub placement: [f64; 4],
    pub success: bool,
    pub hinge_angle: f64,
    /// Distance travelled by the TCP (m): the paper's cost.
    pub cost_m: f64,
    /// Simulated duration (s).
    pub sim_time_s: f64,
    pub skills: Vec<SkillRecord>,
    pub failure: Option<Failure>,
}

/// The random stream of episode `index` of a run seeded with `seed`: independent of the order
/// and the thread the episodes run on.
pub fn episode_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// A random door placement within the configured ranges.
pub fn sample_placement<R: Rng + ?Sized>(scene: &SceneConfig, rng: &mut R) -> DoorPlacement {
    let p = &scene.placement;
    let mut uniform = |half: f64| {
        if half > 0.0 {
            rng.random_range(-half..=half)
        } else {
            0.0
        }
    };
    let offset = [
        uniform(p.position_range[0]),
        uniform(p.position_range[1]),
        uniform(p.position_range[2]),
    ];
    DoorPlacement {
        position: [
            p.handle_position[0] + offset[0],
            p.handle_position[1] + offset[1],
            p.handle_position[2] + offset[2],
        ],
        yaw: uniform(p.yaw_range),
    }
}

/// Runs the nominal skills open-loop: the handle is perceived once, with noise `sigma`, and all
/// three skills run on that estimate.
pub fn run_open_loop(
    scene: &SceneConfig,
    skills: &SkillSet,
    handle: &HandleVariant,
    sigma: f64,
    seed: u64,
    index: u64,
) -> Result<Episode, SimError> {
    let estimator = SimulatedEstimator::new(sigma);
    run_on_estimate(scene, skills, handle, seed, index, &mut |truth, rng| {
        estimator.estimate(truth, rng)
    })
}

/// [`run_open_loop`] with the handle estimate off by `error` (m, world frame) instead of a
/// noise draw: the door placement is episode `index`'s all the same.
pub fn run_on_estimate_error(
    scene: &SceneConfig,
    skills: &SkillSet,
    handle: &HandleVariant,
    error: [f64; 3],
    seed: u64,
    index: u64,
) -> Result<Episode, SimError> {
    run_on_estimate(scene, skills, handle, seed, index, &mut |truth, _| {
        truth + Vector3::from(error)
    })
}

/// The nominal skills open loop on the handle estimate `estimate` makes of the true handle.
fn run_on_estimate(
    scene: &SceneConfig,
    skills: &SkillSet,
    handle: &HandleVariant,
    seed: u64,
    index: u64,
    estimate: &mut dyn FnMut(&Vector3<f64>, &mut ChaCha8Rng) -> Vector3<f64>,
) -> Result<Episode, SimError> {
    let mut rng = episode_rng(seed, index);
    let placement = sample_placement(scene, &mut rng);
    let mut sim = Sim::new(scene, handle, placement)?;
    let estimate = estimate(&sim.handle_position(), &mut rng);
    let frame = handle_frame(&sim.door_frame(), &estimate);
    let mut records = Vec::new();
    let mut failure = None;
    for skill in &skills.nominal {
        let start = sim.world_state();
        let Ok(()) = skills::execute(&mut sim, skill, &frame, &skills.timing, &scene.gripper);
        let end = sim.world_state();
        if failure.is_none() {
            failure = stage_failure(&sim, &skill.name).map(|kind| Failure {
                stage: skill.name.clone(),
                kind,
            });
        }
        records.push(SkillRecord {
            skill: skill.name.clone(),
            start,
            end,
        });
    }
    let hinge = sim.hinge_angle();
    let success = hinge >= scene.door.success_angle;
    let failure = if success {
        None
    } else {
        failure.or(Some(Failure {
            stage: skills::NOMINAL[2].to_string(),
            kind: FailureKind::Other,
        }))
    };
    Ok(Episode {
        index,
        handle: handle.name.clone(),
        placement: [
            placement.position[0],
            placement.position[1],
            placement.position[2],
            placement.yaw,
        ],
        success,
        hinge_angle: hinge,
        cost_m: sim.path_length(),
        sim_time_s: sim.time(),
        skills: records,
        failure,
    })
}

/// The failure seen right after the nominal skill `skill`, if any.
pub fn stage_failure(sim: &Sim, skill: &str) -> Option<FailureKind> {
    let door = &sim.scene().door;
    match skill {
        "ReachAndGraspHandle" => {
            if sim.holding_handle() {
                None
            } else {
                let error = (sim.measured_tcp().translation.vector
                    - sim.tcp_target().translation.vector)
                    .norm();
                Some(if error > BLOCKED_ERROR {
                    FailureKind::Blocked
                } else {
                    FailureKind::MissedGrasp
                })
            }
        }
        "RotateHandle" => {
            (sim.handle_angle() < door.latch_angle).then_some(FailureKind::HandleNotTurned)
        }
        _ => (sim.hinge_angle() < door.success_angle && !sim.holding_handle())
            .then_some(FailureKind::SlipWhilePulling),
    }
}
