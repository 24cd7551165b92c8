# The simulated scene: a Panda in front of a latched door with a lever handle.
# Units: metres, radians, seconds, kilograms, newtons.

physics:
  dt: 0.010                 # physics step (s)
  solver_iterations: 4
  contact_frequency: 120.0  # contact stiffness (Hz): keeps the finger pads from sinking in

controller:
  # Joint motors track the IK's joint targets; torques are clipped at the Panda's limits.
  stiffness: [600.0, 600.0, 500.0, 500.0, 150.0, 150.0, 50.0]   # N m / rad
  damping: [40.0, 40.0, 30.0, 30.0, 8.0, 8.0, 3.0]              # N m s / rad
  ik_damping: 0.02
  ik_max_step: 0.02
  max_joint_lag: 0.15       # rad: bounds the push when something blocks the arm

gripper:
  grasp_force: 30.0
  move_force: 40.0
  speed: 0.1
  friction: 1.0
  empty_width: 0.004        # a closed gripper narrower than this holds nothing

# Arm configuration at the start of an episode: the gripper level, pointing at the door.
start_joints: [0.10, -1.02, -0.20, -2.41, 0.01, 2.97, -0.96]

door:
  width: 0.50
  height: 0.90
  thickness: 0.04
  mass: 4.0
  hub_from_hinge: 0.44      # handle axis to hinge axis
  hub_height: 0.45          # handle axis above the bottom of the door
  hinge_damping: 4.0
  hinge_spring: 10.0        # door closer
  hinge_limit: 1.2
  handle_spring: 1.0
  handle_preload: 0.3
  handle_friction: 0.1
  handle_surface_friction: 0.6
  handle_limit: 1.2
  latch_angle: 0.6          # the latch lets go once the handle is turned this far
  success_angle: 0.3        # the task: open the door at least this far

placement:
  # Where the handle axis meets the door surface, in the robot base frame, and the ranges of
  # the uniform random offsets applied per episode.
  handle_position: [0.61, 0.0, 0.80]
  position_range: [0.03, 0.05, 0.03]
  yaw_range: 0.08

default_handle: lever1
handles:
  - {name: lever1, kind: lever, length: 0.12, thickness: 0.020, depth: 0.020, standoff: 0.060, height: 0.00, grasp_offset: 0.080, mass: 0.3}
  - {name: lever2, kind: lever, length: 0.10, thickness: 0.025, depth: 0.020, standoff: 0.060, height: 0.02, grasp_offset: 0.070, mass: 0.3}
  - {name: lever3, kind: lever, length: 0.14, thickness: 0.015, depth: 0.020, standoff: 0.065, height: -0.02, grasp_offset: 0.090, mass: 0.3}
  - {name: lever4, kind: lever, length: 0.11, thickness: 0.030, depth: 0.025, standoff: 0.055, height: 0.00, grasp_offset: 0.075, mass: 0.4}
  - {name: lever5, kind: lever, length: 0.13, thickness: 0.018, depth: 0.018, standoff: 0.070, height: 0.03, grasp_offset: 0.085, mass: 0.3}
  - {name: knob, kind: knob, length: 0.030, thickness: 0.060, depth: 0.060, standoff: 0.060, height: 0.00, grasp_offset: 0.0, mass: 0.3}

perception:
  sigma: 0.02               # handle position estimate noise per axis (m)
