# The node set with nothing for a viewer (benches/node_set.py --no-view): no merged joint states,
# no /tf from the sim or the estimator, no belief, precondition or failure-mode markers.
reskill_sim:
  ros__parameters:
    state_publish_rate: 0.0
reskill_state_estimator:
  ros__parameters:
    view_rate: 0.0
reskill_precondition_monitor:
  ros__parameters:
    view_rate: 0.0
reskill_failure_classifier:
  ros__parameters:
    view_rate: 0.0
