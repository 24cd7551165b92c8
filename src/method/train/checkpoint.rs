//! The model file and the checkpoints of training: a versioned JSON document holding the
//! training state (the preconditions, the failure-mode GMM, the recovery datasets, the skill
//! graph and the training log), marked complete when training reached its budget. Written
//! atomically (a temporary file renamed into place), so a failed run never leaves a half-written
//! model where a good one was; read back with every part checked.

use super::TrainingState;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What the `format` field of a model file says.
pub const FORMAT: &str = "reskill-model";
/// The version this reskill writes and reads.
/// Version 2: a recovery's q counts the nominal skill after it (`episodes::recovered`).
pub const VERSION: u32 = 2;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: cannot write: {source}")]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: not a reskill model file: {message}")]
    Corrupt { file: PathBuf, message: String },
    #[error("{file}: model file version {found}; this reskill reads version {VERSION}")]
    Version { file: PathBuf, found: u64 },
    #[error("{file}: {message}")]
    Inconsistent { file: PathBuf, message: String },
}

/// A trained (or, in a checkpoint, partly trained) model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Model {
    pub format: String,
    pub version: u32,
    /// Whether training reached its budget (false in a checkpoint).
    pub complete: bool,
    pub state: TrainingState,
}

/// A model file as written: the same fields as `Model`, with the state borrowed, so that
/// checkpointing after every query does not copy the training state.
#[derive(Serialize)]
struct ModelFile<'a> {
    format: &'a str,
    version: u32,
    complete: bool,
    state: &'a TrainingState,
}

#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u64>,
}

/// Writes `state` as a model file (a checkpoint unless `complete`) next to `file` and renames it
/// into place.
pub fn save_state(state: &TrainingState, complete: bool, file: &Path) -> Result<(), ModelError> {
    let model = ModelFile {
        format: FORMAT,
        version: VERSION,
        complete,
        state,
    };
    let err = |source| ModelError::Write {
        file: file.to_path_buf(),
        source,
    };
    writable(file)?;
    let tmp = temporary(file);
    let text = serde_json::to_vec(&model).map_err(|e| err(std::io::Error::other(e)))?;
    let mut f = std::fs::File::create(&tmp).map_err(err)?;
    f.write_all(&text).map_err(err)?;
    f.sync_all().map_err(err)?;
    drop(f);
    std::fs::rename(&tmp, file).map_err(err)
}

/// Checks that a model can be written at `file`: it and its temporary file are absent or
/// regular files (never a device, a FIFO or a folder).
pub fn writable(file: &Path) -> Result<(), ModelError> {
    for f in [file.to_path_buf(), temporary(file)] {
        crate::input::writable(&f).map_err(|source| ModelError::Write { file: f, source })?;
    }
    Ok(())
}

fn temporary(file: &Path) -> PathBuf {
    let mut tmp = file.as_os_str().to_owned();
    tmp.push(".tmp");
    PathBuf::from(tmp)
}

impl Model {
    pub fn new(state: TrainingState, complete: bool) -> Self {
        Model {
            format: FORMAT.into(),
            version: VERSION,
            complete,
            state,
        }
    }

    /// Writes the model next to `file` and renames it into place.
    pub fn save(&self, file: &Path) -> Result<(), ModelError> {
        save_state(&self.state, self.complete, file)
    }

    /// Reads a model file of a finished training run.
    pub fn load_complete(file: &Path) -> Result<Self, ModelError> {
        Self::load(file)?.completed(file)
    }

    /// The model itself if its training run finished.
    pub fn completed(self, file: &Path) -> Result<Self, ModelError> {
        if !self.complete {
            return Err(ModelError::Inconsistent {
                file: file.to_path_buf(),
                message: "a checkpoint of an unfinished training run (finish it with `reskill train --resume`)".into(),
            });
        }
        Ok(self)
    }

    /// Reads and checks a model file (or a checkpoint); only a regular file within
    /// `input::MODEL`'s cap is read.
    pub fn load(file: &Path) -> Result<Self, ModelError> {
        let text =
            crate::input::read(file, crate::input::MODEL).map_err(|source| ModelError::Read {
                file: file.to_path_buf(),
                source,
            })?;
        Self::parse(file, &text)
    }

    /// Parses and checks the bytes of a model file read from `file`.
    pub fn parse(file: &Path, text: &[u8]) -> Result<Self, ModelError> {
        let corrupt = |message: String| ModelError::Corrupt {
            file: file.to_path_buf(),
            message,
        };
        let header: Header = serde_json::from_slice(text).map_err(|e| corrupt(e.to_string()))?;
        if header.format.as_deref() != Some(FORMAT) {
            return Err(corrupt(format!(
                "`format` is {:?}, expected \"{FORMAT}\"",
                header.format
            )));
        }
        match header.version {
            Some(v) if v == VERSION as u64 => {}
            Some(found) => {
                return Err(ModelError::Version {
                    file: file.to_path_buf(),
                    found,
                });
            }
            None => return Err(corrupt("no `version`".into())),
        }
        let model: Model = serde_json::from_slice(text).map_err(|e| corrupt(e.to_string()))?;
        model.check(file)?;
        Ok(model)
    }

    /// Cross-checks the parts: shapes agree and every number is usable.
    fn check(&self, file: &Path) -> Result<(), ModelError> {
        let bad = |message: String| ModelError::Inconsistent {
            file: file.to_path_buf(),
            message,
        };
        let s = &self.state;
        s.config
            .validate(file)
            .map_err(|e| bad(format!("training configuration: {e}")))?;
        if s.chain.preconditions.len() != crate::robot::skills::NOMINAL.len() + 1 {
            return Err(bad(format!(
                "{} preconditions; the task has {} skills and the goal",
                s.chain.preconditions.len(),
                crate::robot::skills::NOMINAL.len()
            )));
        }
        s.graph
            .validate()
            .map_err(|e| bad(format!("skill graph: {e}")))?;
        let m = s.failure_modes.len();
        let targets = s.targets();
        if s.graph.failure_modes() != m || s.graph.preconditions() + 1 != targets {
            return Err(bad(format!(
                "the skill graph has {} failure modes and {} preconditions, the model {m} and {}",
                s.graph.failure_modes(),
                s.graph.preconditions(),
                targets.saturating_sub(1)
            )));
        }
        if s.recoveries.len() != m * targets {
            return Err(bad(format!(
                "{} recoveries for {m} failure modes x {targets} targets",
                s.recoveries.len()
            )));
        }
        if s.labels.len() != s.discovery.failures.len() || s.labels.iter().any(|&l| l >= m) {
            return Err(bad(
                "failure labels do not match the failures and modes".into()
            ));
        }
        let dim = crate::method::features::DIM;
        if !s.failure_modes.standardizer.is_valid(dim)
            || s.failure_modes.gmm.dim() != dim
            || s.chain.preconditions.iter().any(|p| {
                !p.standardizer.is_valid(dim) || p.positive.dim() != dim || p.negative.dim() != dim
            })
        {
            return Err(bad(format!(
                "a density or standardiser is not over the {dim} features"
            )));
        }
        for (i, r) in s.recoveries.iter().enumerate() {
            if (r.failure_mode, r.target) != (i / targets, i % targets)
                || !(0.0..=1.0).contains(&r.q)
            {
                return Err(bad(format!("recovery {i} is malformed")));
            }
            for (n, d) in r.data.iter().enumerate() {
                if d.theta.len() != crate::robot::skills::RECOVERY_DIM
                    || d.theta
                        .iter()
                        .chain(d.state.0.iter())
                        .any(|v| !v.is_finite())
                {
                    return Err(bad(format!(
                        "recovery ({}, {}) datum {n}: needs {} finite parameters and a finite state",
                        r.failure_mode,
                        r.target,
                        crate::robot::skills::RECOVERY_DIM
                    )));
                }
            }
        }
        Ok(())
    }
}
