# What the evaluation through the nodes changes (reskill launch --evaluate adds this file after
# config/sim.yaml and config/nodes.yaml): the sim in lockstep with the executor, so episodes run
# as fast as the nodes keep up, perception at 100 Hz, and the evaluation protocol's estimator
# (a fresh estimate after every robot action with half the sigma), in the estimator and in the
# executor, which waits for the 4^actions observations that estimate averages. /clock goes at
# 1 Hz of sim time (about 50 Hz of wall time in lockstep): no node decides by it, and each of the
# set's nodes receives it. The arm's state streams go once per control period (50 Hz), the rate
# the executor commands at. The executor sends a skill's targets up to command_lead ahead of the
# arm's state, which the lockstep sim keeps until their stamps: the episodes run about twice as
# fast, along the same paths (README, commands sent ahead in lockstep). A real arm needs 0.
reskill_sim:
  ros__parameters:
    real_time_factor: 0.0
    perception_rate: 100.0
    clock_rate: 1.0
    arm_state_rate: 50.0

reskill_state_estimator:
  ros__parameters:
    estimator: protocol

reskill_skill_executor:
  ros__parameters:
    estimator: protocol
    command_lead: 0.5
