//! A training run stopped between queries (what a cancelled training goal does) keeps every
//! completed query in its checkpoint, and resuming it ends with the model of a run never stopped.

use reskill::config::SceneConfig;
use reskill::farm::Local;
use reskill::method::model::Model;
use reskill::method::train::{self, TrainConfig, TrainError};
use reskill::robot::skills::SkillSet;
use reskill::robot::task::Task;
use std::ops::ControlFlow;
use std::path::Path;

#[test]
fn a_stopped_run_resumes_to_the_model_of_an_unstopped_one() {
    let cfg = TrainConfig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/train-tiny.yaml"),
    )
    .unwrap();
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&cfg.handle).unwrap().clone();
    let task = Task {
        scene,
        skills,
        handle,
    };
    let dir = std::env::temp_dir().join(format!("reskill-stop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (straight, stopped) = (dir.join("straight.json"), dir.join("stopped.json"));
    train::train(&Local, &task, &cfg, &straight, false, &mut |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();

    let mut seen = 0;
    let err = train::train(&Local, &task, &cfg, &stopped, false, &mut |_, _| {
        seen += 1;
        if seen == 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap_err();
    assert!(
        matches!(err, TrainError::Stopped { queries: 2, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("resume"), "{err}");
    assert!(!stopped.exists(), "no model before the budget is spent");
    let ckpt = train::checkpoint_path(&stopped);
    assert_eq!(Model::load(&ckpt).unwrap().state.log.len(), 2);

    train::train(&Local, &task, &cfg, &stopped, true, &mut |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(
        std::fs::read(&straight).unwrap(),
        std::fs::read(&stopped).unwrap(),
        "the resumed model differs from the unstopped one"
    );
    assert!(!ckpt.exists());
}
