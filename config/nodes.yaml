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
    door_prior_sigma: 1.0          # spread of the handle and hinge angles without door sensing (rad)
    # Door sensing for the handle and hinge angles. The sim's ground truth stands in for a hinge
    # encoder and a handle tracker (the in-process belief uses the true angles); a real Panda
    # has neither: set "" and the angles are 0 with door_prior_sigma's spread.
    door_state_topic: /reskill/sim/world_state
    joint_states_topic: /franka/joint_states
    current_pose_topic: /franka_robot_state_broadcaster/current_pose
    gripper_joint_states_topic: /franka_gripper/joint_states
    handle_pose_topic: /reskill/perception/handle_pose
    skill_events_topic: /reskill/skill_events   # skill ends are robot actions (protocol mode)
    belief_topic: /reskill/belief

reskill_precondition_monitor:
  ros__parameters:
    model: ""                      # the model file to start with; empty: wait for /reskill/model
    model_topic: /reskill/model
    belief_topic: /reskill/belief
    symbolic_state_topic: /reskill/symbolic_state

reskill_failure_classifier:
  ros__parameters:
    model: ""                      # as the monitor's
    model_topic: /reskill/model
    symbolic_state_topic: /reskill/symbolic_state
    failure_mode_topic: /reskill/failure_mode
    classify_service: /reskill/classify_failure
