//! The paper's hand-engineered recoveries on a hand-built failure: a grasp aimed 4 cm short of
//! the lever, which closes the gripper on nothing in front of it.

use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reskill::config::SceneConfig;
use reskill::farm::Local;
use reskill::method::heuristics;
use reskill::method::precondition::{self, Chain};
use reskill::method::train::{self, TrainConfig};
use reskill::robot::hardware::Robot;
use reskill::robot::sim::{DoorPlacement, Sim};
use reskill::robot::skills::{CLOSED_BELOW, SkillSet};
use reskill::robot::task::Task;
use std::path::Path;

fn task() -> Task {
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&scene.default_handle).unwrap().clone();
    Task {
        scene,
        skills,
        handle,
    }
}

/// The door at its nominal placement after ReachAndGraspHandle ran on an estimate 4 cm too near.
fn missed_grasp(task: &Task) -> Sim {
    let placement = DoorPlacement {
        position: task.scene.placement.handle_position,
        yaw: 0.0,
    };
    let mut sim = Sim::new(&task.scene, &task.handle, placement).unwrap();
    let mut belief = task.exact(&sim);
    belief.frame *= Isometry3::translation(0.0, 0.0, -0.04);
    let Ok(()) = task.run_nominal(&mut sim, 0, &belief);
    assert!(
        !sim.holding_handle() && sim.gripper_width() < CLOSED_BELOW,
        "not a missed grasp with the gripper closed: width {}",
        sim.gripper_width()
    );
    sim
}

/// Position (m) and rotation (rad) from the measured TCP to `target`.
fn tcp_error(sim: &Sim, target: &Isometry3<f64>) -> (f64, f64) {
    let d = sim.tcp_pose().inverse() * target;
    (d.translation.vector.norm(), d.rotation.angle())
}

#[test]
fn recover_to_start_opens_the_gripper_and_returns_to_the_start_pose() {
    let task = task();
    let mut sim = missed_grasp(&task);
    let (far, _) = tcp_error(&sim, &task.start_pose());
    assert!(far > 0.05, "the failure is {far} m from the start");
    let Ok(()) = heuristics::recover_to_start(&task, &mut sim);
    assert!(
        sim.gripper_width() > CLOSED_BELOW,
        "{}",
        sim.gripper_width()
    );
    let (dp, dr) = tcp_error(&sim, &task.start_pose());
    assert!(dp < 0.005 && dr < 0.05, "{dp} m, {dr} rad from the start");
}

fn chain(task: &Task) -> Chain {
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/train-tiny.yaml");
    let cfg = TrainConfig::load(&tiny).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let samples = train::chaining_samples(&Local, task, &cfg.chaining, cfg.seed).unwrap();
    precondition::chain(task, &samples, &cfg.chaining, &mut rng).unwrap()
}

#[test]
fn recover_to_prev_reaches_a_state_of_the_failed_skills_precondition() {
    let task = task();
    let chain = chain(&task);
    // Failed skill 0: back to where a grasp starts, gripper open. Failed skill 1 (as if the grasp
    // had been made and lost): a fresh grasp of the lever, fingers opened first, closed there.
    for failed in [0, 1] {
        for seed in 0..3 {
            let mut sim = missed_grasp(&task);
            let rho = &chain.preconditions[failed];
            assert!(!rho.holds(&sim.world_state()), "skill {failed} could run");
            let belief = task.exact(&sim);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let Ok(target) =
                heuristics::recover_to_precondition(&task, &mut sim, rho, &belief, &mut rng);
            let case = format!("skill {failed}, draw {seed}");
            assert_eq!(target.close_gripper, failed == 1, "{case}");
            assert_eq!(
                sim.gripper_width() < CLOSED_BELOW,
                target.close_gripper,
                "{case}"
            );
            // In free space the TCP reaches the drawn pose; closed on the lever, the lever may
            // hold it a few millimetres short.
            let (dp, dr) = tcp_error(&sim, &target.pose);
            let tolerance = if failed == 0 { 0.005 } else { 0.01 };
            assert!(dp < tolerance && dr < 0.05, "{case}: {dp} m, {dr} rad");
            let p = rho.probability(&sim.world_state());
            assert!(p > 0.5, "{case}: rho {p}");
        }
    }
}
