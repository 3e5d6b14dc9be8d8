# Direct search over the gait parameters (Optuna), one study per target speed.
#   dogzilla-gait search --config configs/search.yaml --out runs/search
#   dogzilla-gait evaluate --gait runs/search/best_gait.json
# A trial runs one fixed parameter set for `cycles` cycles via step_params; its value is
# the env's reward (thesis eqs. 32-34), averaged over the cycles after the warm-up.
# Every key: docs/configs.md.
seed: 0                     # sampler seed; the study of speed i uses seed + i

env:                        # keyword arguments of DogzillaGaitEnv
  max_cycles: 10

search:
  sampler: cmaes            # cmaes | tpe | random
  n_trials: 80              # completed trials per study (shared by all workers)
  cycles: 4
  warmup_cycles: 1          # the step from standing into the gait is not scored
  episode_seed: 0
  ranges: {}                # empty: the env's action box; e.g. {period_s: [0.4, 1.2], ...}
  study: search             # studies are search-v0.050, search-v0.100, ...
  heartbeat_interval_s: 60  # a dead worker's trial is failed after 2 x this...
  max_retry: 3              # ...and re-queued up to this many times

eval:                       # held-out evaluation of each study's best trial
  target_speeds_mps: [0.05, 0.10, 0.15, 0.20]
  seed: 100000
  episodes: 1
  cycles: 10
