# What `reskill launch --no-sim` changes (added after config/sim.yaml and config/nodes.yaml): the
# arm is a real one, so there is no sim episode to reset and no client of the sim's reset.
reskill_skill_executor:
  ros__parameters:
    reset_service: ""
