"""`reskill view`: the view topics on a Foxglove WebSocket, read by a WebSocket client as the
Foxglove app reads them (the SDK's protocol, foxglove.sdk.v1): every channel in CDR with its
type's full ros2msg definition; /tf, the door's markers and the robot model decode in rclpy;
the latched /tf_static and /robot_description reach a client that connects after they were
published; a port already taken is refused naming it."""

import json
import os
import struct
import subprocess
import time

import pytest
from rclpy.serialization import deserialize_message
from websockets.sync.client import connect

from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from conftest import BIN, Sim, foxglove_channels, start

TYPES = {"/tf": TFMessage, "/tf_static": TFMessage, "/robot_description": String,
         "/reskill/markers/door": MarkerArray}


@pytest.fixture(scope="module")
def view(ros_domain):
    sim = Sim(ros_domain)
    p = start([str(BIN / "reskill"), "view", "--port", "0"], ros_domain,
              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    line = p.stdout.readline()
    assert line.startswith("serving the view on ws://127.0.0.1:"), (line, p.stderr.read())
    port = int(line.split("ws://127.0.0.1:")[1].split()[0])
    # What the sim latched is published before any client connects.
    time.sleep(3.0)
    yield port
    p.terminate()
    assert p.wait(timeout=10) == 0, p.stderr.read()
    sim.stop()


def test_a_foxglove_client_gets_the_scene_in_cdr_with_its_definitions(view):
    with connect(f"ws://127.0.0.1:{view}", subprotocols=["foxglove.sdk.v1"],
                 open_timeout=10) as ws:
        channels = foxglove_channels(ws, TYPES)
        for topic, c in channels.items():
            assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg"), c
        tf = channels["/tf"]
        assert tf["schemaName"] == "tf2_msgs/msg/TFMessage"
        # The full definition, as a bag holds it: the type's own fields, then each dependency.
        assert tf["schema"].startswith("geometry_msgs/TransformStamped[] transforms")
        assert "MSG: geometry_msgs/TransformStamped" in tf["schema"]
        assert "MSG: visualization_msgs/MeshFile" in channels["/reskill/markers/door"]["schema"]

        ids = {i: topic for i, topic in enumerate(TYPES, start=1)}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[topic]["id"]} for i, topic in ids.items()]}))
        got = {}
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and len(got) < len(ids):
            m = ws.recv(timeout=15)
            if isinstance(m, str):
                continue
            opcode, sub = struct.unpack_from("<BI", m)
            if opcode != 1:
                continue
            topic = ids[sub]
            got.setdefault(topic, deserialize_message(m[13:], TYPES[topic]))
    assert set(got) == set(TYPES), sorted(got)
    children = {t.child_frame_id for t in got["/tf"].transforms}
    assert {"panda_link1", "door", "door_panel", "door_handle"} <= children, children
    assert {t.child_frame_id for t in got["/tf_static"].transforms} == {
        "panda_link8", "panda_hand", "panda_hand_tcp"}
    assert "<robot" in got["/robot_description"].data
    frames = {m.header.frame_id for m in got["/reskill/markers/door"].markers}
    assert frames == {"door_panel", "door_handle"}, frames


def test_a_port_already_taken_is_refused_naming_it(view, ros_domain):
    r = subprocess.run([str(BIN / "reskill"), "view", "--port", str(view)], capture_output=True,
                       text=True, timeout=30,
                       env=dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), RUST_LOG="error"))
    assert r.returncode != 0 and f"127.0.0.1:{view}" in r.stderr, r.stderr
