# The Pareto front of the gait space: measured speed (max), cost of transport (min) and
# minimum stability margin (max), one multi-objective Optuna study (NSGA-II).
#   dogzilla-gait pareto --config configs/pareto.yaml --out runs/pareto \
#       --reference configs/gaits/fast.json
# A trial runs one fixed gait for `cycles` cycles through the evaluator (nominal world);
# a gait that falls, fails the realism gate (foot slip above 5 mm per stance, speed above
# 1.1 x the kinematic speed, a MuJoCo warning) or makes no progress is a failed trial,
# never on the front. The thesis gait (configs/gaits/thesis.json) and every --reference
# gait file are evaluated the same way and placed on the front. The phase order and the
# swing shape (the thesis' rectangle, the fast table's half ellipse) are searched too.
seed: 0

env:
  max_cycles: 10
  action_fields: [xs_mm, xg_mm, zm_mm, beta, period_s]   # period down to 8 x 20 ms

pareto:
  sampler: nsga2            # nsga2 | tpe (both Optuna's multi-objective samplers)
  population_size: 32
  n_trials: 400             # completed (scored) trials; excluded ones come on top
  cycles: 4
  warmup_cycles: 1          # the step from standing into the gait is not scored
  episode_seed: 0
  target_speed_mps: 0.15    # V_ref of the rollouts: changes only the reported speed error
  ranges: {}                # empty: the env's action box
  phase_orders: [walk, trot]
  shapes: [rectangle, ellipse]   # the thesis' swing and the half ellipse of the fast table
  study: pareto
