//! What the learning nodes share: the current model, (re)loaded when `/reskill/model` announces
//! another one while the node runs, and the wiring of their topics.
//!
//! A node starts with the model of its `model` parameter (or `--model FILE`; empty: none) and
//! follows the announcements of the recovery trainer (reskill_msgs/ModelInfo, transient local).
//! An announced file that does not load, or whose bytes are not the announced hash, is refused
//! with the reason on rosout, and the node keeps the model it had: a bad file never leaves a
//! node without the model it was working with.

use crate::ros;
use crate::ros::wake::Wake;
use reskill::method::model::Model;
use reskill_msgs::RosType;
use reskill_msgs::builtin_interfaces::Time;
use reskill_msgs::reskill_msgs::ModelInfo;
use ros2_client::ros2::LogLevel;
use ros2_client::{MessageTypeName, Node, Publisher, QosProfile, Subscription};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A loaded model and what identifies it.
pub struct Loaded {
    pub model: Model,
    pub info: ModelInfo,
}

/// Reads and checks a finished model file; `profile` is what its announcement said of it, and
/// `sha256` (empty: any) the hash its bytes must have. The bytes hashed are the bytes parsed, and
/// only a regular file within `reskill::input::MODEL`'s cap is read.
pub fn load(path: &Path, profile: &str, sha256: &str) -> Result<Loaded, String> {
    let bytes = reskill::input::read(path, reskill::input::MODEL)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let before = sha256_hex(&bytes);
    if !sha256.is_empty() && sha256 != before {
        return Err(format!(
            "{}: its sha256 is {before}, announced {sha256}",
            path.display()
        ));
    }
    let model = Model::parse(path, &bytes)
        .and_then(|m| m.completed(path))
        .map_err(|e| e.to_string())?;
    let s = &model.state;
    let info = ModelInfo {
        path: absolute(path).display().to_string(),
        sha256: before,
        profile: profile.to_string(),
        vof: s.log.last().map_or(s.initial_vof, |l| l.vof),
        failure_modes: s.failure_modes.len() as u32,
        loaded: true,
    };
    Ok(Loaded { model, info })
}

fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// The current model of a node, following `/reskill/model`.
pub struct ModelWatch {
    current: Option<Arc<Loaded>>,
    announcements: Subscription<ModelInfo>,
    /// The last announcement acted on (path, hash): a latched one arrives again on rediscovery.
    last: Option<(String, String)>,
}

impl ModelWatch {
    /// Subscribes to `topic` and loads `initial` (empty: none); a file that does not load is an
    /// error, since the node was told to start with it.
    pub fn new(node: &mut Node, topic: &str, initial: &str) -> anyhow::Result<Self> {
        let announcements = subscribe(node, topic, ModelInfo::type_name(), ros::latched())?;
        let current = match initial {
            "" => None,
            file => Some(Arc::new(
                load(Path::new(file), "", "").map_err(|e| anyhow::anyhow!("model: {e}"))?,
            )),
        };
        Ok(ModelWatch {
            current,
            announcements,
            last: None,
        })
    }

    /// Wakes `wake` when an announcement comes.
    pub fn watch(&mut self, wake: &mut Wake) -> std::io::Result<()> {
        wake.watch(&mut self.announcements)
    }

    pub fn current(&self) -> Option<&Loaded> {
        self.current.as_deref()
    }

    /// The current model, to hand to another thread.
    pub fn shared(&self) -> Option<Arc<Loaded>> {
        self.current.clone()
    }

    /// Takes the announcements that arrived and loads the newest new one; logs what it did.
    pub fn poll(&mut self, node: &Node) {
        let mut newest = None;
        while let Ok(Some((info, _))) = self.announcements.take() {
            newest = Some(info);
        }
        let Some(info) = newest else {
            return;
        };
        let key = (info.path.clone(), info.sha256.clone());
        let same_as_current = self
            .current
            .as_ref()
            .is_some_and(|c| c.info.sha256 == info.sha256 && c.info.path == info.path);
        if self.last.as_ref() == Some(&key) || same_as_current {
            return;
        }
        self.last = Some(key);
        let keeping = match &self.current {
            Some(c) => format!("keeping {}", c.info.path),
            None => "still no model loaded".into(),
        };
        if !info.loaded {
            ros::log(
                node,
                Time::now(),
                LogLevel::Warn,
                &format!("model {} announced as not loaded; {keeping}", info.path),
            );
            return;
        }
        match load(Path::new(&info.path), &info.profile, &info.sha256) {
            Ok(loaded) => {
                ros::log(
                    node,
                    Time::now(),
                    LogLevel::Info,
                    &format!("model loaded: {}", describe(&loaded.info)),
                );
                self.current = Some(Arc::new(loaded));
            }
            Err(e) => {
                ros::log(
                    node,
                    Time::now(),
                    LogLevel::Error,
                    &format!("model refused: {e}; {keeping}"),
                );
            }
        }
    }
}

/// One line on a model for logs.
pub fn describe(info: &ModelInfo) -> String {
    format!(
        "{} (sha256 {}, {} failure modes, VoF {:.3})",
        info.path,
        &info.sha256[..info.sha256.len().min(12)],
        info.failure_modes,
        info.vof
    )
}

/// Takes `--model FILE` out of a node's arguments, as the override `model:=FILE` (it wins over
/// files and `-p`, being the most specific).
pub fn command_line(
    args: impl IntoIterator<Item = String>,
) -> Result<crate::ros::params::CommandLine, crate::ros::params::ParamError> {
    let mut rest = Vec::new();
    let mut model = None;
    let mut args = args.into_iter();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--model" => {
                model = Some(args.next().ok_or_else(|| {
                    crate::ros::params::ParamError::Usage("--model needs a file".into())
                })?)
            }
            _ => rest.push(a),
        }
    }
    let mut cl = crate::ros::params::CommandLine::parse(rest)?;
    if let Some(m) = model {
        cl.overrides.push(("model".into(), m));
    }
    Ok(cl)
}

/// The learning nodes' parameters are read at start (but `use_sim_time`); their model follows
/// `/reskill/model` instead.
pub fn read_at_start(name: &str, _: &ros2_client::ParameterValue) -> Result<(), String> {
    match name {
        "use_sim_time" => Ok(()),
        _ => Err(format!(
            "{name} is read at start; restart the node to change it"
        )),
    }
}

/// A subscription to the absolute topic `name`.
pub fn subscribe<M: 'static>(
    node: &mut Node,
    name: &str,
    ty: MessageTypeName,
    qos: QosProfile,
) -> anyhow::Result<Subscription<M>> {
    let topic = node
        .create_topic(&ros::name(name)?, ty, &qos)
        .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))?;
    node.create_subscription(&topic, Some(qos))
        .map_err(|e| anyhow::anyhow!("subscription to {name}: {e:?}"))
}

/// A publisher on the absolute topic `name`.
pub fn advertise<M: serde::Serialize>(
    node: &mut Node,
    name: &str,
    ty: MessageTypeName,
    qos: QosProfile,
) -> anyhow::Result<Publisher<M>> {
    let topic = node
        .create_topic(&ros::name(name)?, ty, &qos)
        .map_err(|e| anyhow::anyhow!("topic {name}: {e:?}"))?;
    node.create_publisher(&topic, Some(qos))
        .map_err(|e| anyhow::anyhow!("publisher on {name}: {e:?}"))
}

/// SHA-256 of `data` in lower-case hex: the identity of a model file.
pub fn sha256_hex(data: &[u8]) -> String {
    use sha2::Digest;
    format!("{:x}", sha2::Sha256::digest(data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_corrupt_file_is_refused_naming_it() {
        let dir = std::env::temp_dir().join(format!("reskill-watch-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("corrupt.json");
        std::fs::write(&file, "{not json").unwrap();
        let e = load(&file, "", "").err().unwrap();
        assert!(
            e.contains("corrupt.json") && e.contains("not a reskill model"),
            "{e}"
        );
        let e = load(&dir.join("absent.json"), "", "").err().unwrap();
        assert!(
            e.contains("absent.json") && e.contains("cannot read"),
            "{e}"
        );
        // Not the file announced: refused before it is parsed.
        let e = load(&file, "", &sha256_hex(b"another")).err().unwrap();
        assert!(
            e.contains("its sha256 is") && e.contains("announced"),
            "{e}"
        );
    }

    #[test]
    fn the_model_flag_becomes_the_last_override() {
        let args = [
            "--ros-args",
            "-p",
            "model:=a.json",
            "--",
            "--model",
            "b.json",
        ];
        let cl = command_line(args.iter().map(|s| s.to_string())).unwrap();
        assert_eq!(
            cl.overrides.last().unwrap(),
            &("model".into(), "b.json".into())
        );
        assert!(command_line(["--model".to_string()]).is_err());
    }
}
