//! The `reskill` command line: machine-readable output, and bad input rejected with exit status 2
//! and a message naming what was wrong.

mod common;

use common::{assert_input_error, reskill};
use std::path::{Path, PathBuf};
use std::process::Output;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config")
}

/// Writes `text` to a fresh file in the test's own temporary directory.
fn write_temp(test: &str, name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("reskill-cli-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A copy of `config/FILE` with the first `from` replaced by `to`.
fn config_with(test: &str, file: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(config_dir().join(file)).unwrap();
    assert!(text.contains(from), "{file} has `{from}`");
    write_temp(test, file, &text.replacen(from, to, 1))
}

fn scene_with(test: &str, from: &str, to: &str) -> PathBuf {
    config_with(test, "scene.yaml", from, to)
}

fn skills_with(test: &str, from: &str, to: &str) -> PathBuf {
    config_with(test, "skills.yaml", from, to)
}

#[test]
fn rollout_json_has_the_documented_keys() {
    let o = reskill(&[
        "rollout",
        "--episodes",
        "4",
        "--sigma",
        "0.02",
        "--seed",
        "3",
        "--threads",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["episodes"], 4);
    let successes = v["successes"].as_u64().unwrap();
    assert!((v["success_rate"].as_f64().unwrap() - successes as f64 / 4.0).abs() < 1e-12);
    let failures = v["failures"].as_object().unwrap();
    let failed: u64 = failures.values().map(|n| n.as_u64().unwrap()).sum();
    assert_eq!(failed + successes, 4);
    assert!(v["mean_cost_m"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_flags_are_named() {
    assert_input_error(
        &reskill(&["rollout", "--sigma", "-0.01", "--episodes", "1"]),
        &["--sigma", "-0.01"],
    );
    assert_input_error(
        &reskill(&["rollout", "--sigma", "NaN", "--episodes", "1"]),
        &["--sigma", "NaN"],
    );
    assert_input_error(
        &reskill(&["rollout", "--handle", "door-knocker", "--episodes", "1"]),
        &["door-knocker", "lever1"],
    );
    assert_input_error(&reskill(&["rollout", "--episodes", "0"]), &["--episodes"]);
    assert_input_error(&reskill(&["rollout", "--threads", "0"]), &["--threads"]);
    assert_input_error(&reskill(&["rollout", "--frobnicate"]), &["--frobnicate"]);
}

#[test]
fn bad_scene_values_name_file_field_and_value() {
    let t = "scene";
    let nan = scene_with(t, "sigma: 0.02", "sigma: .nan");
    assert_input_error(
        &reskill(&["rollout", "--scene", nan.to_str().unwrap()]),
        &["scene.yaml", "perception.sigma", "NaN"],
    );
    let neg = scene_with(t, "sigma: 0.02", "sigma: -0.02");
    assert_input_error(
        &reskill(&["rollout", "--scene", neg.to_str().unwrap()]),
        &["perception.sigma", "-0.02"],
    );
    let unknown = scene_with(t, "default_handle: lever1", "default_handle: lever9");
    assert_input_error(
        &reskill(&["rollout", "--scene", unknown.to_str().unwrap()]),
        &["default_handle", "lever9"],
    );
    let limits = scene_with(
        t,
        "start_joints: [0.10, -1.02, -0.20, -2.41,",
        "start_joints: [0.10, -1.02, -0.20, 0.5,",
    );
    assert_input_error(
        &reskill(&["rollout", "--scene", limits.to_str().unwrap()]),
        &["start_joints[3]", "0.5"],
    );
    let typo = scene_with(t, "  mass: 4.0", "  mas: 4.0");
    assert_input_error(
        &reskill(&["rollout", "--scene", typo.to_str().unwrap()]),
        &["scene.yaml", "mas"],
    );
    let missing = config_dir().join("no-such-scene.yaml");
    assert_input_error(
        &reskill(&["rollout", "--scene", missing.to_str().unwrap()]),
        &["no-such-scene.yaml"],
    );
}

#[test]
fn bad_skills_name_file_field_and_value() {
    let t = "skills";
    let unknown = skills_with(t, "- name: RotateHandle", "- name: TwistHandle");
    assert_input_error(
        &reskill(&["rollout", "--skills", unknown.to_str().unwrap()]),
        &["skills.yaml", "TwistHandle"],
    );
    // A waypoint far behind the robot cannot be reached within the joint limits.
    let far = skills_with(t, "[0, 0, -0.1, 0, 0, 0, 0]", "[0, 0, -0.95, 0, 0, 0, 0]");
    assert_input_error(
        &reskill(&["rollout", "--skills", far.to_str().unwrap()]),
        &["ReachAndGraspHandle", "waypoints[0]", "joint limits"],
    );
    let gripper = skills_with(t, "[0, 0, -0.1, 0, 0, 0, 0]", "[0, 0, -0.1, 0, 0, 0, 0.5]");
    assert_input_error(
        &reskill(&["rollout", "--skills", gripper.to_str().unwrap()]),
        &["waypoints[0][6]", "0.5"],
    );
}
