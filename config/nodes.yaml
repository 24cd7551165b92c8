# Parameters of the learning nodes (ROS 2 params file: NODE --params config/nodes.yaml).
# Topic names are absolute; the defaults are franka_ros2's and reskill's own.

reskill_state_estimator:
  ros__parameters:
    arm_id: panda                  # joint names are {arm_id}_joint1..7, the frame {arm_id}_link0
    estimator: kalman              # kalman, or protocol: the evaluation protocol's estimator
                                   # (a fresh estimate after every robot action, sigma halved)
    process_noise: 1.0e-6          # kalman: random-walk variance of the handle (m^2/s per axis)
    action_noise: 0.05             # kalman: how far a robot action may move the handle (m per axis)
    measurement_sigma: 0.0         # observation noise (m); 0: each observation's covariance
    protocol_max_observations: 256 # protocol: observations averaged at most (sigma stops halving)
    rate: 0.0                      # beliefs per second of robot time; 0: one per joint state
    reorder_window: 0.005          # how long (s) an instant's inputs are waited for once a later
                                   # joint state came: DDS may deliver topics out of publish order
    scene: ""                      # the scene's door model (file; empty: config/scene.yaml) ...
    handle: ""                     # ... and its handle (empty: the scene's default)
    # Door sensing, for a cell with a hinge encoder and a handle tracker: a WorldState topic whose
    # handle and hinge angles the belief takes. Empty (a Panda's cell): the angles are tracked
    # from the arm's kinematics while it holds the handle, the handle detector and the door's
    # behaviour. The sim's ground truth /reskill/sim/world_state can stand in for door sensing.
    door_state_topic: ""
    joint_states_topic: /franka/joint_states
    current_pose_topic: /franka_robot_state_broadcaster/current_pose
    gripper_joint_states_topic: /franka_gripper/joint_states
    handle_pose_topic: /reskill/perception/handle_pose
    skill_events_topic: /reskill/skill_events   # skill ends are robot actions (protocol mode)
    belief_topic: /reskill/belief
    tf_topic: /tf                  # the believed handle frame (believed_handle), for a viewer ...
    markers_topic: /reskill/markers/belief  # ... and its covariance ellipsoid (2 sigma) ...
    view_rate: 30.0                # ... at most this often per second of the beliefs' stamps (0: never)

reskill_precondition_monitor:
  ros__parameters:
    model: ""                      # the model file to start with; empty: wait for /reskill/model
    model_topic: /reskill/model
    belief_topic: /reskill/belief
    symbolic_state_topic: /reskill/symbolic_state
    markers_topic: /reskill/markers/preconditions  # each precondition's probability as text above the hand ...
    view_rate: 30.0                # ... at most this often per second of the beliefs' stamps (0: never)

reskill_failure_classifier:
  ros__parameters:
    model: ""                      # as the monitor's
    model_topic: /reskill/model
    symbolic_state_topic: /reskill/symbolic_state
    failure_mode_topic: /reskill/failure_mode
    classify_service: /reskill/classify_failure
    markers_topic: /reskill/markers/failure_mode  # the failure mode as text, under the monitor's ...
    view_rate: 30.0                # ... at most this often per second of the states' stamps (0: never)

reskill_skill_executor:
  ros__parameters:
    model: ""                      # as the monitor's
    scene: ""                      # scene file; empty: config/scene.yaml
    skills: ""                     # skills file; empty: config/skills.yaml
    handle: ""                     # the handle the skills are anchored on; empty: the scene's default
    arm_id: panda
    estimator: kalman              # as the state estimator's: protocol waits for 4^actions observations
    protocol_max_observations: 256 # as the state estimator's
    max_skills: 10                 # skills per task without a model (else the model's evaluation limit)
    command_lead: 0.0              # s of robot time the skills' targets may go ahead of the arm's state:
                                   # reskill_sim in lockstep applies a pose stamped ahead at its stamp;
                                   # a real arm's controller on arrival, so 0 there
    judgement_timeout: 10.0        # wall s to wait for a belief, symbolic state or failure mode
    action: /reskill/execute_task
    model_topic: /reskill/model
    belief_topic: /reskill/belief
    symbolic_state_topic: /reskill/symbolic_state
    failure_mode_topic: /reskill/failure_mode
    skill_events_topic: /reskill/skill_events
    reset_service: /reskill/sim/reset   # used by goals with reset (the sim only; empty: none)
    joint_states_topic: /franka/joint_states
    current_pose_topic: /franka_robot_state_broadcaster/current_pose
    equilibrium_pose_topic: /cartesian_impedance_example_controller/equilibrium_pose
    gripper_namespace: /franka_gripper
    handle_pose_topic: /reskill/perception/handle_pose   # the handle detector (pre-flight)
    # What the arm may be sent (refused beyond, the arm holding): the equilibrium pose's speed
    # and a box in {arm_id}_link0. The defaults are the Panda's reach above its base with speeds
    # under its Cartesian limits; set your cell's.
    max_speed: 1.0                 # m/s
    max_angular_speed: 2.5         # rad/s
    workspace_min: [-0.9, -0.9, 0.0]
    workspace_max: [0.9, 0.9, 1.4]
    state_timeout: 5.0             # wall s without robot state before the arm counts as lost
    grasp_epsilon: 0.01            # a grasp holds within the handle's thickness +- this (m)
    home_gripper: true             # franka_gripper's homing before the first task
    min_state_rate: 25.0           # Hz of robot time the pre-flight needs of joint states and pose
    min_gripper_rate: 10.0         # Hz of robot time it needs of the gripper's joint states
    dry_run: false                 # plan goals, publish their paths, send the arm nothing
    planned_path_topic: /reskill/planned_path   # the dry run's paths (nav_msgs/Path)
    markers_topic: /reskill/markers/waypoints   # each skill's path and waypoints before it runs, for a viewer

reskill_recovery_trainer:
  ros__parameters:
    model: ""                      # a model file to announce at start; empty: none
    scene: ""
    skills: ""
    ray: ""                        # a Ray cluster's head (host:port) to train on; empty: this machine
    action: /reskill/train_recoveries
    load_model_service: /reskill/load_model
    draw_graph_service: /reskill/draw_skill_graph   # a model's skill graph, SVG or DOT
    model_topic: /reskill/model
    progress_topic: /reskill/training_progress
