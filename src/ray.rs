//! Training and evaluation on a Ray cluster: the command line and the trainer node hand the work
//! to the Ray driver of the Python package (`python -m reskill.driver`, python/), which runs this
//! library with its jobs farmed out as Ray tasks. The request goes in on the driver's stdin as
//! one JSON document; each query's round and the result come back as JSON lines on its stdout.

use crate::farm::TaskFiles;
use crate::method::model::Model;
use crate::method::train::{RoundLog, TrainConfig, TrainError, TrainingState, checkpoint_path};
use crate::results::eval::Evaluation;
use crate::results::policy::Strategy;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// What the driver is asked to do.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Request {
    /// The cluster's address (host:port of its head).
    pub ray: String,
    pub task: TaskFiles,
    pub work: Work,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Work {
    Train {
        config: Box<TrainConfig>,
        out: PathBuf,
        resume: bool,
    },
    Evaluate {
        model: PathBuf,
        strategies: Vec<Strategy>,
        seeds: usize,
        episodes: usize,
    },
}

/// One line of the driver's answer.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Line {
    /// A query done, with its wall time (s).
    Round {
        log: RoundLog,
        wall_s: f64,
    },
    /// Training finished: the model is at `out`.
    Trained,
    Evaluated(Box<Evaluation>),
    /// The work failed, with the message the command line prints for it.
    Error(String),
}

/// The interpreter that runs the driver: `RESKILL_PYTHON`, or `python3` on the PATH.
fn python() -> PathBuf {
    std::env::var_os("RESKILL_PYTHON").map_or_else(|| PathBuf::from("python3"), PathBuf::from)
}

/// A running driver.
struct Driver {
    child: Child,
    lines: std::io::Lines<BufReader<std::process::ChildStdout>>,
    /// The last lines the driver wrote to stderr (read as they come, so that it never blocks).
    stderr: std::thread::JoinHandle<Vec<String>>,
}

/// How many of the driver's last stderr lines an error quotes.
const STDERR_TAIL: usize = 12;

impl Driver {
    fn start(request: &Request) -> Result<Self, String> {
        use std::os::unix::process::CommandExt;
        let py = python();
        let mut cmd = Command::new(&py);
        cmd.args(["-m", "reskill.driver"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // SAFETY: prctl is async-signal-safe. The driver ends with whoever started it, so that
        // a killed run never leaves one writing its checkpoint behind a resumed run.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        let mut child = cmd.spawn().map_err(|e| {
            format!(
                "{}: {e} (training on Ray runs the reskill Python package's driver; set \
                     RESKILL_PYTHON to the interpreter it is installed in)",
                py.display()
            )
        })?;
        let text = serde_json::to_vec(request).map_err(|e| e.to_string())?;
        let mut stdin = child.stdin.take().expect("stdin is piped");
        // A driver that exits at once (no package) closes its stdin; its stderr says why.
        let _ = stdin.write_all(&text);
        drop(stdin);
        let stdout = child.stdout.take().expect("stdout is piped");
        let stderr = child.stderr.take().expect("stderr is piped");
        let stderr = std::thread::spawn(move || {
            let mut tail = std::collections::VecDeque::with_capacity(STDERR_TAIL);
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tail.len() == STDERR_TAIL {
                    tail.pop_front();
                }
                tail.push_back(line);
            }
            tail.into()
        });
        Ok(Driver {
            child,
            lines: BufReader::new(stdout).lines(),
            stderr,
        })
    }

    /// The next line of the answer; an error that says why the driver ended without one.
    fn next(&mut self) -> Result<Line, String> {
        match self.lines.next() {
            Some(Ok(text)) => serde_json::from_str(&text).map_err(|e| {
                format!("the Ray driver wrote a line that does not parse ({e}): {text}")
            }),
            Some(Err(e)) => Err(format!("reading the Ray driver's answer: {e}")),
            None => Err(String::new()),
        }
    }

    /// The driver's end: its exit status, and for `error` (or, when empty, the end of its
    /// answer) the message with the last lines it wrote to stderr.
    fn finish(self, error: Option<String>) -> Result<(), String> {
        let Driver {
            mut child, stderr, ..
        } = self;
        let status = child.wait();
        let tail = stderr.join().unwrap_or_default();
        let Some(error) = error else {
            return Ok(());
        };
        let error = if error.is_empty() {
            let status = status.map_or("?".into(), |s| s.to_string());
            format!(
                "the Ray driver ({} -m reskill.driver) ended ({status}) without an answer",
                python().display()
            )
        } else {
            error
        };
        Err(if tail.is_empty() {
            error
        } else {
            format!("{error}\nthe driver's last messages:\n{}", tail.join("\n"))
        })
    }

    /// Stops the driver: the checkpoint keeps every completed query.
    fn stop(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// [`crate::method::train::train`] on the cluster at `address`: the same model, byte for byte.
pub fn train(
    address: &str,
    task: TaskFiles,
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    on_round: &mut dyn FnMut(&RoundLog, f64) -> ControlFlow<()>,
) -> Result<TrainingState, TrainError> {
    let request = Request {
        ray: address.to_string(),
        task,
        work: Work::Train {
            config: Box::new(cfg.clone()),
            out: out.to_path_buf(),
            resume,
        },
    };
    let mut driver = Driver::start(&request).map_err(remote)?;
    loop {
        match driver.next() {
            Ok(Line::Round { log, wall_s }) => {
                if on_round(&log, wall_s).is_break() {
                    driver.stop();
                    return Err(TrainError::Stopped {
                        queries: log.query + 1,
                        checkpoint: checkpoint_path(out),
                    });
                }
            }
            Ok(Line::Trained) => {
                driver.finish(None).map_err(remote)?;
                return Ok(Model::load_complete(out)?.state);
            }
            Ok(Line::Error(message)) => {
                let _ = driver.finish(None);
                return Err(remote(message));
            }
            Ok(other) => {
                driver.stop();
                return Err(remote(format!(
                    "the Ray driver answered {other:?} to training"
                )));
            }
            Err(e) => return Err(remote(driver.finish(Some(e)).unwrap_err())),
        }
    }
}

/// [`crate::results::eval::evaluate`] on the cluster at `address`: the same evaluation, bit for
/// bit.
pub fn evaluate(
    address: &str,
    task: TaskFiles,
    model: &Path,
    strategies: &[Strategy],
    seeds: usize,
    episodes: usize,
) -> Result<Evaluation, String> {
    let request = Request {
        ray: address.to_string(),
        task,
        work: Work::Evaluate {
            model: model.to_path_buf(),
            strategies: strategies.to_vec(),
            seeds,
            episodes,
        },
    };
    let mut driver = Driver::start(&request)?;
    match driver.next() {
        Ok(Line::Evaluated(e)) => {
            driver.finish(None)?;
            Ok(*e)
        }
        Ok(Line::Error(message)) => {
            let _ = driver.finish(None);
            Err(message)
        }
        Ok(other) => {
            driver.stop();
            Err(format!(
                "the Ray driver answered {other:?} to an evaluation"
            ))
        }
        Err(e) => Err(driver.finish(Some(e)).unwrap_err()),
    }
}

fn remote(message: String) -> TrainError {
    TrainError::Farm(crate::farm::FarmError::Remote(message))
}
