# Command policy: one PPO policy for every body twist (vx, vy, wz) of the steering box,
# acting every half gait cycle (0.15 s of the steering gaits' 0.3 s trot) on each leg's
# stroke correction and the step height, on what the robot's wire gives (IMU roll, pitch,
# yaw; the phase; its last action; the latency). Randomised and disturbed worlds.
#   dogzilla-gait train --config configs/commands.yaml --out runs/commands
#   dogzilla-gait export runs/commands --policy policy.npz
# env takes env.id and every keyword argument of DogzillaCommandEnv; the ppo section
# follows rl-baselines3-zoo's hyperparameter files. Every key: docs/configs.md.
seed: 0
torch_threads: 1
eval_freq_timesteps: 20000    # held-out evaluation every N timesteps (= half cycles)
checkpoint_freq_timesteps: 20000

env:
  id: DogzillaCommand-v0
  command_vx_range_mps: [-0.15, 0.30]
  command_vy_range_mps: [-0.10, 0.10]
  command_wz_range_radps: [-1.5, 1.5]
  max_half_cycles: 20                    # 3 s
  command_every_half_cycles: 10          # a new command at 1.5 s: changes are trained on
  randomize: true                        # friction, masses, servo gains, latency
  disturbances:                          # and a disturbed world per episode (defaults,
    rough_bump_mm: [5.0, 15.0]           # plus rough floors in half of them)
    rough_probability: 0.5

ppo:
  n_timesteps: 200000         # about 13 min on 2 cores
  policy: MlpPolicy
  n_envs: 4                   # 2 envs on each of 2 workers, each collecting its envs'
  vec_env: workers            # whole rollouts with a copy of the policy: no env waits for
  n_steps: 512                # another (docs/results/train-throughput.md); 2048 half cycles
  batch_size: 256
  gamma: 0.95                 # 6.7 steps per second: a horizon of about 3 s
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 5
  max_grad_norm: 0.5
  normalize: {norm_obs: true, norm_reward: true}
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0}

eval:
  target_speeds_mps: [0.10]   # the command env has no target speed: one row of
  seed: 100000                # `episodes` held-out commands (one per seed)
  episodes: 8
