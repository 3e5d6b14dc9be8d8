# Residual quickstart: PPO learns foot residuals (and a phase rate) every 20 ms control
# tick on top of a tuned gait, in disturbed worlds (slopes, pushes, payloads, floors,
# battery sag, latency).
#   dogzilla-gait train --config configs/residual.yaml --out runs/residual
#   dogzilla-gait export runs/residual --policy policy.npz
# env takes env.id and every keyword argument of DogzillaResidualEnv; the ppo section
# follows rl-baselines3-zoo's hyperparameter files. Every key: docs/configs.md.
seed: 0
torch_threads: 1
eval_freq_timesteps: 20000    # held-out evaluation every N timesteps (= control ticks)
checkpoint_freq_timesteps: 20000

env:
  id: DogzillaResidual-v0
  gait_file: configs/gaits/fast.json     # the trajectory generator: one row per speed
  target_speed_range_mps: [0.05, 0.20]
  max_duration_s: 4.0
  obs_latency_ticks: 1
  randomize: true                        # friction, masses, servo gains
  disturb: true                          # and a disturbed world per episode (defaults)

ppo:
  n_timesteps: 60000
  policy: MlpPolicy
  n_envs: 2
  vec_env: subproc
  n_steps: 1024
  batch_size: 256
  gamma: 0.99                 # 50 ticks per second: a horizon of about 2 s
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 5
  max_grad_norm: 0.5
  normalize: {norm_obs: true, norm_reward: false}
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0}

eval:
  target_speeds_mps: [0.05, 0.10, 0.15, 0.20]
  seed: 100000
  episodes: 1
