//! The rapier scene against independent references: the URDF multibody against the published
//! DH kinematics, the latch, snapshots, and determinism across thread counts.

use rand::{Rng, SeedableRng};
use reskill::config::SceneConfig;
use reskill::results::bench::on_threads;
use reskill::results::rollout;
use reskill::robot::episode::run_open_loop;
use reskill::robot::hardware::Robot;
use reskill::robot::kinematics::{self, LOWER, UPPER};
use reskill::robot::perception::handle_frame;
use reskill::robot::sim::{DoorPlacement, Sim};
use reskill::robot::skills::{SkillSet, execute};

fn setup() -> (SceneConfig, SkillSet) {
    let scene = SceneConfig::load(&SceneConfig::default_file()).expect("shipped scene loads");
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).expect("shipped skills load");
    (scene, skills)
}

fn nominal_placement(scene: &SceneConfig) -> DoorPlacement {
    DoorPlacement {
        position: scene.placement.handle_position,
        yaw: 0.0,
    }
}

#[test]
fn urdf_tcp_matches_dh_forward_kinematics() {
    let (scene, _) = setup();
    let handle = scene.handle(&scene.default_handle).unwrap();
    // The door sits far away so that no configuration touches it.
    let far = DoorPlacement {
        position: [5.0, 5.0, 0.8],
        yaw: 0.0,
    };
    let mut sim = Sim::new(&scene, handle, far).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let mut q = [0.0; 7];
        for i in 0..7 {
            q[i] = rng.random_range(LOWER[i]..UPPER[i]);
        }
        sim.set_arm(&q, 0.02);
        let dh = kinematics::tcp_pose(&q);
        let err = (sim.measured_tcp().translation.vector - dh.translation.vector).norm();
        let rot = (sim.measured_tcp().rotation.inverse() * dh.rotation).angle();
        assert!(rot < 1e-4, "orientation differs by {rot} rad at {q:?}");
        worst = worst.max(err);
        let measured = sim.measured_joints();
        for i in 0..7 {
            assert!(
                (measured[i] - q[i]).abs() < 1e-5,
                "joint {i} reads {} for {}",
                measured[i],
                q[i]
            );
        }
    }
    assert!(
        worst < 1e-5,
        "TCP differs from DH forward kinematics by up to {worst} m"
    );
}

#[test]
fn latch_holds_the_door_until_the_handle_is_turned() {
    let (scene, skills) = setup();
    let handle = scene.handle(&scene.default_handle).unwrap();
    let placement = nominal_placement(&scene);
    let mut sim = Sim::new(&scene, handle, placement).unwrap();
    let frame = handle_frame(&sim.door_frame(), &sim.handle_position());
    let (reach, rotate, pull) = (&skills.nominal[0], &skills.nominal[1], &skills.nominal[2]);
    execute(&mut sim, reach, &frame, &skills.timing, &scene.gripper).unwrap();
    assert!(sim.holding_handle(), "the exact estimate grasps the handle");
    let grasped = sim.snapshot();

    // Pulling without turning: the latch keeps the door shut.
    execute(&mut sim, pull, &frame, &skills.timing, &scene.gripper).unwrap();
    assert!(
        sim.hinge_angle() < 0.02,
        "latched door opened to {} rad",
        sim.hinge_angle()
    );

    // From the same grasp, turning first releases the latch and the pull opens the door.
    sim.restore(&grasped);
    execute(&mut sim, rotate, &frame, &skills.timing, &scene.gripper).unwrap();
    assert!(
        sim.handle_angle() >= scene.door.latch_angle,
        "handle at {}",
        sim.handle_angle()
    );
    execute(&mut sim, pull, &frame, &skills.timing, &scene.gripper).unwrap();
    assert!(
        sim.hinge_angle() >= scene.door.success_angle,
        "door at {}",
        sim.hinge_angle()
    );
}

#[test]
fn releasing_the_handle_lets_the_spring_return_it() {
    let (scene, skills) = setup();
    let handle = scene.handle(&scene.default_handle).unwrap();
    let mut sim = Sim::new(&scene, handle, nominal_placement(&scene)).unwrap();
    let frame = handle_frame(&sim.door_frame(), &sim.handle_position());
    execute(
        &mut sim,
        &skills.nominal[0],
        &frame,
        &skills.timing,
        &scene.gripper,
    )
    .unwrap();
    execute(
        &mut sim,
        &skills.nominal[1],
        &frame,
        &skills.timing,
        &scene.gripper,
    )
    .unwrap();
    let turned = sim.handle_angle();
    sim.gripper_move(0.08, scene.gripper.speed);
    sim.advance(0.5).unwrap();
    // Back away along the approach axis so the fingers leave the lever's path.
    let back = sim.tcp_target() * nalgebra::Isometry3::translation(0.0, 0.0, -0.1);
    sim.set_tcp_target(back);
    sim.advance(1.5).unwrap();
    assert!(
        turned > 0.6 && sim.handle_angle() < 0.05,
        "turned {turned}, after release {}",
        sim.handle_angle()
    );
}

#[test]
fn restoring_a_snapshot_replays_bit_for_bit() {
    let (scene, skills) = setup();
    let handle = scene.handle(&scene.default_handle).unwrap();
    let mut sim = Sim::new(&scene, handle, nominal_placement(&scene)).unwrap();
    let frame = handle_frame(&sim.door_frame(), &sim.handle_position());
    execute(
        &mut sim,
        &skills.nominal[0],
        &frame,
        &skills.timing,
        &scene.gripper,
    )
    .unwrap();
    let snap = sim.snapshot();
    let before = sim.world_state();
    execute(
        &mut sim,
        &skills.nominal[1],
        &frame,
        &skills.timing,
        &scene.gripper,
    )
    .unwrap();
    let first = (sim.world_state(), sim.path_length(), sim.time());
    sim.restore(&snap);
    assert_eq!(sim.world_state(), before);
    execute(
        &mut sim,
        &skills.nominal[1],
        &frame,
        &skills.timing,
        &scene.gripper,
    )
    .unwrap();
    let second = (sim.world_state(), sim.path_length(), sim.time());
    assert_eq!(first, second);
    assert_ne!(first.0, before, "the skill moved the world");
}

#[test]
fn same_seed_gives_identical_episodes_whatever_the_thread_count() {
    let (scene, skills) = setup();
    let handle = scene.handle(&scene.default_handle).unwrap();
    let run = |threads: usize| {
        on_threads(threads, || {
            rollout::open_loop(&scene, &skills, handle, 0.02, 11, 12, &|| {})
        })
        .unwrap()
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one, two);
    // Episodes are seeded by their index, not by the order they ran in.
    let single = run_open_loop(&scene, &skills, handle, 0.02, 11, 5).unwrap();
    assert_eq!(single, one[5]);
    assert_ne!(
        one[0].placement, one[1].placement,
        "episodes draw their own placements"
    );
}
