//! Node parameters as ROS 2 gives them: declared defaults, a ROS params YAML file
//! (`--params FILE`, or ROS's `--ros-args --params-file FILE`) and `--ros-args -p name:=value`
//! overrides, each checked against its declaration before the node starts.

use ros2_client::ParameterValue;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A parameter a node declares: its default (which fixes its type) and what values it accepts.
pub struct Declared {
    pub name: &'static str,
    pub default: ParameterValue,
    pub check: fn(&ParameterValue) -> Result<(), String>,
}

/// A parameter holding an absolute ROS name (a topic, service or action), `default` unless set.
pub fn ros_name(name: &'static str, default: &str) -> Declared {
    Declared {
        name,
        default: ParameterValue::String(default.into()),
        check: absolute_name,
    }
}

/// A string parameter that takes any value (a file, a handle, an id), with its default.
pub fn text(name: &'static str, default: &str) -> Declared {
    Declared {
        name,
        default: ParameterValue::String(default.into()),
        check: any,
    }
}

/// Accepts any value of the declared type.
pub fn any(_: &ParameterValue) -> Result<(), String> {
    Ok(())
}

/// A non-negative finite number.
pub fn non_negative(v: &ParameterValue) -> Result<(), String> {
    match v {
        ParameterValue::Double(x) if x.is_finite() && *x >= 0.0 => Ok(()),
        _ => Err("must be a finite number >= 0".into()),
    }
}

/// A positive finite number.
pub fn positive(v: &ParameterValue) -> Result<(), String> {
    match v {
        ParameterValue::Double(x) if x.is_finite() && *x > 0.0 => Ok(()),
        _ => Err("must be a finite number > 0".into()),
    }
}

/// A whole number of at least 1.
pub fn count(v: &ParameterValue) -> Result<(), String> {
    match v {
        ParameterValue::Integer(n) if *n >= 1 => Ok(()),
        _ => Err("must be a whole number >= 1".into()),
    }
}

/// A point: three finite numbers (m).
pub fn point(v: &ParameterValue) -> Result<(), String> {
    match v {
        ParameterValue::DoubleArray(x) if x.len() == 3 && x.iter().all(|c| c.is_finite()) => Ok(()),
        _ => Err("must be three finite numbers [x, y, z]".into()),
    }
}

/// An absolute ROS name, or empty (none).
pub fn optional_name(v: &ParameterValue) -> Result<(), String> {
    match v {
        ParameterValue::String(s) if s.is_empty() => Ok(()),
        _ => absolute_name(v).map_err(|e| format!("{e}, or empty")),
    }
}

/// An absolute ROS name (`/a/b`).
pub fn absolute_name(v: &ParameterValue) -> Result<(), String> {
    match v {
        ParameterValue::String(s)
            if s.starts_with('/')
                && s.len() > 1
                && !s.ends_with('/')
                && !s.contains("//")
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/') =>
        {
            Ok(())
        }
        _ => Err("must be an absolute ROS name such as /franka/joint_states".into()),
    }
}

/// A bad parameter, named with where it came from.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{0}")]
    Usage(String),
    #[error("params file {file}: {reason}")]
    File { file: PathBuf, reason: String },
    #[error("parameter {name} = {value} (from {origin}): {reason}")]
    Value {
        name: String,
        value: String,
        origin: String,
        reason: String,
    },
}

/// What the command line says about parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CommandLine {
    pub files: Vec<PathBuf>,
    pub overrides: Vec<(String, String)>,
}

impl CommandLine {
    /// Parses `[--params FILE] [--ros-args (-p name:=value | --params-file FILE | -r ...)...
    /// [--]]`. Remappings (`-r`) and log options are accepted and ignored: names are parameters.
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Self, ParamError> {
        let mut cl = CommandLine::default();
        let mut args = args.into_iter();
        let mut ros = false;
        let value = |flag: &str, v: Option<String>| {
            v.ok_or_else(|| ParamError::Usage(format!("{flag} needs a value")))
        };
        while let Some(a) = args.next() {
            match (ros, a.as_str()) {
                (_, "--ros-args") => ros = true,
                (true, "--") => ros = false,
                (false, "--params") | (true, "--params-file") => {
                    cl.files.push(value(&a, args.next())?.into())
                }
                (true, "-p" | "--param") => {
                    let p = value(&a, args.next())?;
                    let Some((name, v)) = p.split_once(":=") else {
                        return Err(ParamError::Usage(format!("-p {p}: expected name:=value")));
                    };
                    cl.overrides.push((name.to_string(), v.to_string()));
                }
                (true, "-r" | "--remap" | "--log-level" | "-e" | "--enclave") => {
                    value(&a, args.next())?;
                }
                (true, "--disable-rosout-logs" | "--disable-stdout-logs") => {}
                (_, "-h" | "--help") => return Err(ParamError::Usage(String::new())),
                _ => return Err(ParamError::Usage(format!("unexpected argument `{a}`"))),
            }
        }
        Ok(cl)
    }
}

/// Parameter values after the files and overrides, in declaration order.
pub type Values = BTreeMap<String, ParameterValue>;

/// Resolves the declared parameters of node `node` from the command line.
pub fn resolve(node: &str, declared: &[Declared], cl: &CommandLine) -> Result<Values, ParamError> {
    let mut values: Values = declared
        .iter()
        .map(|d| (d.name.to_string(), d.default.clone()))
        .collect();
    for file in &cl.files {
        for (name, yaml) in read_file(node, file)? {
            set(
                &mut values,
                declared,
                &name,
                &yaml,
                &file.display().to_string(),
            )?;
        }
    }
    for (name, text) in &cl.overrides {
        let yaml =
            serde_yaml_ng::from_str(text).unwrap_or(serde_yaml_ng::Value::String(text.clone()));
        set(&mut values, declared, name, &yaml, "--ros-args -p")?;
    }
    Ok(values)
}

/// The `ros__parameters` of `node` (or of `/**`) in a ROS params file, flattened with dots.
fn read_file(node: &str, file: &Path) -> Result<Vec<(String, serde_yaml_ng::Value)>, ParamError> {
    let fail = |reason: String| ParamError::File {
        file: file.to_path_buf(),
        reason,
    };
    let text =
        reskill::input::read_text(file, reskill::input::CONFIG).map_err(|e| fail(e.to_string()))?;
    let doc: serde_yaml_ng::Value =
        serde_yaml_ng::from_str(&text).map_err(|e| fail(format!("not YAML: {e}")))?;
    let serde_yaml_ng::Value::Mapping(nodes) = doc else {
        return Err(fail(
            "expected `node_name: {ros__parameters: {...}}`".into(),
        ));
    };
    let mut out = Vec::new();
    for (key, body) in nodes {
        let key = key.as_str().unwrap_or_default();
        if !matches!(key.trim_start_matches('/'), k if k == node || k == "**") {
            continue;
        }
        let Some(params) = body.get("ros__parameters") else {
            return Err(fail(format!("{key}: missing ros__parameters")));
        };
        flatten("", params, &mut out).map_err(|e| fail(format!("{key}: {e}")))?;
    }
    Ok(out)
}

fn flatten(
    prefix: &str,
    v: &serde_yaml_ng::Value,
    out: &mut Vec<(String, serde_yaml_ng::Value)>,
) -> Result<(), String> {
    let serde_yaml_ng::Value::Mapping(m) = v else {
        return Err("ros__parameters must be a mapping".into());
    };
    for (k, v) in m {
        let k = k.as_str().ok_or("parameter names must be strings")?;
        let name = if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            serde_yaml_ng::Value::Mapping(_) => flatten(&name, v, out)?,
            _ => out.push((name, v.clone())),
        }
    }
    Ok(())
}

fn set(
    values: &mut Values,
    declared: &[Declared],
    name: &str,
    yaml: &serde_yaml_ng::Value,
    source: &str,
) -> Result<(), ParamError> {
    let fail = |reason: String| ParamError::Value {
        name: name.to_string(),
        value: serde_yaml_ng::to_string(yaml)
            .unwrap_or_default()
            .trim()
            .to_string(),
        origin: source.to_string(),
        reason,
    };
    let Some(d) = declared.iter().find(|d| d.name == name) else {
        let known: Vec<&str> = declared.iter().map(|d| d.name).collect();
        return Err(fail(format!(
            "unknown parameter (known: {})",
            known.join(", ")
        )));
    };
    let value = convert(&d.default, yaml)
        .ok_or_else(|| fail(format!("expected {}", type_name(&d.default))))?;
    (d.check)(&value).map_err(fail)?;
    values.insert(name.to_string(), value);
    Ok(())
}

/// `yaml` as a value of the type of `like` (an integer is accepted for a double, as ROS does).
fn convert(like: &ParameterValue, yaml: &serde_yaml_ng::Value) -> Option<ParameterValue> {
    use ParameterValue as P;
    Some(match like {
        P::Boolean(_) => P::Boolean(yaml.as_bool()?),
        P::Integer(_) => P::Integer(yaml.as_i64()?),
        P::Double(_) => P::Double(yaml.as_f64()?),
        P::String(_) => P::String(yaml.as_str()?.to_string()),
        P::DoubleArray(_) => P::DoubleArray(
            yaml.as_sequence()?
                .iter()
                .map(|v| v.as_f64())
                .collect::<Option<_>>()?,
        ),
        P::StringArray(_) => P::StringArray(
            yaml.as_sequence()?
                .iter()
                .map(|v| v.as_str().map(str::to_string))
                .collect::<Option<_>>()?,
        ),
        _ => return None,
    })
}

fn type_name(v: &ParameterValue) -> &'static str {
    use ParameterValue as P;
    match v {
        P::Boolean(_) => "a bool",
        P::Integer(_) => "an integer",
        P::Double(_) => "a number",
        P::String(_) => "a string",
        P::DoubleArray(_) => "a list of numbers",
        P::StringArray(_) => "a list of strings",
        _ => "a value",
    }
}

/// Typed access to resolved values (every declared name is present with its declared type).
pub trait Get {
    fn double(&self, name: &str) -> f64;
    fn string(&self, name: &str) -> String;
    fn integer(&self, name: &str) -> i64;
    fn boolean(&self, name: &str) -> bool;
    fn doubles(&self, name: &str) -> Vec<f64>;
}

impl Get for Values {
    fn double(&self, name: &str) -> f64 {
        match self.get(name) {
            Some(ParameterValue::Double(x)) => *x,
            _ => f64::NAN,
        }
    }
    fn string(&self, name: &str) -> String {
        match self.get(name) {
            Some(ParameterValue::String(s)) => s.clone(),
            _ => String::new(),
        }
    }
    fn integer(&self, name: &str) -> i64 {
        match self.get(name) {
            Some(ParameterValue::Integer(i)) => *i,
            _ => 0,
        }
    }
    fn boolean(&self, name: &str) -> bool {
        matches!(self.get(name), Some(ParameterValue::Boolean(true)))
    }
    fn doubles(&self, name: &str) -> Vec<f64> {
        match self.get(name) {
            Some(ParameterValue::DoubleArray(x)) => x.clone(),
            _ => vec![],
        }
    }
}

/// The door task of a node's `scene` and `skills` files (empty: config/'s) on handle `handle`
/// (empty: the scene's default).
pub fn task(values: &Values, handle: &str) -> anyhow::Result<reskill::robot::task::Task> {
    Ok(task_files(values, handle)?.task()?)
}

/// The task's files named by the `scene` and `skills` parameters (the shipped ones where
/// empty), with `handle` (the scene's default where empty), read and checked.
pub fn task_files(values: &Values, handle: &str) -> anyhow::Result<reskill::farm::TaskFiles> {
    use reskill::config::SceneConfig;
    use reskill::robot::skills::SkillSet;
    let file = |name: &str, default: PathBuf| match values.string(name) {
        s if s.is_empty() => default,
        s => PathBuf::from(s),
    };
    let scene = file("scene", SceneConfig::default_file());
    let skills = file("skills", SkillSet::default_file());
    let name = if handle.is_empty() {
        SceneConfig::load(&scene)?.default_handle
    } else {
        handle.to_string()
    };
    Ok(reskill::farm::TaskFiles::read(&scene, &skills, &name)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn declared() -> Vec<Declared> {
        vec![
            Declared {
                name: "real_time_factor",
                default: ParameterValue::Double(1.0),
                check: non_negative,
            },
            Declared {
                name: "arm_id",
                default: ParameterValue::String("panda".into()),
                check: any,
            },
        ]
    }

    fn args(a: &[&str]) -> CommandLine {
        CommandLine::parse(a.iter().map(|s| s.to_string())).unwrap()
    }

    #[test]
    fn overrides_beat_the_file_which_beats_the_defaults() {
        let dir = std::env::temp_dir().join(format!("reskill-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("p.yaml");
        std::fs::write(
            &file,
            "reskill_sim:\n  ros__parameters:\n    real_time_factor: 0\n    arm_id: fr3\nother:\n  ros__parameters:\n    x: 1\n",
        )
        .unwrap();
        let f = file.to_str().unwrap();
        let v = resolve("reskill_sim", &declared(), &args(&["--params", f])).unwrap();
        assert_eq!(v.double("real_time_factor"), 0.0);
        assert_eq!(v.string("arm_id"), "fr3");
        let v = resolve(
            "reskill_sim",
            &declared(),
            &args(&["--params", f, "--ros-args", "-p", "real_time_factor:=2.5"]),
        )
        .unwrap();
        assert_eq!(v.double("real_time_factor"), 2.5);
        assert_eq!(
            resolve("x", &declared(), &args(&[]))
                .unwrap()
                .string("arm_id"),
            "panda"
        );
    }

    #[test]
    fn bad_values_are_refused_with_their_name_and_source() {
        let e = resolve(
            "reskill_sim",
            &declared(),
            &args(&["--ros-args", "-p", "real_time_factor:=-1"]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("real_time_factor") && e.contains(">= 0"), "{e}");
        let e = resolve(
            "reskill_sim",
            &declared(),
            &args(&["--ros-args", "-p", "real_time_factr:=1"]),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("unknown parameter") && e.contains("real_time_factor"),
            "{e}"
        );
        let e = resolve(
            "reskill_sim",
            &declared(),
            &args(&["--ros-args", "-p", "real_time_factor:=fast"]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("expected a number"), "{e}");
        assert!(CommandLine::parse(["--ros-args".into(), "-p".into(), "x".into()]).is_err());
        let executor = crate::executor::declared();
        for bad in [
            "workspace_max:=[0.9, 0.9]",
            "workspace_max:=[0.9, .nan, 1.0]",
        ] {
            let e = resolve(
                "reskill_skill_executor",
                &executor,
                &args(&["--ros-args", "-p", bad]),
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("workspace_max") && e.contains("three finite numbers"),
                "{e}"
            );
        }
        let ok = resolve(
            "reskill_skill_executor",
            &executor,
            &args(&["--ros-args", "-p", "workspace_max:=[0.9, 0.5, 1]"]),
        )
        .unwrap();
        assert_eq!(ok.doubles("workspace_max"), vec![0.9, 0.5, 1.0]);
    }

    #[test]
    fn a_malformed_file_is_named() {
        let dir = std::env::temp_dir().join(format!("reskill-params-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("bad.yaml");
        std::fs::write(&file, "reskill_sim: [unclosed").unwrap();
        let e = resolve(
            "reskill_sim",
            &declared(),
            &args(&["--params", file.to_str().unwrap()]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("bad.yaml") && e.contains("not YAML"), "{e}");
        std::fs::write(&file, "reskill_sim:\n  real_time_factor: 1\n").unwrap();
        let e = resolve(
            "reskill_sim",
            &declared(),
            &args(&["--params", file.to_str().unwrap()]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("ros__parameters"), "{e}");
    }
}
