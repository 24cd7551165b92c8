# reskill_sim's parameters (ROS 2 params file: reskill_sim --params config/sim.yaml).
# Topic names default to franka_ros2's, so clients of a real Panda talk to the sim unchanged.
reskill_sim:
  ros__parameters:
    arm_id: panda                # franka_ros2's arm_id: joint and link names are {arm_id}_*
    real_time_factor: 1.0        # 1: like hardware; 0: as fast as the commander keeps up
    lockstep_period: 0.02        # at factor 0, never step this far (s) past the last stamped command
    lockstep_timeout: 1.0        # ... unless none has come for this long (wall s): then run in real time
    perception_rate: 10.0        # handle observations per second of sim time
    scene: ""                    # scene file; empty: config/scene.yaml
    handle: ""                   # handle variant; empty: the scene's default
    seed: 1                      # the first episode's seed (episode 0)
    sigma: -1.0                  # perception noise per axis (m); negative: the scene's
    joint_states_topic: /franka/joint_states
    current_pose_topic: /franka_robot_state_broadcaster/current_pose
    desired_pose_topic: /franka_robot_state_broadcaster/last_desired_pose
    equilibrium_pose_topic: /cartesian_impedance_example_controller/equilibrium_pose
    gripper_namespace: /franka_gripper
    robot_description_topic: /robot_description
    robot_state_publisher: true  # publish /joint_states (arm and fingers merged), /tf and /tf_static
                                 # as franka_bringup's joint_state_publisher and robot_state_publisher
                                 # do; false where those run. The door's frames are on /tf either way
    state_publish_rate: 30.0     # merged joint states and frames per second of sim time (franka_bringup: 30);
                                 # 0: none (no viewer)
    clock_rate: 100.0            # /clock messages per second of sim time (100: every physics step; 0: none)
    arm_state_rate: 100.0        # the arm's state streams (joint states, current and desired pose, the gripper's
                                 # joint states) and the ground truth per second of sim time (100: every step);
                                 # in lockstep also whenever the sim stops for its commander's next command
    merged_joint_states_topic: /joint_states
    tf_topic: /tf
    tf_static_topic: /tf_static
    door_markers_topic: /reskill/markers/door  # the door's solids in its frames (latched), for a viewer
    handle_pose_topic: /reskill/perception/handle_pose
    world_state_topic: /reskill/sim/world_state
    reset_service: /reskill/sim/reset
