# Added by `reskill launch --dry-run`: the executor plans each goal (the strategy's choice on the
# belief now and the nominal skills after it), publishes the paths on planned_path_topic and
# sends the arm and the gripper nothing.
reskill_skill_executor:
  ros__parameters:
    dry_run: true
