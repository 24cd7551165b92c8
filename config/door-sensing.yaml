# Door sensing in the sim (reskill launch --door-sensing adds this file after config/nodes.yaml):
# the estimator takes the handle and hinge angles from the sim's ground truth, as a cell with a
# hinge encoder and a handle tracker would have them, instead of tracking them from the arm and
# the handle detector. For comparison only: a Panda's cell has no such topic.
reskill_state_estimator:
  ros__parameters:
    door_state_topic: /reskill/sim/world_state
