# Residual PPO for the robustness bench: configs/residual.yaml with wider residuals (a
# foot may step 20 mm forward or back to catch a push), a heavier tilt term and five
# times the training.
#   dogzilla-gait train --config configs/residual_long.yaml --out runs/residual-long
#   dogzilla-gait bench robustness --residual-config configs/residual_long.yaml
seed: 0
torch_threads: 1
eval_freq_timesteps: 50000
checkpoint_freq_timesteps: 50000

env:
  id: DogzillaResidual-v0
  gait_file: configs/gaits/fast.json
  target_speed_range_mps: [0.05, 0.20]
  max_duration_s: 6.0
  obs_latency_ticks: 1
  residual_mm: [20.0, 10.0, 15.0]
  tilt_weight: 5.0
  randomize: true
  disturb: true

ppo:
  n_timesteps: 300000
  policy: MlpPolicy
  n_envs: 2
  vec_env: subproc
  n_steps: 2048
  batch_size: 256
  gamma: 0.99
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
