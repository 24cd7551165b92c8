//! The learning stack end to end on a tiny profile: training is deterministic and resumable, the
//! model file is checked on load and never left half-written, evaluation reports every strategy.

mod common;

use common::{assert_input_error, reskill};
use reskill::config::SceneConfig;
use reskill::farm::Local;
use reskill::method::model::{Model, ModelError};
use reskill::method::train::{self, TrainConfig};
use reskill::results::bench::on_threads;
use reskill::results::eval;
use reskill::results::policy::Strategy;
use reskill::robot::skills::SkillSet;
use reskill::robot::task::Task;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/train-tiny.yaml")
}

fn task(cfg: &TrainConfig) -> Task {
    let scene = SceneConfig::load(&SceneConfig::default_file()).unwrap();
    let skills = SkillSet::load(&SkillSet::default_file(), &scene).unwrap();
    let handle = scene.handle(&cfg.handle).unwrap().clone();
    Task {
        scene,
        skills,
        handle,
    }
}

fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("reskill-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn checkpointed_training_continues_exactly() {
    let cfg = TrainConfig::load(&tiny()).unwrap();
    let task = task(&cfg);
    let prepared = train::prepare(&Local, &task, &cfg).unwrap();
    let mut straight = prepared.clone();
    assert_eq!(
        straight.chain.preconditions.len(),
        4,
        "three skills and the goal"
    );
    // Clustering keeps only failure modes that some discovered failure belongs to.
    for m in 0..straight.failure_modes.len() {
        assert!(!straight.members(m).is_empty(), "failure mode {m} is empty");
    }
    for _ in 0..cfg.allocation.budget {
        train::run_query(&Local, &task, &mut straight).unwrap();
    }
    assert_eq!(straight.log.len(), cfg.allocation.budget);

    // The same run, saved to a checkpoint and read back after the first query.
    let dir = temp_dir("resume-lib");
    let ckpt = dir.join("m.json.ckpt");
    let mut resumed = prepared;
    train::run_query(&Local, &task, &mut resumed).unwrap();
    Model::new(resumed, false).save(&ckpt).unwrap();
    let mut resumed = Model::load(&ckpt).unwrap().state;
    while resumed.log.len() < cfg.allocation.budget {
        train::run_query(&Local, &task, &mut resumed).unwrap();
    }
    assert_eq!(
        serde_json::to_string(&straight).unwrap(),
        serde_json::to_string(&resumed).unwrap()
    );
}

#[test]
fn a_killed_run_resumes_to_the_same_model_file() {
    let dir = temp_dir("resume-cli");
    let (a, b) = (dir.join("a.json"), dir.join("b.json"));
    let cfg = tiny();
    // The same four-query training run, into `out`, optionally resumed.
    let train_args = |out: &Path, resume: bool| -> Vec<String> {
        let mut args = [
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--budget",
            "4",
            "--json",
            "--out",
        ]
        .map(String::from)
        .to_vec();
        args.push(out.to_str().unwrap().to_string());
        if resume {
            args.push("--resume".into());
        }
        args
    };
    let o = reskill(&train_args(&a, false));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let mut child = Command::new(env!("CARGO_BIN_EXE_reskill"))
        .args(train_args(&b, false))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once a checkpoint holds at least one completed query.
    let ckpt = train::checkpoint_path(&b);
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        if let Ok(m) = Model::load(&ckpt)
            && !m.state.log.is_empty()
        {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no checkpoint with a query appeared"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "training ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!b.exists(), "no model before training completes");
    let kept = Model::load(&ckpt).unwrap().state.log.len();
    assert!((1..4).contains(&kept), "the checkpoint kept {kept} queries");

    let o = reskill(&train_args(&b, true));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "resumed model differs"
    );
    assert!(
        !ckpt.exists(),
        "the checkpoint is removed once the model is written"
    );
    // Resuming the finished run with another configuration is refused and keeps the model.
    let mut other = train_args(&b, true);
    other.extend(["--seed".to_string(), "9".to_string()]);
    let o = reskill(&other);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("different training configuration"),
        "{err}"
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

    // The model evaluates: one object with every strategy, its figures consistent with each
    // other.
    let o = reskill(&[
        "evaluate",
        "--model",
        a.to_str().unwrap(),
        "--seeds",
        "2",
        "--episodes",
        "3",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["seeds"].as_u64(), v["episodes"].as_u64()),
        (Some(2), Some(3))
    );
    let strategies = [
        "learned",
        "learned+heuristics",
        "retry",
        "recover-to-prev",
        "recover-to-start",
        "learned-to-prev",
        "learned-to-start",
        "no-recovery",
        "open-loop",
    ];
    for s in strategies {
        let r = &v["strategies"][s];
        for k in ["success_rate", "success_sd", "cost_m", "cost_sd"] {
            let x = r[k].as_f64().unwrap_or(f64::NAN);
            assert!(x.is_finite() && x >= 0.0, "{s}.{k} = {x}");
        }
        assert!(r["success_rate"].as_f64().unwrap() <= 1.0);
    }
    // Learned against every other strategy over all six episodes; where each recovers, with
    // every episode whose first failure was seen counted once per mode and once per kind.
    assert_eq!(v["paired"].as_object().unwrap().len(), strategies.len() - 1);
    assert_eq!(
        v["paired_with_heuristics"].as_object().unwrap().len(),
        strategies.len() - 1
    );
    for s in &strategies[1..] {
        let p = &v["paired"][s];
        assert_eq!(p["success"]["n"].as_u64(), Some(6), "{p}");
        let [lo, hi] = [0, 1].map(|k| p["success"]["ci95"][k].as_f64().unwrap());
        let mean = p["success"]["mean"].as_f64().unwrap();
        assert!(lo <= mean && mean <= hi, "{s}: {p}");
        assert_eq!(p["beats"].as_bool(), Some(lo > 0.0), "{s}: {p}");
    }
    assert!(v["by_failure_mode"].get("open-loop").is_none());
    for s in &strategies[..8] {
        let total = |by: &str| -> (u64, u64) {
            v[by][s]
                .as_object()
                .unwrap()
                .values()
                .fold((0, 0), |(n, k), c| {
                    let (e, o) = (
                        c["episodes"].as_u64().unwrap(),
                        c["door_open"].as_u64().unwrap(),
                    );
                    assert!(o <= e, "{s}: {c}");
                    (n + e, k + o)
                })
        };
        assert_eq!(total("by_failure_mode"), total("by_failure_kind"), "{s}");
        assert!(total("by_failure_mode").0 <= 6);
    }
    // Every strategy but open-loop runs the nominal skills alike up to an episode's first
    // failure: the same episodes fail first, in the same modes, and no-recovery opens none of
    // them; what a strategy opens is what no-recovery opens plus what it recovered.
    let rate = |s: &str| v["strategies"][s]["success_rate"].as_f64().unwrap();
    let first_failures = |s: &str| -> Vec<(String, u64)> {
        let by = v["by_failure_mode"][s].as_object().unwrap();
        by.iter()
            .map(|(m, c)| (m.clone(), c["episodes"].as_u64().unwrap()))
            .collect()
    };
    let recovered = |s: &str| -> u64 {
        let by = v["by_failure_mode"][s].as_object().unwrap();
        by.values().map(|c| c["door_open"].as_u64().unwrap()).sum()
    };
    assert_eq!(recovered("no-recovery"), 0);
    for s in &strategies[..8] {
        assert_eq!(first_failures(s), first_failures("no-recovery"), "{s}");
        let opened = 6.0 * rate(s);
        assert!(
            (opened - (6.0 * rate("no-recovery") + recovered(s) as f64)).abs() < 1e-9,
            "{s}: {opened} doors opened"
        );
    }
    // The paired differences are the differences of the rates and mean costs (every seed has
    // as many episodes).
    for (by, against) in [
        ("learned", "paired"),
        ("learned+heuristics", "paired_with_heuristics"),
    ] {
        for (s, p) in v[against].as_object().unwrap() {
            for (key, paired) in [("success_rate", "success"), ("cost_m", "cost_m")] {
                let d = v["strategies"][by][key].as_f64().unwrap()
                    - v["strategies"][s.as_str()][key].as_f64().unwrap();
                let mean = p[paired]["mean"].as_f64().unwrap();
                assert!(
                    (mean - d).abs() < 1e-9,
                    "{by} - {s} {key}: {mean} against {d}"
                );
            }
        }
    }

    // The report writes the table, both plots and the model's skill graph.
    let eval = dir.join("eval.json");
    std::fs::write(&eval, &o.stdout).unwrap();
    let out = dir.join("report");
    let report = |evaluation: &std::path::Path| {
        reskill(&[
            "report",
            "--models",
            a.to_str().unwrap(),
            "--evaluation",
            evaluation.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--graph",
        ])
    };
    let o = report(&eval);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains("| learned |") && md.contains("| open-loop |"),
        "{md}"
    );
    assert!(
        md.contains("| learned-to-start |") && md.contains("learned beats it"),
        "{md}"
    );
    assert!(
        md.contains("| failure mode |") && md.contains("| failure kind |"),
        "{md}"
    );
    // The VoF plot draws a line per allocator, the allocation plot a bar per recovery trained
    // (beyond the frame's own rectangle).
    let vof = std::fs::read_to_string(out.join("vof.svg")).unwrap();
    assert!(
        vof.starts_with("<svg") && vof.contains("<polyline"),
        "{vof}"
    );
    let bars = std::fs::read_to_string(out.join("allocation.svg")).unwrap();
    assert!(
        bars.starts_with("<svg") && bars.matches("<rect x=").count() > 1,
        "{bars}"
    );

    let graph = std::fs::read_to_string(out.join("a-graph.svg")).unwrap();
    assert!(
        graph.starts_with("<svg") && graph.contains("class=\"recovery\""),
        "{graph}"
    );
    let dot = std::fs::read_to_string(out.join("a-graph.dot")).unwrap();
    assert!(dot.starts_with("digraph skill_graph {"), "{dot}");

    // An evaluation file that lacks a figure is refused, naming the file and the field.
    let bad = dir.join("bad-eval.json");
    std::fs::write(
        &bad,
        r#"{"strategies": {"learned": {"success_rate": 0.5}}}"#,
    )
    .unwrap();
    assert_input_error(&report(&bad), &["bad-eval.json", "success_sd"]);
}

#[test]
fn bad_model_files_are_rejected_with_the_reason() {
    let dir = temp_dir("bad-model");
    let cfg = TrainConfig::load(&tiny()).unwrap();
    let task = task(&cfg);
    let state = train::prepare(&Local, &task, &cfg).unwrap();
    let good = dir.join("good.json");
    Model::new(state, true).save(&good).unwrap();
    let text = std::fs::read_to_string(&good).unwrap();
    let model = Model::load(&good).unwrap();
    // Every discovered failure is rebuilt exactly by replaying its episode; a replay that does
    // not reach the recorded state (here: another seed's episode) is refused.
    let s = &model.state;
    let replay = |f, seed| {
        reskill::method::discovery::replay(
            &task,
            &s.chain,
            &s.config.discovery,
            s.config.sigma,
            seed,
            f,
        )
    };
    for f in s.discovery.failures.iter().take(3) {
        replay(f, s.config.seed).unwrap();
        assert!(matches!(
            replay(f, s.config.seed + 1),
            Err(reskill::method::discovery::ReplayError::Diverged { .. })
        ));
    }

    // Parts that parse but do not fit together.
    let edit = |name: &str, change: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        change(&mut v);
        let p = dir.join(name);
        std::fs::write(&p, v.to_string()).unwrap();
        p
    };
    let label = edit("label.json", &|v| v["state"]["labels"][0] = 99.into());
    assert!(matches!(
        Model::load(&label),
        Err(ModelError::Inconsistent { .. })
    ));
    let dims = edit("dims.json", &|v| {
        v["state"]["failure_modes"]["standardizer"]["mean"]
            .as_array_mut()
            .unwrap()
            .pop();
    });
    assert_input_error(
        &reskill(&["evaluate", "--model", dims.to_str().unwrap()]),
        &["dims.json", "features"],
    );
    let unfinished = edit("unfinished.json", &|v| v["complete"] = false.into());
    assert_input_error(
        &reskill(&["evaluate", "--model", unfinished.to_str().unwrap()]),
        &["unfinished training run"],
    );

    let truncated = dir.join("truncated.json");
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    assert!(matches!(
        Model::load(&truncated),
        Err(ModelError::Corrupt { .. })
    ));
    assert_input_error(
        &reskill(&["evaluate", "--model", truncated.to_str().unwrap()]),
        &["truncated.json", "not a reskill model"],
    );

    let version = dir.join("version.json");
    std::fs::write(&version, text.replacen("\"version\":2", "\"version\":7", 1)).unwrap();
    assert!(matches!(
        Model::load(&version),
        Err(ModelError::Version { found: 7, .. })
    ));
    assert_input_error(
        &reskill(&["evaluate", "--model", version.to_str().unwrap()]),
        &["version 7", "reads version 2"],
    );

    let other = dir.join("other.json");
    std::fs::write(&other, "{\"hello\": 1}").unwrap();
    assert_input_error(
        &reskill(&["evaluate", "--model", other.to_str().unwrap()]),
        &["other.json", "format"],
    );

    // A NaN where a probability belongs (JSON has no NaN: it reads as null).
    let nan = dir.join("nan.json");
    std::fs::write(
        &nan,
        text.replacen("\"nominal_success\":[", "\"nominal_success\":[null,", 1),
    )
    .unwrap();
    assert!(Model::load(&nan).is_err());
    assert_input_error(
        &reskill(&["evaluate", "--model", nan.to_str().unwrap()]),
        &["nan.json"],
    );
}

#[test]
fn bad_training_configs_name_the_field_and_leave_the_model_alone() {
    let dir = temp_dir("bad-train");
    let text = std::fs::read_to_string(tiny()).unwrap();
    let variant = |name: &str, from: &str, to: &str| {
        assert!(text.contains(from), "`{from}`");
        let p = dir.join(name);
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
        p
    };
    let out = dir.join("model.json");
    std::fs::write(&out, "previous model").unwrap();
    let o = out.to_str().unwrap();
    // `reskill train --config CONFIG --out model.json EXTRA...`
    let train = |config: &std::path::Path, extra: &[&str]| {
        let mut args = vec!["train", "--config", config.to_str().unwrap(), "--out", o];
        args.extend_from_slice(extra);
        reskill(&args)
    };
    let zero = variant("zero.yaml", "  rollouts: 6", "  rollouts: 0");
    assert_input_error(&train(&zero, &[]), &["zero.yaml", "reps.rollouts", "0"]);
    let nan = variant("nan.yaml", "  epsilon: 0.5", "  epsilon: .nan");
    assert_input_error(&train(&nan, &[]), &["reps.epsilon", "NaN"]);
    assert_input_error(
        &train(&tiny(), &["--budget", "0"]),
        &["allocation.budget", "0"],
    );
    assert_input_error(&train(&tiny(), &["--allocator", "greedy"]), &["greedy"]);
    // A run that fails after starting (too few episodes to find failures) leaves the old file.
    let few = variant("few.yaml", "  episodes: 80", "  episodes: 1");
    let r = train(&few, &[]);
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("failures"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "previous model");
}

#[test]
fn training_is_the_same_whatever_the_thread_count() {
    let cfg = TrainConfig::load(&tiny()).unwrap();
    let task = task(&cfg);
    let run = |threads: usize| {
        on_threads(threads, || {
            let mut state = train::prepare(&Local, &task, &cfg).unwrap();
            train::run_query(&Local, &task, &mut state).unwrap();
            serde_json::to_string(&state).unwrap()
        })
    };
    assert_eq!(run(1), run(2));
}

/// The method's main result, on a small model: trained on the tiny profile (3 REPS queries),
/// learned recovery opens more doors than stopping at the first failure and than the open-loop
/// skills, paired by episode over 2 x 100 episodes with the 95 % interval above zero; with the
/// hand-engineered recoveries as edges of its graph too, so does it, and recover-to-start does
/// not beat it.
#[test]
fn learned_recovery_beats_no_recovery_and_open_loop() {
    let mut cfg = TrainConfig::load(&tiny()).unwrap();
    // The shipped profiles' kNN, over each REPS solution's residual from its template.
    cfg.recovery.residuals = true;
    let task = task(&cfg);
    let mut state = train::prepare(&Local, &task, &cfg).unwrap();
    // Every failure mode has the three hand-engineered edges, each aimed where most of the
    // mode's failures say; recover-to-start, which needs nothing of the state, recovers from
    // most of them.
    let g = &state.graph;
    assert_eq!(g.heuristics.len(), g.failure_modes());
    for (m, edges) in g.heuristics.iter().enumerate() {
        let names: Vec<_> = edges.iter().map(|e| e.heuristic.name()).collect();
        assert_eq!(
            names,
            ["recover-to-start", "recover-to-prev", "retry"],
            "f{m}"
        );
        let failed: Vec<usize> = state
            .members(m)
            .iter()
            .map(|&i| state.discovery.failures[i].after_skill)
            .collect();
        let most = (0..3).max_by_key(|&i| (failed.iter().filter(|&&f| f == i).count(), 3 - i));
        assert_eq!(
            edges[2].target,
            most.unwrap() + 1,
            "f{m}: retry aims after the failed skill"
        );
        assert_eq!(
            edges[1].target,
            most.unwrap(),
            "f{m}: recover-to-prev aims at it"
        );
        assert_eq!(edges[0].target, 0);
        assert!(edges[0].q >= 0.8, "f{m}: {edges:?}");
    }
    for _ in 0..cfg.allocation.budget {
        train::run_query(&Local, &task, &mut state).unwrap();
    }
    let run = |s: Strategy| eval::run_strategy(&task, &state, s, 2, 100, &|| {}).unwrap();
    let learned = run(Strategy::Learned);
    let with_heuristics = run(Strategy::LearnedWithHeuristics);
    for other in [Strategy::NoRecovery, Strategy::OpenLoop] {
        let o = run(other);
        for (base, outcomes) in [
            (Strategy::Learned, &learned),
            (Strategy::LearnedWithHeuristics, &with_heuristics),
        ] {
            let p = eval::paired(outcomes, &o);
            assert!(
                p.beats && p.success.n == 200,
                "{} minus {}: {:?}",
                base.name(),
                other.name(),
                p.success
            );
        }
    }
    // With the hand-engineered recoveries as edges of the graph, the strongest heuristic
    // (recover-to-start, which opens nearly every door here) does not beat it.
    let p = eval::paired(&with_heuristics, &run(Strategy::RecoverToStart));
    let [_, hi] = p.success.ci95.unwrap();
    assert!(
        hi >= 0.0,
        "learned+heuristics minus recover-to-start: {:?}",
        p.success
    );
}

#[test]
fn strategies_are_paired_by_episode() {
    let cfg = TrainConfig::load(&tiny()).unwrap();
    let task = task(&cfg);
    let state = train::prepare(&Local, &task, &cfg).unwrap();
    let run = |s: Strategy| eval::run_strategy(&task, &state, s, 2, 4, &|| {}).unwrap();
    // Run twice, a strategy meets the same episodes: its paired difference is exactly zero.
    let learned = run(Strategy::Learned);
    let p = eval::paired(&learned, &run(Strategy::Learned));
    for d in [&p.success, &p.cost_m] {
        assert_eq!((d.n, d.mean, d.ci95), (8, 0.0, Some([0.0, 0.0])));
    }
    assert!(!p.beats);
    // Every strategy that checks preconditions acts alike up to the first failure.
    let failures = |o: &[eval::Outcome]| -> Vec<_> { o.iter().map(|x| x.first_failure).collect() };
    assert!(
        failures(&learned).iter().any(Option::is_some),
        "no failure seen"
    );
    for s in Strategy::ALL {
        if s != Strategy::OpenLoop {
            assert_eq!(failures(&run(s)), failures(&learned), "{}", s.name());
        }
    }
}

/// An untrained recovery is no choice: the learned policy takes the next best, and stops naming
/// the failure mode and the untrained recoveries when none is left, never a dead end.
#[test]
fn an_untrained_recovery_is_never_chosen() {
    use reskill::method::graph::Edge;
    use reskill::results::policy::{Choice, Policy, Strategy};
    use reskill::robot::world::{self, WorldState};
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bags/model.json");
    let mut state = Model::load(&file).unwrap().state;
    let values = Strategy::Learned
        .graph(&state.graph)
        .value_iteration()
        .unwrap();
    let (m, best) = values
        .best_recovery
        .iter()
        .enumerate()
        .find_map(|(m, e)| match e {
            Some(Edge::Learned(j)) => Some((m, *j)),
            _ => None,
        })
        .expect("the sample model recovers from some failure mode");
    let mut failure = WorldState([0.0; world::DIM]);
    failure.0[world::TCP..world::TCP + 3].copy_from_slice(&[0.5, 0.0, 0.8]);
    failure.0[world::HANDLE..world::HANDLE + 3].copy_from_slice(&[0.6, 0.0, 0.8]);
    let choose = |state: &reskill::method::train::TrainingState| {
        let mut policy = Policy::new(Strategy::Learned, Some(state), 3).unwrap();
        assert!(matches!(
            policy.next(&failure, Some(0), || m).unwrap(),
            Choice::Nominal(0)
        ));
        policy.next(&failure, None, || m).unwrap()
    };
    assert!(
        matches!(choose(&state), Choice::Recovery { target, .. } if target == best),
        "trained, the best recovery is chosen"
    );
    let untrain = |state: &mut reskill::method::train::TrainingState, j: usize| {
        for r in &mut state.recoveries {
            if (r.failure_mode, r.target) == (m, j) {
                r.data.clear();
            }
        }
    };
    untrain(&mut state, best);
    // The sample model has other recoveries from the mode: the next best is taken.
    match choose(&state) {
        Choice::Recovery { target, .. } => assert_ne!(target, best),
        c => panic!("{c:?}"),
    }
    for j in 0..=state.chain.preconditions.len() {
        untrain(&mut state, j);
    }
    match choose(&state) {
        Choice::Stop(why) => assert!(
            why.contains(&format!("failure mode {m} ")) && why.contains("untrained"),
            "{why}"
        ),
        c => panic!("{c:?}"),
    }
}

/// A worker of a cluster gets a stage as bytes and runs its jobs one by one; its outcomes are
/// those of this machine's threads, exactly, and a job outside its stage is refused.
#[test]
fn a_stage_sent_as_bytes_runs_its_jobs_as_this_machine_does() {
    use reskill::farm::{Context, Farm, Job, Stage, TaskFiles};
    use reskill::method::heuristics::Heuristic;
    use std::borrow::Cow;
    let cfg = TrainConfig::load(&tiny()).unwrap();
    let files = TaskFiles::read(
        &SceneConfig::default_file(),
        &SkillSet::default_file(),
        &cfg.handle,
    )
    .unwrap();
    let task = files.task().unwrap();
    let mut state = train::prepare(&Local, &task, &cfg).unwrap();
    train::run_query(&Local, &task, &mut state).unwrap();
    let failures = state.discovery.failures.len();
    let theta = |k: f64| std::array::from_fn(|i| 0.01 * k * (i as f64 - 10.0));
    let cases = [
        (
            Stage::Model(Cow::Borrowed(&state)),
            (0..failures.min(4))
                .flat_map(|f| {
                    [
                        Job::Validate {
                            recovery: (state.labels[f], 1),
                            failure: f,
                        },
                        Job::Heuristic {
                            heuristic: Heuristic::ALL[f % 3],
                            failure: f,
                            seed: f as u64,
                        },
                        Job::Episode {
                            strategy: Strategy::Learned,
                            seed: 0,
                            index: f as u64,
                        },
                    ]
                })
                .collect::<Vec<_>>(),
        ),
        (
            Stage::Query {
                state: Cow::Borrowed(&state),
                failure: failures - 1,
            },
            (0..4)
                .map(|k| Job::Rollout {
                    target: k % state.targets(),
                    theta: theta(k as f64),
                })
                .collect(),
        ),
    ];
    for (stage, jobs) in cases {
        let here = Local
            .bind(&task, stage.clone())
            .unwrap()
            .run(&jobs)
            .unwrap();
        let bytes = serde_json::to_vec(&Context {
            task: Cow::Borrowed(&files),
            stage,
        })
        .unwrap();
        let there = Context::prepare(&bytes).unwrap().run_serial(&jobs).unwrap();
        assert_eq!(there, here);
        let misplaced = Job::Discover { episode: 0 };
        let err = Context::prepare(&bytes)
            .unwrap()
            .run_serial(&[misplaced])
            .unwrap_err();
        assert!(
            err.to_string().contains("does not belong in this stage"),
            "{err}"
        );
    }
    assert!(Context::prepare(b"{").is_err());
}

/// Training keeps each discovered failure's replay for its later queries: a copy of a kept
/// replay runs a recovery and the nominal skill after it to the state a fresh replay runs them
/// to, bit for bit, and a record that no longer matches its replay is refused, kept or not.
#[test]
fn a_kept_replay_runs_as_a_fresh_one() {
    use reskill::farm::{Origin, Replays};
    use reskill::method::discovery::{self, ReplayError};
    use reskill::method::recovery;
    let cfg = TrainConfig::load(&tiny()).unwrap();
    let task = task(&cfg);
    let state = train::prepare(&Local, &task, &cfg).unwrap();
    let replays = Replays::default();
    let origin = Origin::of(&task, &state);
    let c = &state.config;
    let failures = state.discovery.failures.len().min(4);
    assert!(failures > 0);
    for failure in 0..failures {
        let f = &state.discovery.failures[failure];
        let fresh =
            discovery::replay(&task, &state.chain, &c.discovery, c.sigma, c.seed, f).unwrap();
        let first = replays.replay(&origin, &task, &state, failure).unwrap();
        let kept = replays.replay(&origin, &task, &state, failure).unwrap();
        let theta = recovery::initial_theta(&f.state, f.after_skill);
        let ends = [fresh, first, kept].map(|mut sim| {
            task.run_recovery(&mut sim, &theta).unwrap();
            let belief = task.exact(&sim);
            task.run_nominal(&mut sim, f.after_skill, &belief).unwrap();
            sim.world_state()
        });
        assert_eq!(ends[0], ends[1], "failure {failure}: the first replay");
        assert_eq!(ends[0], ends[2], "failure {failure}: the kept replay");
        assert_ne!(
            ends[0], f.state,
            "failure {failure}: the recovery moved nothing"
        );
    }
    assert_eq!(replays.kept(), failures);
    let mut altered = state.clone();
    altered.discovery.failures[0].state.0[0] += 1e-6;
    for replays in [&replays, &Replays::default()] {
        assert!(matches!(
            replays.replay(&origin, &task, &altered, 0),
            Err(ReplayError::Diverged { .. })
        ));
    }
    assert!(matches!(
        replays.replay(&origin, &task, &state, state.discovery.failures.len()),
        Err(ReplayError::Unknown { .. })
    ));
}
