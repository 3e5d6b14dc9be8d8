# Quickstart: a short PPO run that produces best_gait.json (one gait per target speed).
#   dogzilla-gait train --config configs/quickstart.yaml --out runs/quickstart
#   dogzilla-gait evaluate --gait runs/quickstart/best_gait.json --target-speed 0.1
# Keys of the ppo section follow rl-baselines3-zoo's hyperparameter files; env takes
# every keyword argument of DogzillaGaitEnv. Every key: docs/configs.md.
seed: 0
torch_threads: 1            # pinned: float reductions (hence results) depend on it
eval_freq_timesteps: 4000   # held-out evaluation every N timesteps (= gait cycles)
checkpoint_freq_timesteps: 8000

env:
  target_speed_range_mps: [0.03, 0.22]   # one policy for all speeds; obs[0] is V_ref
  max_cycles: 10

ppo:
  n_timesteps: 20000
  policy: MlpPolicy
  n_envs: 2
  vec_env: workers          # one process per core collects its envs' whole rollouts with a
                            # copy of the policy: no env waits for another (train-throughput.md)
  n_steps: 256
  batch_size: 64
  gamma: 0.9                # one step is one whole gait cycle: a short horizon suffices
  gae_lambda: 0.95
  learning_rate: 1.0e-3
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 10
  max_grad_norm: 0.5
  normalize: {norm_obs: true, norm_reward: false}
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -0.5}

eval:
  target_speeds_mps: [0.05, 0.10, 0.15, 0.20]
  seed: 100000
  episodes: 1
  cycles: 10

gait_export:
  cycles: 10
  average_last: 5
