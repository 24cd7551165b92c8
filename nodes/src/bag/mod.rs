//! rosbag2's MCAP storage (rosbag2_storage_mcap's conventions), written with the `mcap` crate:
//! profile `ros2`; one schema per message type, encoding `ros2msg`, its data the full message
//! definition with its dependencies in the concatenated `MSG:` form; channels with message
//! encoding `cdr` and the `offered_qos_profiles` metadata; zstd-compressed chunks with message
//! indexes and the summary (statistics, chunk indexes), and the `rosbag2` metadata record
//! (`serialized_metadata`, rosbag2's BagMetadata in YAML) at the end. A chunk is written
//! whole or not at all, so a bag whose writer died still reads up to its last chunk.

pub mod episode;
pub mod evaluation;
pub mod play;
pub mod record;
pub mod replay;

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Message bytes per chunk before it is compressed and written (rosbag2's default is 768 KiB).
const CHUNK_SIZE: u64 = 768 * 1024;

const PRIMITIVES: [&str; 16] = [
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring", "time",
];

/// What can go wrong with a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{0}: the file exists already, and a bag is never written over")]
    Exists(PathBuf),
    #[error(
        "no definition of {0} (looked in AMENT_PREFIX_PATH's share/PKG/msg and in msgs/jazzy and msgs/ of this project)"
    )]
    NoDefinition(String),
}

/// Where message definitions are found: each prefix of `AMENT_PREFIX_PATH`, then the standard
/// ones this project keeps (`msgs/jazzy`, for bags written without a ROS environment) and its
/// interface packages.
fn definition_dirs() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::env::var("AMENT_PREFIX_PATH")
        .unwrap_or_default()
        .split(':')
        .filter(|p| !p.is_empty())
        .map(|p| PathBuf::from(p).join("share"))
        .collect();
    let msgs = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../msgs");
    dirs.extend([msgs.join("jazzy"), msgs]);
    dirs
}

/// The text of `pkg/msg/Type`'s .msg file.
fn msg_file(ty: &str) -> Result<String, BagError> {
    let (pkg, name) = split(ty);
    definition_dirs()
        .iter()
        .find_map(|d| {
            std::fs::read_to_string(d.join(pkg).join("msg").join(format!("{name}.msg"))).ok()
        })
        .ok_or_else(|| BagError::NoDefinition(ty.to_string()))
}

/// `pkg/msg/Type` or `pkg/Type` as (pkg, Type).
fn split(ty: &str) -> (&str, &str) {
    let pkg = ty.split('/').next().unwrap_or_default();
    (pkg, ty.rsplit('/').next().unwrap_or_default())
}

/// The message types the fields of a .msg text refer to, as `pkg/msg/Type` (`package`: the
/// text's own package, for bare names).
fn dependencies(text: &str, package: &str) -> Vec<String> {
    text.lines()
        .filter_map(|line| {
            let line = line.split('#').next()?.trim();
            let ty = line.split_whitespace().next()?;
            // A constant (`TYPE NAME=value`) has a primitive type; skip those too.
            let base = ty.split(['[', '<']).next()?;
            if base.is_empty() || PRIMITIVES.contains(&base) {
                return None;
            }
            Some(match base.split_once('/') {
                Some((pkg, name)) => format!("{pkg}/msg/{name}"),
                None if base == "Header" => "std_msgs/msg/Header".to_string(),
                None => format!("{package}/msg/{base}"),
            })
        })
        .collect()
}

/// The full definition of `ty` (`pkg/msg/Type`) as rosbag2 stores it: its .msg text, then each
/// type it depends on (depth first, each once) after a line of `=` and `MSG: pkg/Type`.
pub fn full_definition(ty: &str) -> Result<String, BagError> {
    let mut out = msg_file(ty)?;
    let mut seen = BTreeSet::from([ty.to_string()]);
    let mut todo = dependencies(&out, split(ty).0);
    todo.reverse();
    while let Some(dep) = todo.pop() {
        if !seen.insert(dep.clone()) {
            continue;
        }
        let text = msg_file(&dep)?;
        let (pkg, name) = split(&dep);
        out.push_str(&format!("\n{}\nMSG: {pkg}/{name}\n{text}", "=".repeat(80)));
        let mut next = dependencies(&text, pkg);
        next.reverse();
        todo.extend(next);
    }
    Ok(out)
}

/// How a topic's publisher offered it, as rosbag2 records it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Qos {
    /// Reliable, volatile.
    Reliable,
    /// Reliable, transient local (latched facts).
    Latched,
}

impl Qos {
    /// rosbag2's `offered_qos_profiles` YAML (history keep-last, depth, reliability,
    /// durability, infinite deadline and lifespan, automatic liveliness).
    pub fn offered_profiles(self, depth: usize) -> String {
        let durability = match self {
            Qos::Reliable => 2,
            Qos::Latched => 1,
        };
        let infinite = "{sec: 9223372036, nsec: 854775807}";
        format!(
            "- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n  deadline: {infinite}\n  lifespan: {infinite}\n  liveliness: 1\n  liveliness_lease_duration: {infinite}\n  avoid_ros_namespace_conventions: false\n"
        )
    }
}

/// A topic of the bag and its count.
struct Topic {
    name: String,
    ty: String,
    qos: Qos,
    channel: u16,
    count: u64,
}

/// `m` in CDR as a bag holds it: the encapsulation header (the representation, then the
/// options, 0), then the message.
pub fn cdr<M: serde::Serialize>(m: &M) -> Result<Vec<u8>, String> {
    use ros2_client::dds::rustdds::CDRSerializerAdapter;
    use ros2_client::dds::rustdds::no_key::SerializerAdapter;
    let mut bytes = CDRSerializerAdapter::<M>::output_encoding()
        .to_bytes()
        .to_vec();
    bytes.extend([0, 0]);
    bytes.extend(CDRSerializerAdapter::<M>::to_bytes(m).map_err(|e| e.to_string())?);
    Ok(bytes)
}

/// A rosbag2 MCAP bag being written.
pub struct BagWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    topics: Vec<Topic>,
    first_ns: Option<u64>,
    last_ns: u64,
    /// The bag's own facts (episode, strategy, outcome...): rosbag2's `custom_data`.
    custom: BTreeMap<String, String>,
}

impl BagWriter {
    pub fn create(path: &Path) -> Result<Self, BagError> {
        let io = |source| BagError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create_new(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => BagError::Exists(path.to_path_buf()),
            _ => io(e),
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library("reskill")
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            .create(BufWriter::new(file))
            .map_err(|source| BagError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(BagWriter {
            path: path.to_path_buf(),
            writer,
            topics: Vec::new(),
            first_ns: None,
            last_ns: 0,
            custom: BTreeMap::new(),
        })
    }

    fn mcap(&self, source: mcap::McapError) -> BagError {
        BagError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Adds topic `name` of type `ty` (`pkg/msg/Type`); returns its channel.
    pub fn add_topic(&mut self, name: &str, ty: &str, qos: Qos) -> Result<u16, BagError> {
        let definition = full_definition(ty)?;
        let schema = self
            .writer
            .add_schema(ty, "ros2msg", definition.as_bytes())
            .map_err(|e| self.mcap(e))?;
        let metadata = BTreeMap::from([
            (
                "offered_qos_profiles".to_string(),
                qos.offered_profiles(100),
            ),
            ("topic_type_hash".to_string(), String::new()),
        ]);
        let channel = self
            .writer
            .add_channel(schema, name, "cdr", &metadata)
            .map_err(|e| self.mcap(e))?;
        self.topics.push(Topic {
            name: name.to_string(),
            ty: ty.to_string(),
            qos,
            channel,
            count: 0,
        });
        Ok(channel)
    }

    /// Writes one CDR message (encapsulation header included) on `channel`, received at
    /// `log_ns` and sent at `publish_ns` (ns since the epoch).
    pub fn write(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        cdr: &[u8],
    ) -> Result<(), BagError> {
        let Some(topic) = self.topics.iter_mut().find(|t| t.channel == channel) else {
            return Err(BagError::Io {
                path: self.path.clone(),
                source: std::io::Error::other(format!("no channel {channel}")),
            });
        };
        topic.count += 1;
        let sequence = topic.count as u32;
        self.first_ns = Some(self.first_ns.map_or(log_ns, |f| f.min(log_ns)));
        self.last_ns = self.last_ns.max(log_ns);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.writer
            .write_to_known_channel(&header, cdr)
            .map_err(|e| self.mcap(e))
    }

    /// Closes the chunk under way and writes it out: what is written so far reads even if this
    /// process dies before [`BagWriter::finish`].
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.writer.flush().map_err(|e| self.mcap(e))
    }

    /// A fact about the whole bag, kept in the metadata's `custom_data`.
    pub fn set_custom(&mut self, key: &str, value: &str) {
        self.custom.insert(key.to_string(), value.to_string());
    }

    /// Writes the rosbag2 metadata record and the summary, and closes the file.
    pub fn finish(mut self) -> Result<u64, BagError> {
        let metadata = mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([("serialized_metadata".to_string(), self.metadata_yaml())]),
        };
        self.writer
            .write_metadata(&metadata)
            .map_err(|e| self.mcap(e))?;
        self.writer.finish().map_err(|e| self.mcap(e))?;
        Ok(self.topics.iter().map(|t| t.count).sum())
    }

    /// rosbag2's BagMetadata (version 9) in YAML.
    fn metadata_yaml(&self) -> String {
        let first = self.first_ns.unwrap_or(0);
        let count: u64 = self.topics.iter().map(|t| t.count).sum();
        let file = self
            .path
            .file_name()
            .map(|f| f.to_string_lossy().to_string())
            .unwrap_or_default();
        let quote = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""));
        let mut y = format!(
            "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  duration:\n    nanoseconds: {}\n  starting_time:\n    nanoseconds_since_epoch: {first}\n  message_count: {count}\n  topics_with_message_count:\n",
            self.last_ns.saturating_sub(first)
        );
        for t in &self.topics {
            let qos = t.qos.offered_profiles(100).replace('\n', "\n          ");
            y += &format!(
                "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles:\n          {}\n        type_description_hash: \"\"\n      message_count: {}\n",
                t.name,
                t.ty,
                qos.trim_end(),
                t.count
            );
        }
        y += &format!(
            "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - {}\n  files:\n    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {first}\n      duration:\n        nanoseconds: {}\n      message_count: {count}\n  custom_data:\n",
            quote(&file),
            quote(&file),
            self.last_ns.saturating_sub(first)
        );
        if self.custom.is_empty() {
            y = y.trim_end().to_string() + " {}\n";
        }
        for (k, v) in &self.custom {
            y += &format!("    {}: {}\n", quote(k), quote(v));
        }
        y + "  ros_distro: jazzy\n"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_definition_carries_its_dependencies_once_each() {
        let d = full_definition("reskill_msgs/msg/SymbolicState").unwrap();
        assert!(
            d.starts_with("# What the precondition monitor judges"),
            "{d}"
        );
        for dep in ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"] {
            assert_eq!(d.matches(dep).count(), 1, "{dep} in {d}");
        }
        let e = full_definition("reskill_msgs/msg/NoSuchType").unwrap_err();
        assert!(e.to_string().contains("reskill_msgs/msg/NoSuchType"), "{e}");
    }

    #[test]
    fn field_types_are_found_but_constants_and_primitives_are_not() {
        let deps = dependencies(
            "string KIND=\"x\"\nstd_msgs/Header header # the stamp\nfloat64[18] state\nFailureMode[] modes\nuint8[<=3] small\n",
            "reskill_msgs",
        );
        assert_eq!(
            deps,
            ["std_msgs/msg/Header", "reskill_msgs/msg/FailureMode"]
        );
    }
}
