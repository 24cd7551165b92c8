//! The door task as the paper sets it: the nominal skills open the door when the handle position
//! is known, and fail in all the physical ways when it is off by a few centimetres.

use reskill::config::SceneConfig;
use reskill::rollout::{self, Summary};
use reskill::skills::SkillSet;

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
