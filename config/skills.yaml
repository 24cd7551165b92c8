# Nominal skills. Each waypoint is [x, y, z, rx, ry, rz, gripper]: a TCP pose in the estimated
# handle frame (origin at the handle's grasp point; x along the door toward its free edge, y up,
# z into the door; rotation as an axis-angle vector) and the gripper (0 open, 1 closed).
# The grasp sits 1 cm deeper than the lever's centre line, for margin. The rotation and pull waypoints follow circles about the nominal handle axis (0.08 m from the
# grasp point) and the nominal hinge (0.44 m beyond it, 0.06 m behind the lever).

timing:
  move_time: 0.8      # s to move to a waypoint
  settle_time: 0.2    # s held at a waypoint
  gripper_time: 0.5   # s for the gripper to open or close

skills:
  - name: ReachAndGraspHandle
    waypoints:
      - [0, 0, -0.1, 0, 0, 0, 0]
      - [0, 0, 0.01, 0, 0, 0, 0]
      - [0, 0, 0.01, 0, 0, 0, 1]
  - name: RotateHandle
    waypoints:
      - [0.008, -0.0348, 0.01, 0, 0, 0.45, 1]
      - [0.0303, -0.0627, 0.01, 0, 0, 0.9, 1]
  - name: PullHandle
    waypoints:
      - [0.0169, -0.0627, -0.0476, 0.0675, 0.1397, 0.8983, 1]
      - [-0.0049, -0.0627, -0.1027, 0.135, 0.2794, 0.8931, 1]
      - [-0.0347, -0.0627, -0.1538, 0.2024, 0.419, 0.8843, 1]
