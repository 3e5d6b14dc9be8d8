# Residual PPO for one disturbance: walking uphill (4-8 deg) with a payload (0-150 g at a
# camera-mount offset) at 0.25 m/s, where the open-loop fast table slows down; tilt is
# weighed 5x the default. The policy the closed-loop tests deploy through
# `emulate --pty --sim --slope-deg 6 --payload-g 150`.
#   dogzilla-gait train --config configs/residual-uphill.yaml --out runs/residual-uphill
#   dogzilla-gait export runs/residual-uphill --policy policy-uphill.npz
seed: 0
torch_threads: 1
eval_freq_timesteps: 30000
checkpoint_freq_timesteps: 30000

env:
  id: DogzillaResidual-v0
  gait_file: configs/gaits/fast.json
  target_speed_mps: 0.25                 # the fast table's row the servos follow at 20 ms
  max_duration_s: 4.0
  obs_latency_ticks: 1                   # what deploy's reads give: one tick late
  tilt_weight: 5.0
  randomize: false
  disturb: true
  disturbances:
    slope_pitch_deg: [4.0, 8.0]
    slope_roll_deg: [0.0, 0.0]
    push_impulse_ns: [0.0, 0.0]
    payload_kg: [0.0, 0.150]
    payload_offset_x_mm: [30.0, 30.0]
    payload_offset_y_mm: [0.0, 0.0]
    payload_offset_z_mm: [50.0, 50.0]
    floor_friction: [1.0, 1.0]
    battery_sag: [0.0, 0.0]
    latency_s: [0.0, 0.040]              # the emulator's wire: a few ms

ppo:
  n_timesteps: 150000
  policy: MlpPolicy
  n_envs: 2
  vec_env: subproc
  n_steps: 1024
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
  target_speeds_mps: [0.25]
  seed: 100000
  episodes: 1
