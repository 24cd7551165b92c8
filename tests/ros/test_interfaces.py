"""rclpy against reskill's interface packages (msgs/franka_msgs, msgs/reskill_msgs).

Run inside the venv that scripts/ros-env builds: `source target/ros/env.sh && pytest tests/ros`.
Checks that every definition in msgs/ is built and importable, that rclpy's fields are the
definition's, that a WorldState survives rclpy's CDR round trip, and that the Rust crate
(msgs/examples/cdr.rs, the serializer ros2-client sends with) writes the bytes rclpy writes,
alignment padding aside.
Nothing here opens a DDS participant.
"""

import importlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest

try:
    from rclpy.serialization import deserialize_message, serialize_message
except ImportError as e:
    raise ImportError("rclpy is missing: run scripts/ros-env, then source target/ros/env.sh") from e

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ["franka_msgs", "reskill_msgs"]
KINDS = {"msg": ["cls"], "srv": ["Request", "Response"], "action": ["Goal", "Result", "Feedback"]}

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
              "int32", "uint32", "int64", "uint64", "string", "wstring"}
# The names rclpy gives the .msg primitive types where they differ.
RCLPY_TYPES = {"float64": "double", "float32": "float", "bool": "boolean", "byte": "octet",
               "char": "uint8"}


def definitions():
    """(package, kind, name, path) of every definition file in msgs/."""
    return [(package, kind, path.stem, path)
            for package in PACKAGES
            for kind in KINDS
            for path in sorted((ROOT / "msgs" / package / kind).glob(f"*.{kind}"))]


def expected_sections(package, text):
    """The fields of each section of a definition, as rclpy names them: {name: type}."""
    sections = [{}]
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line == "---":
            sections.append({})
            continue
        ty, rest = line.split(None, 1)
        if "=" in rest and len(rest.split("=", 1)[0].split()) == 1:
            continue  # a constant
        name = rest.split()[0]
        base, bracket, size = ty.partition("[")
        if "<=" in base:
            raise ValueError(f"bounded strings are not handled here: {line!r}")
        if base not in PRIMITIVES and "/" not in base:
            base = f"{package}/{base}"
        base = RCLPY_TYPES.get(base, base)
        size = size.rstrip("]")
        if not bracket:
            sections[-1][name] = base
        elif not size:
            sections[-1][name] = f"sequence<{base}>"
        elif size.startswith("<="):
            sections[-1][name] = f"sequence<{base}, {size[2:]}>"
        else:
            sections[-1][name] = f"{base}[{size}]"
    return sections


def interface(package, kind, name):
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def test_the_parser_names_types_as_rclpy_does():
    text = "int32 N=3\nfloat64 x 1  # x\nPoint[] ps\nstd_msgs/Header h\nbool[<=2] b\n---\n"
    assert expected_sections("pkg", text) == [
        {"x": "double", "ps": "sequence<pkg/Point>", "h": "std_msgs/Header",
         "b": "sequence<boolean, 2>"},
        {},
    ]


def test_every_definition_is_found():
    found = {(p, k, n) for p, k, n, _ in definitions()}
    assert {("reskill_msgs", "msg", "WorldState"), ("reskill_msgs", "srv", "ResetEpisode"),
            ("franka_msgs", "msg", "GraspEpsilon"), ("franka_msgs", "action", "Grasp"),
            ("franka_msgs", "action", "Move"), ("franka_msgs", "action", "Homing")} <= found


@pytest.mark.parametrize("package,kind,name,path",
                         [pytest.param(*d, id="/".join(d[:3])) for d in definitions()])
def test_rclpy_fields_are_the_definitions(package, kind, name, path):
    cls = interface(package, kind, name)
    parts = [cls if part == "cls" else getattr(cls, part) for part in KINDS[kind]]
    expected = expected_sections(package, path.read_text())
    assert len(expected) == len(parts), f"{path}: {len(expected)} sections"
    for part, fields in zip(parts, expected):
        # rclpy hides rosidl's placeholder member of an empty section.
        assert part.get_fields_and_field_types() == fields, f"{package}/{kind}/{name} {part}"


NAMES = ["q1", "q2", "q3", "q4", "q5", "q6", "q7", "gripper", "tcp_x", "tcp_y", "tcp_z",
         "handle_x", "handle_y", "handle_z", "handle_angle", "hinge_angle", "door_yaw",
         "tcp_roll"]


def world_state():
    """A WorldState whose every field is distinctive (u64 past 2^63, odd string lengths)."""
    from reskill_msgs.msg import WorldState

    message = WorldState()
    message.header.stamp.sec = 1_765_000_123
    message.header.stamp.nanosec = 987_654_321
    message.header.frame_id = "panda_link0"
    message.names = NAMES
    message.state = [(i + 1) * 0.125 - 1.0 / 3.0 for i in range(18)]
    message.seed = 2**63 + 12345
    message.episode = 42
    message.handle = "lever"
    message.door_open = True
    return message


def test_world_state_round_trips_through_cdr():
    from reskill_msgs.msg import WorldState

    message = world_state()
    data = serialize_message(message)
    assert data[:2] == b"\x00\x01", "CDR little endian"
    back = deserialize_message(data, WorldState)
    assert back == message
    assert back.seed == 2**63 + 12345 and list(back.names) == NAMES


def test_rust_writes_the_bytes_rclpy_writes():
    assert shutil.which("cargo"), "cargo is not on PATH: the Rust side cannot be built"
    message = world_state()
    stamp = message.header.stamp
    as_json = {
        "header": {"stamp": {"sec": stamp.sec, "nanosec": stamp.nanosec},
                   "frame_id": message.header.frame_id},
        "names": list(message.names),
        "state": list(message.state),
        "seed": message.seed,
        "episode": message.episode,
        "handle": message.handle,
        "door_open": message.door_open,
    }
    # Cheap after the workspace's release build (scripts/test), which builds the examples.
    rust = subprocess.run(
        ["cargo", "run", "--quiet", "--release", "--locked", "-p", "reskill_msgs",
         "--example", "cdr"],
        cwd=ROOT, input=json.dumps(as_json), capture_output=True, text=True, timeout=900)
    assert rust.returncode == 0, rust.stderr
    ours, theirs = bytes.fromhex(rust.stdout.strip()), serialize_message(message)
    assert len(ours) == len(theirs), f"Rust wrote {len(ours)} bytes, rclpy {len(theirs)}"
    # Fast CDR leaves alignment padding uninitialised; RustDDS writes zeros there. So the bytes
    # may differ only where Rust wrote 0, and rclpy must read Rust's bytes as the same message.
    differ = [i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b]
    assert all(ours[i] == 0 for i in differ), f"bytes differ at {differ}"
    assert deserialize_message(ours, type(message)) == message
