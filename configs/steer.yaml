# Steering search: a gait row per (vx, vy, wz) command, into a steering table (schema v2).
#   dogzilla-gait search --config configs/steer.yaml --out runs/steer
# Every node of steer.grid gets a CMA-ES study on DogzillaSteer-v0 (a trial holds one row
# for `cycles` cycles; its value is the env's mean reward: the tracking error of vx, vy and
# wz, each over its half-range, plus the thesis' stability term, eqs. 32-34). The mirror
# (vy, wz) -> (-vy, -wz) halves the work; nodes go to `workers` processes in waves from the
# middle outwards, each warm-started at a solved neighbour's best row. A node no row walks
# inside LEG_LIMIT and the servo speed is written unreachable, with the reason.
# The half ellipse asks less peak foot speed of the servos than the rectangle (see
# configs/fast.yaml), so more of the grid is a gait deploy can send. Keys: docs/steering.md.
seed: 0

env:                        # keyword arguments of DogzillaSteerEnv
  command_vx_range_mps: [-0.15, 0.30]
  command_vy_range_mps: [-0.10, 0.10]
  command_wz_range_radps: [-1.5, 1.5]
  phase_order: trot
  shape: ellipse
  # One timing for the whole table: deploy changes rows at cycle boundaries, and rows of
  # one period and duty factor meet there with feet close together (rows of their own
  # timing jump further than the servos follow, so deploy would refuse the change).
  period_s: 0.3
  beta: 0.6
  action_fields: [zm_mm, gain_vx, gain_vy, gain_wz]
  realism_weight: 2.0       # a turn or a stride bought by sliding costs (graded, not rejected)

steer:
  grid:
    vx_mps: [-0.15, 0.0, 0.1, 0.2, 0.3]
    vy_mps: [-0.1, 0.0, 0.1]
    wz_radps: [-1.5, -0.75, 0.0, 0.75, 1.5]
  n_trials: 200             # trials per searched node (40 of the 75 with the mirror)
  sigma0: 0.3               # CMA-ES step in the normalised [-1, 1] box
  cycles: 10                # 3 s: a yaw that builds up over seconds shows
  warmup_cycles: 1          # the step from standing into the gait is not scored
  episode_seed: 0
  workers: 2                # processes; a wave of nodes at a time
  realism: "off"            # "reject" would score a gate failure like a fall
  feasibility_steps: 9      # periods x duty factors tried to decide a node is unreachable
