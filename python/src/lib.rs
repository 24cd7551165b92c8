//! `reskill._native`: the learning stack as a Python module. Rollouts of the nominal skills and
//! of a recovery, training, evaluation and the model file, for notebooks; and both sides of a
//! Ray run: the driver's farm, which hands each batch of jobs to a Python object that sends them
//! out as Ray tasks, and the worker's prepared stage that runs them. The Python package
//! (reskill/) wraps these with docstrings and type hints.

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use reskill::farm::{Batches, Context, Farm, FarmError, Job, Local, Outcome, Stage, TaskFiles};
use reskill::method::model::Model;
use reskill::method::train::{self, AllocatorName, Overrides, TrainConfig};
use reskill::ray::{Line, Request, Work};
use reskill::results::policy::Strategy;
use reskill::robot::episode;
use reskill::robot::skills::RECOVERY_DIM;
use std::borrow::Cow;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

create_exception!(
    reskill,
    ReskillError,
    PyException,
    "An error of reskill, with the message its command line prints for it."
);

/// The message the command line prints for `e` (the error and its causes, each once).
fn message<E>(e: E) -> String
where
    E: std::error::Error + Send + Sync + 'static,
{
    reskill::cli::error_message(&anyhow::Error::from(e))
}

fn error<E>(e: E) -> PyErr
where
    E: std::error::Error + Send + Sync + 'static,
{
    ReskillError::new_err(message(e))
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("reskill's results serialise")
}

/// The task's files, the shipped ones where not given.
fn task_files(
    scene: Option<PathBuf>,
    skills: Option<PathBuf>,
    handle: Option<&str>,
) -> PyResult<TaskFiles> {
    let scene = scene.unwrap_or_else(reskill::config::SceneConfig::default_file);
    let skills = skills.unwrap_or_else(reskill::robot::skills::SkillSet::default_file);
    let handle = match handle {
        Some(h) => h.to_string(),
        None => {
            reskill::config::SceneConfig::load(&scene)
                .map_err(error)?
                .default_handle
        }
    };
    TaskFiles::read(&scene, &skills, &handle).map_err(error)
}

/// A farm whose batches a Python object runs: `slots()` is the cluster's cores, `bind(bytes)`
/// puts a stage where the workers find it, `run(handle, [bytes])` runs chunks of jobs as tasks
/// and returns their answers in order.
struct PyFarm {
    farm: Py<PyAny>,
    files: TaskFiles,
    slots: usize,
}

impl PyFarm {
    fn new(py: Python<'_>, farm: Py<PyAny>, files: TaskFiles) -> PyResult<Self> {
        let slots: usize = farm.call_method0(py, "slots")?.extract(py)?;
        Ok(PyFarm {
            farm,
            files,
            slots: slots.max(1),
        })
    }
}

impl Farm for PyFarm {
    fn bind<'a>(
        &'a self,
        _task: &'a reskill::robot::task::Task,
        stage: Stage<'a>,
    ) -> Result<Box<dyn Batches + 'a>, FarmError> {
        let context = Context {
            task: Cow::Borrowed(&self.files),
            stage,
        };
        let bytes = serde_json::to_vec(&context).map_err(|e| FarmError::Cluster(e.to_string()))?;
        let handle = Python::attach(|py| {
            self.farm
                .call_method1(py, "bind", (PyBytes::new(py, &bytes),))
        })
        .map_err(|e| FarmError::Cluster(e.to_string()))?;
        Ok(Box::new(PyBatches { farm: self, handle }))
    }
}

struct PyBatches<'a> {
    farm: &'a PyFarm,
    handle: Py<PyAny>,
}

impl Batches for PyBatches<'_> {
    fn run(&self, jobs: &[Job]) -> Result<Vec<Outcome>, FarmError> {
        if jobs.is_empty() {
            return Ok(vec![]);
        }
        // Two chunks per core: small enough to even out the cores' finishing times, large
        // enough that a task's overhead is small against its episodes.
        let size = jobs.len().div_ceil(2 * self.farm.slots);
        let chunks: Vec<Vec<u8>> = jobs
            .chunks(size)
            .map(|c| serde_json::to_vec(c).expect("jobs serialise"))
            .collect();
        let answers: Vec<Vec<u8>> = Python::attach(|py| -> PyResult<Vec<Vec<u8>>> {
            let bodies: Vec<Bound<'_, PyBytes>> =
                chunks.iter().map(|c| PyBytes::new(py, c)).collect();
            let out =
                self.farm
                    .farm
                    .call_method1(py, "run", (self.handle.clone_ref(py), bodies))?;
            let out: Vec<Bound<'_, PyBytes>> = out.bind(py).extract()?;
            Ok(out.iter().map(|b| b.as_bytes().to_vec()).collect())
        })
        .map_err(|e| FarmError::Cluster(e.to_string()))?;
        let mut outcomes = Vec::with_capacity(jobs.len());
        for a in answers {
            let answer: Result<Vec<Outcome>, String> = serde_json::from_slice(&a).map_err(|e| {
                FarmError::Cluster(format!("a worker's answer does not parse: {e}"))
            })?;
            outcomes.extend(answer.map_err(FarmError::Remote)?);
        }
        if outcomes.len() != jobs.len() {
            return Err(FarmError::Cluster(format!(
                "{} jobs were sent out and {} outcomes came back",
                jobs.len(),
                outcomes.len()
            )));
        }
        Ok(outcomes)
    }
}

/// A worker's side of a stage: read once, then chunks of jobs run in it.
#[pyclass(frozen, module = "reskill._native")]
struct Prepared(reskill::farm::Prepared<'static>);

#[pymethods]
impl Prepared {
    #[new]
    fn new(py: Python<'_>, context: &[u8]) -> PyResult<Self> {
        let context = context.to_vec();
        py.detach(move || Context::prepare(&context))
            .map(Prepared)
            .map_err(error)
    }

    /// Runs a chunk of jobs one after another; the answer (the outcomes, or the first job's
    /// error with its message) as bytes for the driver.
    fn run<'py>(&self, py: Python<'py>, chunk: &[u8]) -> Bound<'py, PyBytes> {
        let chunk = chunk.to_vec();
        let answer: Result<Vec<Outcome>, String> = py.detach(|| {
            let jobs: Vec<Job> = serde_json::from_slice(&chunk)
                .map_err(|e| format!("a chunk of jobs that does not parse: {e}"))?;
            self.0.run_serial(&jobs).map_err(message)
        });
        PyBytes::new(py, json(&answer).as_bytes())
    }
}

/// The Ray driver's work: a request from `reskill train --ray` or `reskill evaluate --ray` (or
/// the trainer node), run on `farm`, each line of the answer handed to `emit`.
#[pyfunction]
fn serve(py: Python<'_>, request: &str, farm: Py<PyAny>, emit: Py<PyAny>) -> PyResult<()> {
    let request: Request = serde_json::from_str(request)
        .map_err(|e| ReskillError::new_err(format!("a request that does not parse: {e}")))?;
    let farm = PyFarm::new(py, farm, request.task.clone())?;
    let line =
        |l: &Line| -> PyResult<()> { Python::attach(|py| emit.call1(py, (json(l),)).map(|_| ())) };
    py.detach(|| -> PyResult<()> {
        let task = match request.task.task() {
            Ok(t) => t,
            Err(e) => return line(&Line::Error(message(e))),
        };
        match request.work {
            Work::Train {
                config,
                out,
                resume,
            } => {
                let mut failed = None;
                let result = train::train(&farm, &task, &config, &out, resume, &mut |log, wall| {
                    let round = Line::Round {
                        log: log.clone(),
                        wall_s: wall,
                    };
                    match line(&round) {
                        Ok(()) => ControlFlow::Continue(()),
                        Err(e) => {
                            failed = Some(e);
                            ControlFlow::Break(())
                        }
                    }
                });
                if let Some(e) = failed {
                    return Err(e);
                }
                match result {
                    Ok(_) => line(&Line::Trained),
                    Err(e) => line(&Line::Error(message(e))),
                }
            }
            Work::Evaluate {
                model,
                strategies,
                seeds,
                episodes,
            } => {
                let evaluated = Model::load_complete(&model).map_err(message).and_then(|m| {
                    reskill::farm::evaluate_on(&farm, &task, &m.state, &strategies, seeds, episodes)
                        .map_err(message)
                });
                match evaluated {
                    Ok(e) => line(&Line::Evaluated(Box::new(e))),
                    Err(m) => line(&Line::Error(m)),
                }
            }
        }
    })
}

/// Trains as `reskill train` does; the summary as JSON. With `farm`, on it (a Ray farm).
#[pyfunction]
#[pyo3(signature = (config, out, *, seed=None, budget=None, allocator=None, heuristic_edges=false, resume=false, scene=None, skills=None, farm=None, on_round=None))]
#[allow(clippy::too_many_arguments)]
fn train_model(
    py: Python<'_>,
    config: PathBuf,
    out: PathBuf,
    seed: Option<u64>,
    budget: Option<usize>,
    allocator: Option<&str>,
    heuristic_edges: bool,
    resume: bool,
    scene: Option<PathBuf>,
    skills: Option<PathBuf>,
    farm: Option<Py<PyAny>>,
    on_round: Option<Py<PyAny>>,
) -> PyResult<String> {
    let allocator = allocator
        .map(|a| a.parse::<AllocatorName>())
        .transpose()
        .map_err(ReskillError::new_err)?;
    let overrides = Overrides {
        allocator,
        budget,
        seed,
        heuristic_edges,
    };
    let cfg = TrainConfig::load_with(&config, &overrides).map_err(error)?;
    let files = task_files(scene, skills, Some(&cfg.handle))?;
    let task = files.task().map_err(error)?;
    let farm: Box<dyn Farm> = match farm {
        Some(f) => Box::new(PyFarm::new(py, f, files)?),
        None => Box::new(Local),
    };
    let mut failed = None;
    let state = py.detach(|| {
        train::train(
            farm.as_ref(),
            &task,
            &cfg,
            &out,
            resume,
            &mut |log, wall| {
                let Some(cb) = &on_round else {
                    return ControlFlow::Continue(());
                };
                match Python::attach(|py| cb.call1(py, (json(log), wall))) {
                    Ok(_) => ControlFlow::Continue(()),
                    Err(e) => {
                        failed = Some(e);
                        ControlFlow::Break(())
                    }
                }
            },
        )
    });
    if let Some(e) = failed {
        return Err(e);
    }
    let state = state.map_err(error)?;
    Ok(json(&state.summary()))
}

/// Evaluates as `reskill evaluate --json` does; the same JSON. With `farm`, on it.
#[pyfunction]
#[pyo3(signature = (model, *, seeds=None, episodes=None, handle=None, scene=None, skills=None, farm=None))]
#[allow(clippy::too_many_arguments)]
fn evaluate_model(
    py: Python<'_>,
    model: PathBuf,
    seeds: Option<usize>,
    episodes: Option<usize>,
    handle: Option<String>,
    scene: Option<PathBuf>,
    skills: Option<PathBuf>,
    farm: Option<Py<PyAny>>,
) -> PyResult<String> {
    let state = Model::load_complete(&model).map_err(error)?.state;
    let seeds = seeds.unwrap_or(state.config.evaluation.seeds);
    let episodes = episodes.unwrap_or(state.config.evaluation.episodes);
    if seeds == 0 || episodes == 0 {
        return Err(ReskillError::new_err(
            "--seeds and --episodes must be at least 1",
        ));
    }
    let handle = handle.unwrap_or_else(|| state.config.handle.clone());
    let files = task_files(scene, skills, Some(&handle))?;
    let task = files.task().map_err(error)?;
    let strategies = Strategy::runnable_on(&state);
    let farm: Box<dyn Farm> = match farm {
        Some(f) => Box::new(PyFarm::new(py, f, files)?),
        None => Box::new(Local),
    };
    let result = py.detach(|| {
        reskill::farm::evaluate_on(farm.as_ref(), &task, &state, &strategies, seeds, episodes)
    });
    Ok(json(&result.map_err(error)?))
}

/// The nominal skills open loop, one episode per row of `errors` (the handle estimate's error,
/// m, in the world frame), each at the door placement of episode `seed`, row; the episodes as a
/// JSON list.
#[pyfunction]
#[pyo3(signature = (errors, *, seed=0, handle=None, scene=None, skills=None))]
fn rollout_nominal(
    py: Python<'_>,
    errors: Vec<[f64; 3]>,
    seed: u64,
    handle: Option<String>,
    scene: Option<PathBuf>,
    skills: Option<PathBuf>,
) -> PyResult<String> {
    use rayon::prelude::*;
    let task = task_files(scene, skills, handle.as_deref())?
        .task()
        .map_err(error)?;
    let episodes = py.detach(|| {
        errors
            .par_iter()
            .enumerate()
            .map(|(i, e)| {
                episode::run_on_estimate_error(
                    &task.scene,
                    &task.skills,
                    &task.handle,
                    *e,
                    seed,
                    i as u64,
                )
            })
            .collect::<Result<Vec<_>, _>>()
    });
    Ok(json(&episodes.map_err(error)?))
}

/// Recovery rollouts from discovered failure `failure` of `model`, aimed at `target`, one per
/// row of `thetas` (the 21-D recovery form): (return, success) each, as training scores them.
#[pyfunction]
#[pyo3(signature = (model, failure, target, thetas, *, scene=None, skills=None))]
fn rollout_recovery(
    py: Python<'_>,
    model: PathBuf,
    failure: usize,
    target: usize,
    thetas: Vec<Vec<f64>>,
    scene: Option<PathBuf>,
    skills: Option<PathBuf>,
) -> PyResult<Vec<(f64, bool)>> {
    let state = Model::load(&model).map_err(error)?.state;
    let task = task_files(scene, skills, Some(&state.config.handle))?
        .task()
        .map_err(error)?;
    if target >= state.targets() {
        return Err(ReskillError::new_err(format!(
            "target {target}: the model has targets 0..{}",
            state.targets()
        )));
    }
    let mut jobs = Vec::with_capacity(thetas.len());
    for (i, t) in thetas.iter().enumerate() {
        let theta: [f64; RECOVERY_DIM] = t.as_slice().try_into().map_err(|_| {
            ReskillError::new_err(format!(
                "thetas[{i}] has {} values; a recovery has {RECOVERY_DIM}",
                t.len()
            ))
        })?;
        jobs.push(Job::Rollout { target, theta });
    }
    let rollouts = py.detach(|| {
        let stage = Stage::Query {
            state: Cow::Borrowed(&state),
            failure,
        };
        Local.bind(&task, stage)?.run(&jobs)
    });
    rollouts
        .map_err(error)?
        .into_iter()
        .map(|o| o.rollout().map(|r| (r.ret, r.success)).map_err(error))
        .collect()
}

/// A model or checkpoint file's summary as JSON: what `reskill train` prints of it, and each
/// failure mode's discovered failures (their indices, for `rollout_recovery`).
#[pyfunction]
fn model_summary(py: Python<'_>, path: PathBuf) -> PyResult<String> {
    let state = py
        .detach(|| Model::load(Path::new(&path)))
        .map_err(error)?
        .state;
    let mut summary = state.summary();
    let members: Vec<Vec<usize>> = (0..state.failure_modes.len())
        .map(|m| state.members(m))
        .collect();
    summary["failures_by_mode"] = serde_json::json!(members);
    summary["targets"] = serde_json::json!(state.targets());
    Ok(json(&summary))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ReskillError", m.py().get_type::<ReskillError>())?;
    m.add_class::<Prepared>()?;
    m.add_function(wrap_pyfunction!(serve, m)?)?;
    m.add_function(wrap_pyfunction!(train_model, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_model, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_nominal, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_recovery, m)?)?;
    m.add_function(wrap_pyfunction!(model_summary, m)?)?;
    Ok(())
}
