# PPO hyperparameter tuning on short runs (Optuna), after rl-baselines3-zoo's tuning.
#   dogzilla-gait tune --config configs/tune.yaml --out runs/tune
# Several workers (any machines) join one study through a shared storage:
#   dogzilla-gait tune --config configs/tune.yaml --storage postgresql://USER@HOST/DB --study tune-1
# Each trial trains base_config for tune.n_timesteps with drawn hyperparameters and is
# scored by the run's best held-out evaluation score (mean reward per cycle over the
# eval speeds). The best set is written as a complete train config: OUT/best_ppo.yaml.
# Every key: docs/configs.md.
seed: 0
base_config: configs/quickstart.yaml
base_overrides:             # short runs: evaluate once at the end, on fewer cycles
  - eval_freq_timesteps=1000000
  - checkpoint_freq_timesteps=1000000
  - eval.cycles=6

tune:
  sampler: tpe              # tpe | random | cmaes (cmaes: continuous ranges only)
  n_trials: 20              # completed trials of the study (all workers together)
  n_timesteps: 4000         # gait cycles per trial: short runs, so many trials fit
  study: tune
  heartbeat_interval_s: 60  # a dead worker's trial is failed after 2 x this...
  max_retry: 3              # ...and re-queued up to this many times
  space:
    learning_rate: {low: 1.0e-4, high: 3.0e-3, log: true}
    n_steps: {choices: [64, 128, 256]}
    gamma: {low: 0.8, high: 0.99}
    ent_coef: {low: 1.0e-6, high: 1.0e-2, log: true}
    clip_range: {low: 0.1, high: 0.3}
    net_arch: {choices: ["32,32", "64,64"]}
