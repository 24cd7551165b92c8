# A tiny training profile for the tests: every stage runs, in seconds.

seed: 1
handle: lever1          # the handle trained on
sigma: 0.02             # handle-estimate noise per axis (m)

chaining:               # precondition chaining, backwards from the goal
  samples_per_skill: 40
  sample_sigma: 0.02    # noise of the prefix runs that produce each skill's start states
  start_displacement: 0.04
  holdout: 0.25
  negative_components: 4   # D- components (authors: 4)

discovery:
  strategy: early-termination   # or pessimistic
  episodes: 80
  pessimistic_sigma: 0.04
  max_skills: 10

clustering:             # failure modes: GMM over standardised features, number by BIC
  max_components: 2
  restarts: 2

recovery:
  neighbours: 3         # kNN k (paper and authors: 3)
  validation_rollouts: 3

reps:                   # episodic REPS per query (authors: 0.5 / 40 / 10, stop at 0.9)
  epsilon: 0.5
  rollouts: 6
  updates: 2
  success_stop: 0.9
  regularization: 1.0e-6

allocation:
  allocator: metareskill   # or round-robin, ucb
  budget: 3
  warmup_rounds: 1         # paper: 2
  alpha: 0.95
  window: 3                # paper 3, authors 5
  ucb_c: 0.02
  ucb_initial_pulls: 1     # authors: 4
  retire_at: 0.99

graph:
  step_cost: 1.0
  fail_cost: 10.0

evaluation:
  seeds: 1
  episodes: 4
  max_skills: 10
