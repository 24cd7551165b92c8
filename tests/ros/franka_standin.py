"""A stand-in for franka_bringup: a Panda at a latched lever door behind franka_ros2's names
only, for `reskill launch --no-sim` tests. It shares no code with reskill's simulator: its own
kinematics (the Panda's modified DH parameters) and a kinematic door, in numpy.

- The arm tracks the equilibrium pose as franka_ros2's Cartesian impedance controller does
  with its target filter (`position_d = f * target + (1 - f) * position_d` per 1 ms cycle,
  orientation by slerp), the joints following the filtered pose by damped least squares within
  the Panda's joint velocity limits. It publishes /franka/joint_states,
  /franka_robot_state_broadcaster/current_pose and /franka_gripper/joint_states at 100 Hz.
- franka_gripper's move, grasp and homing actions: one goal at a time (a new one aborts the
  old), `current_width` feedback, the result when the fingers stop; a grasp succeeds when the
  final width is within [width - epsilon.inner, width + epsilon.outer].
- A latched lever door: fingers closed on the lever hold it, so the lever turns and the door
  swings with the hand (the latch lets go past the latch angle); a released lever springs back
  and a released door swings shut and latches.
- The handle detector: the grasp point with N(0, sigma^2) per axis and the door's orientation at
  10 Hz on /reskill/perception/handle_pose. The door's true angles, for the test's judgement
  only, on /standin/door_state (sensor_msgs/JointState: hinge, handle); /standin/reset
  (std_srvs/Trigger) shuts the door and puts the arm back at its start, fingers open.

    python tests/ros/franka_standin.py [sigma] [seed]
"""

import math
import pathlib
import sys

import numpy as np
import rclpy
import rclpy.executors
import rclpy.node
import rclpy.task
import yaml
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from franka_msgs.action import Grasp, Homing, Move

ROOT = pathlib.Path(__file__).resolve().parents[2]
ARM = "panda"
DT = 0.01
FILTER = 0.005  # the controller's target filter factor per 1 ms cycle
A = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
D = [0.333, 0, 0.316, 0, 0.384, 0, 0]
ALPHA = [0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2]
LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
SPEED = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
MAX_WIDTH = 0.08


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def frame(r, p):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = r, p
    return t


def forward(q):
    """The joint frames 1..7 and the TCP (flange 0.107 m, hand yaw -pi/4, TCP 0.1034 m)."""
    t, frames = np.eye(4), []
    for i in range(7):
        t = t @ frame(rot_x(ALPHA[i]), [A[i], 0, 0]) @ frame(rot_z(q[i]), [0, 0, D[i]])
        frames.append(t)
    tcp = t @ frame(rot_z(-math.pi / 4), [0, 0, 0.107]) @ frame(np.eye(3), [0, 0, 0.1034])
    return frames, tcp


def rotation_vector(r):
    """The axis-angle vector of rotation matrix `r`."""
    angle = math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2)))
    if angle < 1e-9:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    n = np.linalg.norm(axis)
    if n < 1e-9:  # angle near pi
        w, v = np.linalg.eigh((r + r.T) / 2)
        return v[:, np.argmax(w)] * angle
    return axis / n * angle


def quaternion(r):
    """(x, y, z, w) of rotation matrix `r`."""
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return np.array([x, y, z, w])


def matrix(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def slerp(a, b, s):
    if np.dot(a, b) < 0:
        b = -b
    d = min(1.0, float(np.dot(a, b)))
    theta = math.acos(d)
    if theta < 1e-9:
        return b
    return (math.sin((1 - s) * theta) * a + math.sin(s * theta) * b) / math.sin(theta)


class Door:
    """The latched lever door in its frame F (x along the door, y up, z into it; the origin where
    the handle axis meets the door), from config/scene.yaml's door and lever1."""

    def __init__(self, scene):
        d, h = scene["door"], next(v for v in scene["handles"] if v["name"] == "lever1")
        self.rotation = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)
        self.origin = np.array(scene["placement"]["handle_position"], dtype=float)
        self.hinge_x = -d["hub_from_hinge"]
        self.latch, self.hinge_limit, self.handle_limit = (d["latch_angle"], d["hinge_limit"],
                                                           d["handle_limit"])
        self.closing = d["hinge_damping"] / d["hinge_spring"]
        self.length, self.thickness, self.depth = h["length"], h["thickness"], h["depth"]
        self.grasp = np.array([-h["grasp_offset"], 0.0, -h["standoff"]])
        self.hinge = self.turn = 0.0
        self.latched = True

    def to_door(self, p):
        return self.rotation.T @ (p - self.origin)

    def on_handle(self, p, hinge=None, turn=None):
        """World point `p` in the handle's frame (the hub, F's axes at rest)."""
        hinge, turn = self.hinge if hinge is None else hinge, self.turn if turn is None else turn
        axis = np.array([self.hinge_x, 0, 0])
        f = axis + rot_y(-hinge) @ (self.to_door(p) - axis)
        return rot_z(-turn) @ f

    def world(self, on_handle):
        axis = np.array([self.hinge_x, 0, 0])
        f = axis + rot_y(self.hinge) @ (rot_z(self.turn) @ on_handle - axis)
        return self.origin + self.rotation @ f

    def between_fingers(self, tcp):
        """Whether the lever is between the open fingers at `tcp`: they close on it from above
        and below (the open hand's 8 cm less the lever's thickness), across it the pads reach
        1 cm either side of its depth."""
        x, y, z = self.on_handle(tcp)
        return -self.length <= x <= -0.01 and abs(y) < (MAX_WIDTH - self.thickness) / 2 and \
            abs(z - self.grasp[2]) < self.depth / 2 + 0.01

    def follow(self, tcp, held):
        """The lever and the door moved by the hand holding `held` (a point in the handle's
        frame); False when the hand has pulled off it."""
        p = self.to_door(tcp)
        if not self.latched:
            rest = np.array([0, 0, 0]) + rot_z(self.turn) @ held - [self.hinge_x, 0, 0]
            to = p - [self.hinge_x, 0, 0]
            h = math.atan2(-to[2], to[0]) - math.atan2(-rest[2], rest[0])
            self.hinge = min(max(h, 0.0), self.hinge_limit)
        f = rot_y(-self.hinge) @ (p - [self.hinge_x, 0, 0]) + [self.hinge_x, 0, 0]
        t = math.atan2(f[1], f[0]) - math.atan2(held[1], held[0])
        t = (t + math.pi) % (2 * math.pi) - math.pi
        self.turn = min(max(t, 0.0), self.handle_limit)
        if self.turn >= self.latch:
            self.latched = False
        return np.linalg.norm(self.world(held) - tcp) < 0.03

    def release(self, dt):
        self.turn *= math.exp(-dt / 0.05)
        if not self.latched:
            self.hinge *= math.exp(-dt / self.closing)
            if self.hinge < 0.005 and self.turn < self.latch:
                self.hinge, self.latched = 0.0, True


class Gripper:
    """The fingers (width, m) and the goal they work on."""

    def __init__(self):
        self.width, self.goal, self.target, self.speed = MAX_WIDTH, None, MAX_WIDTH, 0.1
        self.still = 0.0

    def start(self, kind, handle, target, speed, epsilon=None):
        ended = self.goal
        self.goal = (kind, handle, epsilon)
        self.target, self.speed, self.still = target, speed, 0.0
        return ended

    def step(self, dt, stop_at):
        """Moves the fingers; the goal that ended once they stopped for 50 ms."""
        before = self.width
        step = self.speed * dt
        goal = self.target if stop_at is None else max(self.target, stop_at)
        self.width += max(-step, min(step, goal - self.width))
        self.still = self.still + dt if abs(self.width - before) < 1e-6 else 0.0
        if self.goal is not None and self.still >= 0.05:
            ended, self.goal = self.goal, None
            return ended
        return None


class Standin(rclpy.node.Node):
    def __init__(self, sigma, seed):
        super().__init__("franka_standin")
        scene = yaml.safe_load((ROOT / "config" / "scene.yaml").read_text())
        self.scene = scene
        self.reset(None, None)
        self.sigma, self.rng = sigma, np.random.default_rng(seed)
        self.ticks = 0
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.joints = self.create_publisher(JointState, "/franka/joint_states", qos)
        self.pose = self.create_publisher(
            PoseStamped, "/franka_robot_state_broadcaster/current_pose", qos)
        self.finger_states = self.create_publisher(JointState, "/franka_gripper/joint_states", qos)
        self.detector = self.create_publisher(
            PoseWithCovarianceStamped, "/reskill/perception/handle_pose", qos)
        self.truth = self.create_publisher(JointState, "/standin/door_state", qos)
        self.create_subscription(
            PoseStamped, "/cartesian_impedance_example_controller/equilibrium_pose",
            self.on_equilibrium, qos)
        for kind, ty in [("move", Move), ("grasp", Grasp), ("homing", Homing)]:
            ActionServer(self, ty, f"/franka_gripper/{kind}", self.executor_for(kind),
                         goal_callback=self.check_goal,
                         cancel_callback=lambda _: CancelResponse.REJECT)
        self.create_service(Trigger, "/standin/reset", self.reset)
        self.create_timer(DT, self.tick)

    def reset(self, _, response):
        self.door = Door(self.scene)
        self.q = np.array(self.scene["start_joints"], dtype=float)
        _, tcp = forward(self.q)
        self.target = self.desired = (tcp[:3, 3].copy(), quaternion(tcp[:3, :3]))
        self.fingers, self.held, self.held_on = Gripper(), None, False
        self.last_tick = self.get_clock().now().nanoseconds * 1e-9
        if response is not None:
            response.success = True
        return response

    def on_equilibrium(self, m):
        p, o = m.pose.position, m.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w])
        if m.header.frame_id != f"{ARM}_link0" or not np.isfinite(q).all() or \
                abs(np.linalg.norm(q) - 1) > 1e-3:
            self.get_logger().warn(f"equilibrium pose refused: {m}")
            return
        self.target = (np.array([p.x, p.y, p.z]), q)

    def check_goal(self, goal):
        width = getattr(goal, "width", MAX_WIDTH)
        return GoalResponse.ACCEPT if 0 <= width <= MAX_WIDTH else GoalResponse.REJECT

    def executor_for(self, kind):
        async def execute(handle):
            future = rclpy.task.Future()
            g = handle.request
            if kind == "homing":
                target, speed, eps = MAX_WIDTH, 0.1, None
            elif kind == "move":
                target, speed, eps = g.width, g.speed, None
            else:  # fingers close until they hold what is between them
                target, speed, eps = 0.0, g.speed, (g.width, g.epsilon.inner, g.epsilon.outer)
            ended = self.fingers.start(kind, (handle, future), target, speed, eps)
            if ended is not None:
                ended[1][1].set_result((False, "preempted by a new gripper goal"))
            if kind == "grasp" and self.held is None:
                self.held_on = self.door.between_fingers(self.tcp())
            else:
                self.held_on = False
            if kind != "grasp":
                self.held = None
            success, error = await future
            (handle.succeed if success else handle.abort)()
            result = {"move": Move, "grasp": Grasp, "homing": Homing}[kind].Result()
            result.success, result.error = success, error
            return result
        return execute

    def tcp(self):
        return forward(self.q)[1][:3, 3]

    def tick(self):
        # Time passes as the clock says, however late the timer fires: the controller's target
        # filter runs once per 1 ms cycle.
        now = self.get_clock().now().nanoseconds * 1e-9
        dt, self.last_tick = min(max(now - self.last_tick, 0.0), 0.05), now
        s = 1 - (1 - FILTER) ** (dt / 0.001)
        p, o = self.desired
        self.desired = (p + s * (self.target[0] - p), slerp(o, self.target[1], s))
        # The joints follow the filtered pose (damped least squares, joint speed limits).
        frames, tcp = forward(self.q)
        err = np.concatenate([self.desired[0] - tcp[:3, 3],
                              rotation_vector(matrix(self.desired[1]) @ tcp[:3, :3].T)])
        jac = np.zeros((6, 7))
        for i, f in enumerate(frames):
            z = f[:3, 2]
            jac[:3, i], jac[3:, i] = np.cross(z, tcp[:3, 3] - f[:3, 3]), z
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 0.01 * np.eye(6), err * 0.8)
        self.q = np.clip(self.q + np.clip(dq, -SPEED * dt, SPEED * dt), LOWER, UPPER)
        tcp = self.tcp()
        # The door moves with the hand that holds its lever.
        if self.held is not None and not self.door.follow(tcp, self.held):
            self.held = None
        if self.held is None:
            self.door.release(dt)
        grasping = self.fingers.goal is not None and self.fingers.goal[0] == "grasp"
        stop_at = self.door.thickness if (self.held is not None or
                                           (grasping and self.held_on)) else None
        ended = self.fingers.step(dt, stop_at)
        if grasping and self.held is None and self.held_on and \
                abs(self.fingers.width - self.door.thickness) < 1e-6:
            self.held = self.door.on_handle(tcp)
        if ended is not None:
            kind, (_, future), eps = ended
            w = self.fingers.width
            if kind == "grasp":
                width, inner, outer = eps
                ok = width - inner <= w <= width + outer
                why = "" if ok else f"grasped width {w:.4f} m is not {width} m (-{inner}/+{outer})"
            else:
                ok = abs(w - self.fingers.target) < 0.002
                why = "" if ok else f"fingers stopped at {w:.4f} m, short of {self.fingers.target} m"
            future.set_result((ok, why))
        self.publish(tcp)

    def publish(self, tcp):
        stamp = self.get_clock().now().to_msg()
        names = [f"{ARM}_joint{i}" for i in range(1, 8)]
        joints = JointState(name=names, position=list(self.q))
        joints.header.stamp = stamp
        self.joints.publish(joints)
        m = PoseStamped()
        m.header.stamp, m.header.frame_id = stamp, f"{ARM}_link0"
        _, t = forward(self.q)
        x, y, z, w = quaternion(t[:3, :3])
        m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, tcp)
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = x, y, z
        m.pose.orientation.w = w
        self.pose.publish(m)
        fingers = JointState(name=[f"{ARM}_finger_joint1", f"{ARM}_finger_joint2"],
                             position=[self.fingers.width / 2] * 2)
        fingers.header.stamp = stamp
        self.finger_states.publish(fingers)
        truth = JointState(name=["door_hinge", "door_handle"],
                           position=[self.door.hinge, self.door.turn])
        truth.header.stamp = stamp
        self.truth.publish(truth)
        self.ticks += 1
        if self.ticks % 10 == 0:
            d = PoseWithCovarianceStamped()
            d.header.stamp, d.header.frame_id = stamp, f"{ARM}_link0"
            seen = self.door.world(self.door.grasp) + self.rng.normal(0, self.sigma, 3)
            d.pose.pose.position.x, d.pose.pose.position.y, d.pose.pose.position.z = \
                map(float, seen)
            r = self.door.rotation @ rot_y(self.door.hinge)
            x, y, z, w = quaternion(r)
            o = d.pose.pose.orientation
            o.x, o.y, o.z, o.w = x, y, z, w
            cov = np.zeros(36)
            cov[0] = cov[7] = cov[14] = self.sigma ** 2
            d.pose.covariance = list(cov)
            self.detector.publish(d)


def main():
    sigma = float(sys.argv[1]) if len(sys.argv) > 1 else 0.0
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    rclpy.init()
    node = Standin(sigma, seed)
    print("franka stand-in up", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


if __name__ == "__main__":
    main()
