# The `paper` training profile: the paper's sizes (150 REPS queries of 40 x 10 rollouts; 5 seeds x
# 200 evaluation episodes). Differences between the paper and the
# authors' code are noted where they are choices here.

seed: 1
handle: lever1          # the handle trained on
sigma: 0.02             # handle-estimate noise per axis (m)

chaining:               # precondition chaining, backwards from the goal
  samples_per_skill: 400
  sample_sigma: 0.02    # noise of the prefix runs that produce each skill's start states
  start_displacement: 0.04
  holdout: 0.25
  negative_components: 4   # D- components (authors: 4)

discovery:
  strategy: early-termination   # or pessimistic
  episodes: 2000
  pessimistic_sigma: 0.04
  max_skills: 10

clustering:             # failure modes: GMM over standardised features, number by BIC
  max_components: 8
  restarts: 8

recovery:
  neighbours: 3         # kNN k (paper and authors: 3)
  validation_rollouts: 20
  residuals: true       # kNN over each solution's residual from its state's template (false:
                        # the paper's kNN over the parameters themselves; README, Learning)

reps:                   # episodic REPS per query (authors: 0.5 / 40 / 10, stop at 0.9)
  epsilon: 0.5
  rollouts: 40
  updates: 10
  success_stop: 0.9
  regularization: 1.0e-6

allocation:
  allocator: metareskill   # or round-robin, ucb
  budget: 150              # REPS queries
  warmup_rounds: 2         # paper: 2
  alpha: 0.95
  window: 3                # paper 3, authors 5
  ucb_c: 0.02
  ucb_initial_pulls: 4     # authors: 4
  retire_at: 0.99

graph:
  step_cost: 1.0
  fail_cost: 100.0         # authors: 10; 100 puts success first: a failure is worth 100 skills
  heuristic_edges: false   # true: the allocator plans over the hand-engineered edges too

evaluation:
  seeds: 5
  episodes: 200
  max_skills: 10
