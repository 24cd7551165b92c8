//! The door task as the paper sets it: the nominal skills open the door when the handle position
//! is known, and fail in all the physical ways when it is off by a few centimetres.

use reskill::config::SceneConfig;
use reskill::results::rollout::{self, Summary};
use reskill::robot::skills::SkillSet;

fn summary(sigma: f64, episodes: u64) -> Summary {
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&scene.default_handle).unwrap();
    let eps = rollout::open_loop(&scene, &skills, handle, sigma, 1, episodes, &|| {}).unwrap();
    Summary::of(&eps)
}

#[test]
fn exact_handle_estimate_opens_the_door() {
    let s = summary(0.0, 200);
    assert!(
        s.success_rate >= 0.99,
        "success {} with sigma 0: {s:?}",
        s.success_rate
    );
    assert!(
        s.mean_cost_m > 0.3 && s.mean_cost_m < 1.0,
        "cost {}",
        s.mean_cost_m
    );
}

#[test]
fn two_centimetre_noise_fails_in_every_physical_way() {
    let s = summary(0.02, 200);
    assert!(
        (0.5..=0.85).contains(&s.success_rate),
        "success {} with sigma 2 cm: {s:?}",
        s.success_rate
    );
    for kind in ["missed-grasp", "handle-not-turned", "slip-while-pulling"] {
        assert!(s.failures[kind] > 0, "no {kind} in {:?}", s.failures);
    }
    let failed: usize = s.failures.values().sum();
    assert_eq!(
        failed,
        s.episodes - s.successes,
        "every failed episode has a kind"
    );
}

/// What a robot that perceives the handle where it is now (not at rest) believes: the handle
/// frame anchored at the rest pose, recovered from the door's yaw and the handle and hinge
/// angles. From the true state it is the exact belief, with the door shut or opened.
#[test]
fn the_belief_of_a_true_state_is_anchored_at_the_handles_rest_pose() {
    use reskill::robot::episode::{episode_rng, sample_placement};
    use reskill::robot::sim::Sim;
    use reskill::robot::task::Task;
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&scene.default_handle).unwrap().clone();
    let task = Task {
        scene,
        skills,
        handle,
    };
    let mut moved = 0.0f64;
    for index in 0..4 {
        let mut rng = episode_rng(3, index);
        let placement = sample_placement(&task.scene, &mut rng);
        let mut sim = Sim::new(&task.scene, &task.handle, placement).unwrap();
        for i in 0..task.skills.nominal.len() {
            let exact = task.exact(&sim);
            let Ok(()) = task.run_nominal(&mut sim, i, &exact);
            let exact = task.exact(&sim);
            let belief = task.belief(sim.world_state());
            let off = belief.frame.translation.vector - exact.frame.translation.vector;
            assert!(
                off.norm() < 1e-3,
                "episode {index} skill {i}: off by {off:?}"
            );
            assert!(belief.frame.rotation.angle_to(&exact.frame.rotation) < 1e-9);
            moved = moved.max((sim.handle_position() - sim.handle_rest_position()).norm());
        }
    }
    assert!(
        moved > 0.05,
        "the handle never left its rest pose ({moved} m)"
    );
}
