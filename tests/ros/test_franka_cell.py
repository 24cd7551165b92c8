"""The executor as a real cell needs it, against reskill_sim through `reskill launch`: the
pre-flight names what does not fit the cell (no controller on the equilibrium pose topic, other
joint names and base frame, a gripper that is not there, a silent handle detector, streams
slower than the cell needs, a topic of another type); a dry run plans the skills and the
recovery it would choose as paths and sends the arm nothing; an
equilibrium pose outside the workspace box or faster than the limits is refused and the arm
holds; a state stream that stops holds the arm and aborts the goal; a grasp that franka_gripper
judges missed is told in the skill's end event and leads to the failure path (a failure mode
and a recovery), not an aborted goal; and the gripper is homed before the first task."""

import math
import os
import signal
import subprocess
import time
from contextlib import contextmanager

import rclpy
import rclpy.executors
import yaml
from rclpy.action import ActionClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import Log
from reskill_msgs.action import ExecuteTask
from reskill_msgs.msg import SkillEvent, WorldState

from conftest import BIN, ROOT, child_of, start, wait_for

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
ROSOUT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
MODEL = str(ROOT / "bags" / "model.json")
EQUILIBRIUM = "/cartesian_impedance_example_controller/equilibrium_pose"
NOMINAL = ["ReachAndGraspHandle", "RotateHandle", "PullHandle"]


class Cell:
    """A launch of the node set with the executor's parameters `executor`, and an rclpy peer
    created once the set is up and matched."""

    def __init__(self, domain, work, executor, model=None):
        params = work / f"executor-{len(list(work.iterdir()))}.yaml"
        # As on a real cell, whose controller applies each pose on arrival: no targets ahead.
        executor = {"command_lead": 0.0, **executor}
        params.write_text(yaml.safe_dump(
            {"reskill_skill_executor": {"ros__parameters": executor}}))
        argv = [str(BIN / "reskill"), "launch", "--logs", str(work / f"logs-{params.stem}"),
                "--params", str(ROOT / "config" / "evaluation.yaml"), "--params", str(params)]
        if model:
            argv += ["--model", model]
        self.launch = start(argv, domain, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        line = self.launch.stdout.readline()
        assert "up and matched" in line, line
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("reskill_cell_peer", context=self.ctx)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.logs = []
        self.node.create_subscription(Log, "/rosout", self.logs.append, ROSOUT)
        self.client = ActionClient(self.node, ExecuteTask, "/reskill/execute_task")
        self.spin(self.client.server_is_ready, 20, "/reskill/execute_task")

    def spin(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            value = predicate()
            if value:
                return value
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def run(self, goal, on_feedback=None, timeout=120, during=None):
        # A goal sent before discovery has matched every endpoint of the server is lost: send
        # again until it is answered.
        for _ in range(6):
            sent = self.client.send_goal_async(goal, feedback_callback=on_feedback)
            try:
                self.spin(sent.done, 5, "the goal's response")
                break
            except AssertionError:
                continue
        assert sent.done() and sent.result().accepted
        if during:
            during()
        result = sent.result().get_result_async()
        self.spin(result.done, timeout, "the task's result")
        return result.result()

    def pause(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def said(self, node, text, timeout=20):
        return self.spin(lambda: next((m.msg for m in self.logs
                                       if m.name == node and text in m.msg), None),
                         timeout, f"{node} saying {text!r}")

    def stop(self):
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.ctx)
        assert self.launch.poll() is None, "reskill launch died"
        self.launch.send_signal(signal.SIGINT)
        rest, _ = self.launch.communicate(timeout=20)
        assert self.launch.returncode == 0, rest


@contextmanager
def cell(domain, work, executor, model=None):
    c = Cell(domain, work, executor, model)
    try:
        yield c
    finally:
        c.stop()


def task(strategy="open-loop", episode=0, sigma=0.0):
    return ExecuteTask.Goal(strategy=strategy, reset=True, seed=7, episode=episode, sigma=sigma)


def stamp(t):
    return t.sec + 1e-9 * t.nanosec


def held(c, seconds=1.5):
    """How far the measured TCP moves over `seconds` while nothing commands the arm (m)."""
    poses = []
    sub = c.node.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                                     poses.append, RELIABLE)
    c.spin(lambda: poses, 10, "a current pose")
    c.pause(seconds)
    c.node.destroy_subscription(sub)
    path = [(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in poses]
    return max(math.dist(path[0], p) for p in path)


def test_the_preflight_names_what_does_not_fit_the_cell(ros_domain, tmp_path):
    with cell(ros_domain, tmp_path, {"equilibrium_pose_topic": "/no_controller/pose"}) as c:
        r = c.run(task())
        assert r.status == 6 and not r.result.success  # ABORTED
        assert "pre-flight: no controller subscribes to /no_controller/pose" in r.result.message
    with cell(ros_domain, tmp_path, {"arm_id": "fr3", "gripper_namespace": "/no_gripper",
                                     "handle_pose_topic": "/no_detector/pose",
                                     "judgement_timeout": 2.0}) as c:
        r = c.run(task())
        m = r.result.message
        assert r.status == 6 and m.startswith("pre-flight: "), m
        assert "name panda_joint1, panda_joint2" in m and "not fr3_joint1..7" in m, m
        assert 'frame "panda_link0", not "fr3_link0"' in m, m
        assert "no gripper joint states on /no_gripper/joint_states" in m, m
        assert "the handle detector on /no_detector/pose has not reported" in m, m
    # Streams slower than the cell needs; a detector topic that carries another type.
    with cell(ros_domain, tmp_path, {"min_state_rate": 500.0, "min_gripper_rate": 500.0,
                                     "handle_pose_topic": "/franka/joint_states",
                                     "judgement_timeout": 2.0}) as c:
        m = c.run(task()).result.message
        # The evaluation's sim sends the arm's state at 50 Hz (arm_state_rate).
        assert "/franka/joint_states comes at 50.0 Hz of robot time, slower than 500 Hz " \
            "(min_state_rate)" in m, m
        assert "/franka_gripper/joint_states comes at" in m and "(min_gripper_rate)" in m, m
        assert "/franka/joint_states is published as sensor_msgs/msg/JointState, not " \
            "geometry_msgs/msg/PoseWithCovarianceStamped" in m, m


def test_a_dry_run_plans_the_skills_and_the_recovery_and_sends_the_arm_nothing(
        ros_domain, tmp_path):
    with cell(ros_domain, tmp_path, {"dry_run": True}, model=MODEL) as c:
        paths, sent, world, poses = [], [], [], []
        c.node.create_subscription(Path, "/reskill/planned_path", paths.append, RELIABLE)
        c.node.create_subscription(PoseStamped, EQUILIBRIUM, sent.append, RELIABLE)
        c.node.create_subscription(WorldState, "/reskill/sim/world_state", world.append, RELIABLE)
        c.node.create_subscription(PoseStamped, "/franka_robot_state_broadcaster/current_pose",
                                   poses.append, RELIABLE)
        r = c.run(task())
        assert r.status == 4 and not r.result.success, r.result.message  # SUCCEEDED
        assert list(r.result.skills) == NOMINAL, r.result.skills
        assert "dry run, nothing sent to the arm" in r.result.message, r.result.message
        c.spin(lambda: len(paths) >= 3, 10, "three paths")
        assert all(p.header.frame_id == "panda_link0" and p.poses for p in paths)
        # At sigma 0 the reach ends on the handle, and the arm did not move nor was sent a pose.
        end, handle = paths[0].poses[-1].pose.position, world[-1].state[11:14]
        assert math.dist((end.x, end.y, end.z), handle) < 0.03, (end, handle)
        assert held(c) < 0.002 and not sent
        # The arm moved off (by the peer): no precondition holds, and the dry run names the
        # recovery the graph chooses for the failure mode (over the learned and the
        # hand-engineered edges: the mode may have no trained learned one), planned from where
        # the arm is, then the nominal skills from the precondition it aims at.
        here = poses[-1].pose
        move = c.node.create_publisher(PoseStamped, EQUILIBRIUM, RELIABLE)
        target = PoseStamped(pose=here)
        target.header.frame_id = "panda_link0"
        target.pose.position.x += 0.1
        target.pose.position.z -= 0.15
        goal = (target.pose.position.x, target.pose.position.y, target.pose.position.z)

        def arrived():  # the poses sent before the sim matched the publisher are lost
            move.publish(target)
            return math.dist(goal, world[-1].state[8:11]) < 0.01
        c.spin(arrived, 20, "the arm moved off by the peer")
        c.node.destroy_publisher(move)
        c.pause(0.5)
        sent.clear()
        paths.clear()
        feedback = []
        r = c.run(ExecuteTask.Goal(strategy="learned+heuristics", reset=False),
                  lambda m: feedback.append(m.feedback))
        assert r.status == 4, r.result.message
        recovery, *then = r.result.skills
        if recovery.startswith("recovery ("):
            assert r.result.recoveries == [recovery[len("recovery "):]], r.result.recoveries
            aim = int(recovery[1:-1].split(",")[1])
        else:
            assert recovery in ("recover-to-start", "recover-to-prev"), r.result.skills
            aim = 0 if recovery == "recover-to-start" else NOMINAL.index(then[0])
        assert then == NOMINAL[aim:], r.result.skills
        m = feedback[0].failure_mode
        assert m >= 0 and feedback[0].reason.startswith(f"failure mode {m}: the "), feedback[0]
        assert "recovery" in feedback[0].reason, feedback[0].reason
        c.spin(lambda: len(paths) >= len(r.result.skills), 10, "the paths")
        start, at = paths[0].poses[0].pose.position, poses[-1].pose.position
        assert math.dist((start.x, start.y, start.z), (at.x, at.y, at.z)) < 0.02
        assert held(c) < 0.002 and not sent


def test_targets_beyond_the_limits_are_refused_and_the_arm_holds(ros_domain, tmp_path):
    for limits, needle in [({"workspace_max": [0.9, 0.9, 0.7]}, "outside the workspace box"),
                           ({"max_speed": 0.05}, "faster than max_speed 0.05 m/s")]:
        with cell(ros_domain, tmp_path, limits) as c:
            r = c.run(task())
            assert r.status == 6 and needle in r.result.message, r.result.message
            assert list(r.result.skills) == ["ReachAndGraspHandle"]
            assert held(c) < 0.01
            c.said("reskill_skill_executor", "task aborted: robot: equilibrium pose refused")


def test_a_state_stream_that_stops_holds_the_arm_and_aborts_the_goal(ros_domain, tmp_path):
    with cell(ros_domain, tmp_path, {"state_timeout": 1.0}) as c:
        feedback = []

        def pause_the_sim():
            c.spin(lambda: feedback, 30, "the first skill")
            sim = child_of(c.launch.pid, "reskill_sim")
            os.kill(sim, signal.SIGSTOP)
            c.paused = sim

        r = c.run(task(), lambda m: feedback.append(m.feedback), during=pause_the_sim)
        os.kill(c.paused, signal.SIGCONT)
        assert r.status == 6, r.result.message
        assert "no robot state" in r.result.message and "1s" in r.result.message, \
            r.result.message
        # The last equilibrium pose is the measured one: the arm holds once the sim runs on.
        assert held(c) < 0.01


def test_a_missed_grasp_is_told_and_leads_to_a_recovery(ros_domain, tmp_path):
    with cell(ros_domain, tmp_path, {}, model=MODEL) as c:
        c.said("reskill_skill_executor", "executing with the model")
        events, truth = [], []
        c.node.create_subscription(SkillEvent, "/reskill/skill_events", events.append, RELIABLE)
        c.node.create_subscription(WorldState, "/reskill/sim/world_state", truth.append,
                                   QoSProfile(depth=100000,
                                              reliability=ReliabilityPolicy.RELIABLE))
        time.sleep(1.0)
        missed = None
        for episode in range(12):
            n, k, t = len(events), len(c.logs), len(truth)  # where this goal's start
            r = c.run(task("learned", episode=episode, sigma=0.04), timeout=180)
            assert r.status == 4, r.result.message  # SUCCEEDED: a missed grasp is no error
            c.spin(lambda: any(e.kind == "task" and not e.start for e in events[n:]), 10,
                   "the task's end event")
            c.pause(1.0)  # the executor's log may come after the goal's result
            grasps = [e for e in events[n:] if e.skill == "ReachAndGraspHandle" and not e.start]
            told = [m.msg for m in c.logs[k:] if m.name == "reskill_skill_executor"
                    and "the grasp did not hold: grasped width" in m.msg]
            if told:
                # franka_gripper's verdict agrees with the fingers: after the grasp (its result
                # comes when they stop, which may be after the skill's end) the sim's fingers
                # closed on nothing, below the handle's 2 cm less epsilon.
                after = stamp(grasps[0].header.stamp)
                widths = [w.state[7] for w in truth[t:] if stamp(w.header.stamp) >= after]
                assert min(widths) < 0.01, (min(widths), told)
                missed = r
                break
        assert missed is not None, "no missed grasp in 12 episodes at sigma 4 cm"
        assert missed.result.recoveries, missed.result.skills


def test_the_gripper_is_homed_before_the_first_task(ros_domain, tmp_path):
    with cell(ros_domain, tmp_path, {}) as c:
        r = c.run(task())
        assert r.status == 4 and r.result.success, r.result.message
        c.said("reskill_skill_executor", "pre-flight passed; the gripper is homed (width 0.080 m)")
    with cell(ros_domain, tmp_path, {"home_gripper": False}) as c:
        r = c.run(task())
        assert r.status == 4 and r.result.success, r.result.message
        assert not any("homed" in m.msg for m in c.logs)


def test_launch_without_the_sim_refuses_a_cell_that_is_not_ready(ros_domain, tmp_path):
    # Nothing of a cell on this domain: launch's pre-flight names each missing piece under the
    # executor's names, then stops its nodes.
    cell_params = tmp_path / "cell.yaml"
    cell_params.write_text(yaml.safe_dump({"reskill_skill_executor": {"ros__parameters": {
        "handle_pose_topic": "/handle_detector/pose"}}}))
    p = start([str(BIN / "reskill"), "launch", "--no-sim", "--wait", "4", "--logs",
               str(tmp_path / "logs"), "--params", str(cell_params)], ros_domain,
              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out, _ = p.communicate(timeout=60)
    assert p.returncode != 0, out
    assert "pre-flight (--no-sim): the cell is not ready after 4s" in out, out
    for needle in ["no publisher of /franka/joint_states (the arm's joint states",
                   "no publisher of /franka_robot_state_broadcaster/current_pose",
                   "no publisher of /franka_gripper/joint_states",
                   "nothing subscribes to /cartesian_impedance_example_controller/"
                   "equilibrium_pose (no controller takes the equilibrium pose",
                   "no publisher of /handle_detector/pose (the handle detector)"]:
        assert needle in out, (needle, out)
    assert "/reskill/sim/" not in out
