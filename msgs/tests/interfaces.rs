//! Drift test: every Rust wire type against its ROS definition file, field by field (name,
//! order, type), since serde's field order is the CDR layout and a mismatch garbles the wire
//! silently.
//!
//! The project's own packages are read from `msgs/franka_msgs`, `msgs/reskill_msgs` and the
//! `msgs/tf2_msgs` stand-in. The
//! standard ones are read from the ROS 2 prefixes in `AMENT_PREFIX_PATH` (scripts/ros-env's
//! venv), and only when it is set. The Rust side is read through serde with serde-reflection.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use reskill_msgs::builtin_interfaces::{Duration, Time};
use reskill_msgs::franka_msgs::{Grasp, GraspEpsilon, Homing, Move};
use reskill_msgs::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, Transform,
    TransformStamped, Vector3,
};
use reskill_msgs::nav_msgs::Path as NavPath;
use reskill_msgs::reskill_msgs::{
    Belief, ClassifyFailure, DrawSkillGraph, ExecuteTask, FailureMode, LoadModel, ModelInfo,
    ResetEpisode, SkillEvent, SymbolicState, TrainRecoveries, TrainingProgress, WorldState,
};
use reskill_msgs::rosgraph_msgs::Clock;
use reskill_msgs::sensor_msgs::{CompressedImage, JointState};
use reskill_msgs::std_msgs::{ColorRGBA, Header, StringMsg};
use reskill_msgs::std_srvs::Trigger;
use reskill_msgs::tf2_msgs::TFMessage;
use reskill_msgs::visualization_msgs::{Marker, MarkerArray, MeshFile, UVCoordinate};
use reskill_msgs::{RosAction, RosService, RosType};
use serde::de::DeserializeOwned;
use serde_reflection::{ContainerFormat, Format, Registry, Tracer, TracerConfig};

/// The packages defined in this repository; the others come from a ROS 2 install.
const OWN_PACKAGES: [&str; 3] = ["franka_msgs", "reskill_msgs", "tf2_msgs"];

// ---------------------------------------------------------------------------------------------
// The definition files

#[derive(Debug, PartialEq)]
enum Array {
    None,
    Fixed(usize),
    /// `T[<=N]`: a sequence on the wire, like `T[]`.
    Bounded(usize),
    Unbounded,
}

#[derive(Debug, PartialEq)]
struct Field {
    /// A primitive (`float64`, `string`, bounds dropped) or a message as `package/Type`.
    base: String,
    array: Array,
    name: String,
}

const PRIMITIVES: [&str; 15] = [
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// The sections of a `.msg` (one), `.srv` (two) or `.action` (three) file of `package`.
fn parse(package: &str, text: &str) -> Result<Vec<Vec<Field>>, String> {
    let mut sections = vec![Vec::new()];
    for (number, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        if line == "---" {
            sections.push(Vec::new());
            continue;
        }
        let bad = |why: &str| format!("line {}: {why}: {line:?}", number + 1);
        let (ty, rest) = line
            .split_once(char::is_whitespace)
            .ok_or_else(|| bad("no name"))?;
        let rest = rest.trim();
        // A constant is `TYPE NAME=VALUE`; a default value follows the name after a space.
        if rest
            .split_once('=')
            .is_some_and(|(name, _)| !name.trim().contains(char::is_whitespace))
        {
            continue;
        }
        let name = rest
            .split_whitespace()
            .next()
            .unwrap_or_default()
            .to_string();
        let (base, array) = match ty.strip_suffix(']').and_then(|t| t.rsplit_once('[')) {
            None => (ty, Array::None),
            Some((base, "")) => (base, Array::Unbounded),
            Some((base, size)) => match size.strip_prefix("<=") {
                Some(bound) => (
                    base,
                    Array::Bounded(bound.parse().map_err(|_| bad("bound"))?),
                ),
                None => (
                    base,
                    Array::Fixed(size.parse().map_err(|_| bad("array size"))?),
                ),
            },
        };
        // `string<=N` is a string on the wire.
        let base = base.split("<=").next().unwrap_or_default();
        let base = if PRIMITIVES.contains(&base) || base.contains('/') {
            base.to_string()
        } else {
            format!("{package}/{base}")
        };
        sections
            .last_mut()
            .expect("one section at least")
            .push(Field { base, array, name });
    }
    Ok(sections)
}

/// The serde format a field of the definition must have. `messages` maps `package/Type` to
/// the serde name of the Rust type for it.
fn format_of(field: &Field, messages: &BTreeMap<String, String>) -> Result<Format, String> {
    let base = match field.base.as_str() {
        "bool" => Format::Bool,
        "byte" | "char" | "uint8" => Format::U8,
        "int8" => Format::I8,
        "int16" => Format::I16,
        "uint16" => Format::U16,
        "int32" => Format::I32,
        "uint32" => Format::U32,
        "int64" => Format::I64,
        "uint64" => Format::U64,
        "float32" => Format::F32,
        "float64" => Format::F64,
        "string" => Format::Str,
        message => match messages.get(message) {
            Some(rust) => Format::TypeName(rust.clone()),
            None => return Err(format!("{message} (field {}) has no Rust type", field.name)),
        },
    };
    Ok(match field.array {
        Array::None => base,
        Array::Fixed(size) => Format::TupleArray {
            content: Box::new(base),
            size,
        },
        Array::Bounded(_) | Array::Unbounded => Format::Seq(Box::new(base)),
    })
}

// ---------------------------------------------------------------------------------------------
// The Rust types

/// One interface: its ROS name and the serde names of the Rust types of its sections.
struct Interface {
    package: &'static str,
    kind: &'static str,
    name: &'static str,
    sections: Vec<String>,
}

impl Interface {
    fn ros_name(&self) -> String {
        format!("{}/{}/{}", self.package, self.kind, self.name)
    }

    fn file(&self, prefix: &Path) -> PathBuf {
        let Self {
            package,
            kind,
            name,
            ..
        } = self;
        prefix
            .join(package)
            .join(kind)
            .join(format!("{name}.{kind}"))
    }
}

/// Every type the crate has, traced.
struct RustTypes {
    tracer: Tracer,
    interfaces: Vec<Interface>,
}

impl RustTypes {
    fn trace<T: DeserializeOwned>(&mut self) -> String {
        let rust = std::any::type_name::<T>();
        match self.tracer.trace_simple_type::<T>() {
            Ok((Format::TypeName(name), _)) => name,
            Ok((format, _)) => panic!("{rust} is not a struct to serde: {format:?}"),
            Err(e) => panic!("tracing {rust}: {e}"),
        }
    }

    fn msg<T: RosType + DeserializeOwned>(mut self) -> Self {
        let sections = vec![self.trace::<T>()];
        self.interfaces.push(Interface {
            package: T::PACKAGE,
            kind: "msg",
            name: T::NAME,
            sections,
        });
        self
    }

    fn srv<S: RosService>(mut self) -> Self {
        let sections = vec![self.trace::<S::Request>(), self.trace::<S::Response>()];
        self.interfaces.push(Interface {
            package: S::PACKAGE,
            kind: "srv",
            name: S::NAME,
            sections,
        });
        self
    }

    fn action<A: RosAction>(mut self) -> Self {
        let sections = vec![
            self.trace::<A::Goal>(),
            self.trace::<A::Result>(),
            self.trace::<A::Feedback>(),
        ];
        let (package, name) = (A::PACKAGE, A::NAME);
        self.interfaces.push(Interface {
            package,
            kind: "action",
            name,
            sections,
        });
        self
    }
}

/// The interfaces, the serde formats of their types, and each message's Rust type by ROS name.
fn rust_types() -> (Vec<Interface>, Registry, BTreeMap<String, String>) {
    let types = RustTypes {
        tracer: Tracer::new(TracerConfig::default()),
        interfaces: Vec::new(),
    }
    .msg::<Time>()
    .msg::<Header>()
    .msg::<StringMsg>()
    .msg::<Point>()
    .msg::<Quaternion>()
    .msg::<Pose>()
    .msg::<PoseStamped>()
    .msg::<PoseWithCovariance>()
    .msg::<PoseWithCovarianceStamped>()
    .msg::<Vector3>()
    .msg::<Transform>()
    .msg::<TransformStamped>()
    .msg::<TFMessage>()
    .msg::<Duration>()
    .msg::<ColorRGBA>()
    .msg::<CompressedImage>()
    .msg::<UVCoordinate>()
    .msg::<MeshFile>()
    .msg::<Marker>()
    .msg::<MarkerArray>()
    .msg::<NavPath>()
    .msg::<JointState>()
    .msg::<Clock>()
    .srv::<Trigger>()
    .msg::<GraspEpsilon>()
    .action::<Grasp>()
    .action::<Move>()
    .action::<Homing>()
    .msg::<WorldState>()
    .srv::<ResetEpisode>()
    .msg::<Belief>()
    .msg::<SymbolicState>()
    .msg::<FailureMode>()
    .msg::<SkillEvent>()
    .msg::<TrainingProgress>()
    .msg::<ModelInfo>()
    .srv::<ClassifyFailure>()
    .srv::<LoadModel>()
    .srv::<DrawSkillGraph>()
    .action::<ExecuteTask>()
    .action::<TrainRecoveries>();
    let registry = types
        .tracer
        .registry()
        .expect("the traced formats are complete");
    let messages = types
        .interfaces
        .iter()
        .filter(|i| i.kind == "msg")
        .map(|i| (format!("{}/{}", i.package, i.name), i.sections[0].clone()))
        .collect();
    (types.interfaces, registry, messages)
}

// ---------------------------------------------------------------------------------------------
// The comparison

/// What differs between `interface`'s Rust types and the definition `text`, one line each.
fn drift(
    interface: &Interface,
    text: &str,
    registry: &Registry,
    messages: &BTreeMap<String, String>,
) -> Vec<String> {
    let ros_name = interface.ros_name();
    let sections = match parse(interface.package, text) {
        Ok(sections) => sections,
        Err(e) => return vec![format!("{ros_name}: {e}")],
    };
    if sections.len() != interface.sections.len() {
        let (ros, rust) = (sections.len(), interface.sections.len());
        return vec![format!("{ros_name}: {ros} sections in ROS, {rust} in Rust")];
    }
    let mut found = Vec::new();
    for (fields, rust) in sections.iter().zip(&interface.sections) {
        let expected: Result<Vec<(String, Format)>, String> = if fields.is_empty() {
            // rosidl's placeholder member of an empty structure.
            Ok(vec![(
                "structure_needs_at_least_one_member".into(),
                Format::U8,
            )])
        } else {
            fields
                .iter()
                .map(|f| Ok((f.name.clone(), format_of(f, messages)?)))
                .collect()
        };
        let actual: Vec<(String, Format)> = match registry.get(rust) {
            Some(ContainerFormat::Struct(fields)) => fields
                .iter()
                .map(|f| (f.name.clone(), f.value.clone()))
                .collect(),
            other => {
                found.push(format!(
                    "{ros_name}: Rust type {rust} is not a struct: {other:?}"
                ));
                continue;
            }
        };
        match expected {
            Err(e) => found.push(format!("{ros_name}: {e}")),
            Ok(expected) if expected != actual => found.push(format!(
                "{ros_name} vs Rust {rust}:\n  ROS:  {expected:?}\n  Rust: {actual:?}"
            )),
            Ok(_) => {}
        }
    }
    found
}

fn read(file: &Path) -> String {
    std::fs::read_to_string(file).unwrap_or_else(|e| panic!("reading {}: {e}", file.display()))
}

fn packages_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

// ---------------------------------------------------------------------------------------------

#[test]
fn parser_reads_the_grammar() {
    let text = "\
# a comment line
int32 LIMIT=3            # a constant
string NAME = \"a=b\"      # a constant with spaces
float64 x 1.5            # a default value
string<=8 label
uint8[4] fixed
float32[<=5] bounded
geometry_msgs/Point[] points
Other nested
---
---
bool done
";
    let field = |base: &str, array, name: &str| Field {
        base: base.into(),
        array,
        name: name.into(),
    };
    let expected = vec![
        vec![
            field("float64", Array::None, "x"),
            field("string", Array::None, "label"),
            field("uint8", Array::Fixed(4), "fixed"),
            field("float32", Array::Bounded(5), "bounded"),
            field("geometry_msgs/Point", Array::Unbounded, "points"),
            field("pkg/Other", Array::None, "nested"),
        ],
        vec![],
        vec![field("bool", Array::None, "done")],
    ];
    assert_eq!(parse("pkg", text), Ok(expected));
    assert!(
        parse("pkg", "float64[x] bad")
            .unwrap_err()
            .contains("array size")
    );
    assert!(parse("pkg", "float64").unwrap_err().contains("no name"));
}

#[test]
fn own_packages_match_the_rust_types() {
    let (interfaces, registry, messages) = rust_types();
    let dir = packages_dir();
    let mut found = Vec::new();
    for interface in interfaces
        .iter()
        .filter(|i| OWN_PACKAGES.contains(&i.package))
    {
        found.extend(drift(
            interface,
            &read(&interface.file(&dir)),
            &registry,
            &messages,
        ));
    }
    assert!(
        found.is_empty(),
        "the Rust types differ from msgs/*:\n{}",
        found.join("\n")
    );
}

/// Every definition file of the own packages has a Rust type and is built by its CMakeLists.txt.
#[test]
fn every_own_definition_has_a_rust_type_and_is_built() {
    let (interfaces, ..) = rust_types();
    let dir = packages_dir();
    for package in OWN_PACKAGES {
        let cmake = read(&dir.join(package).join("CMakeLists.txt"));
        for kind in ["msg", "srv", "action"] {
            let Ok(entries) = std::fs::read_dir(dir.join(package).join(kind)) else {
                continue;
            };
            for entry in entries {
                let file = entry.expect("a readable directory").file_name();
                let file = file.to_string_lossy();
                let name = file.strip_suffix(&format!(".{kind}")).unwrap_or(&file);
                assert!(
                    interfaces
                        .iter()
                        .any(|i| (i.package, i.kind, i.name) == (package, kind, name)),
                    "{package}/{kind}/{file} has no Rust type in reskill_msgs"
                );
                assert!(
                    cmake.contains(&format!("\"{kind}/{file}\"")),
                    "{package}/CMakeLists.txt does not generate {kind}/{file}"
                );
            }
        }
    }
}

#[test]
fn standard_types_match_the_installed_definitions() {
    let prefixes = std::env::var_os("AMENT_PREFIX_PATH").expect(
        "AMENT_PREFIX_PATH is unset, so the standard types cannot be checked against ROS 2's \
         definitions: run scripts/ros-env, then source target/ros/env.sh",
    );
    let shares: Vec<PathBuf> = std::env::split_paths(&prefixes)
        .map(|p| p.join("share"))
        .collect();
    let (interfaces, registry, messages) = rust_types();
    let mut found = Vec::new();
    for interface in interfaces
        .iter()
        .filter(|i| !OWN_PACKAGES.contains(&i.package))
    {
        match shares
            .iter()
            .map(|s| interface.file(s))
            .find(|f| f.is_file())
        {
            Some(file) => found.extend(drift(interface, &read(&file), &registry, &messages)),
            None => found.push(format!(
                "{}: no definition under {shares:?}",
                interface.ros_name()
            )),
        }
    }
    assert!(
        found.is_empty(),
        "the Rust types differ from ROS 2's:\n{}",
        found.join("\n")
    );
}

/// The check can fail: WorldState's definition with two fields swapped.
#[test]
fn a_swapped_field_is_caught() {
    let (interfaces, registry, messages) = rust_types();
    let world_state = interfaces
        .iter()
        .find(|i| i.name == "WorldState")
        .expect("WorldState");
    let text = read(&world_state.file(&packages_dir()));
    let mut lines: Vec<&str> = text.lines().collect();
    let at = |name: &str| lines.iter().position(|l| l.starts_with(name)).expect(name);
    let (seed, episode) = (at("uint64 seed"), at("uint64 episode"));
    lines.swap(seed, episode);
    let text = lines.join("\n");
    let found = drift(world_state, &text, &registry, &messages);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(
        found[0].contains("reskill_msgs/msg/WorldState vs Rust WorldState"),
        "{found:?}"
    );
}
