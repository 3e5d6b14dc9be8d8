# Fast gaits: a gait table for 0.05-0.30 m/s that the realism gate accepts.
#   dogzilla-gait search --config configs/fast.yaml --out runs/fast
#   dogzilla-gait bench top-speed runs/fast/best_gait.json
# Beside search.yaml: the feet move in diagonal pairs (a trot) on half an ellipse, the
# period may go down to 8 control periods (0.16 s at 20 ms), and the objective charges
# the realism gate's cost (foot slip, speed above 1.1 x the kinematic speed), so the
# search cannot buy speed with sliding feet. The half ellipse asks less peak foot speed
# of the servos than the rectangle, so more fast gaits are ones deploy can send (every
# search rejects, unsimulated, a gait whose joint step per 20 ms sample is more than the
# servos turn).
# The box (search.ranges) is the corner of the env's action box where the fast trots lie
# (short periods, duty factors below 0.75, long steps): CMA-ES starts at the box centre
# with a sixth of each range as its step, and from the whole action box's centre it stays
# on short, sliding steps.
seed: 0

env:
  max_cycles: 10
  phase_order: trot
  shape: ellipse
  action_fields: [xs_mm, xg_mm, zm_mm, beta, period_s]
  realism_weight: 5.0       # a gait at twice the slip limit loses 5 (a 0.05 m/s error: 1)
  realism_slip_mm: 4.0      # under bench top-speed's 5 mm: held-out worlds slide more
  randomize: true           # every trial meets another world (with search.vary_episode_seed)
  randomize_options:
    latency_range_s: [0.040, 0.100]   # the 40-100 ms quoted for XGO-class robots

search:
  sampler: cmaes
  n_trials: 200
  cycles: 5
  warmup_cycles: 1
  episode_seed: 0
  vary_episode_seed: true
  study: fast
  realism: "off"            # the cost above grades a gait; "reject" would score it like a fall
  ranges:                   # the fast trots' corner of the env's action box (see above)
    xs_mm: [-35.0, -5.0]
    xg_mm: [-5.0, 30.0]
    zm_mm: [8.0, 25.0]
    beta: [0.5, 0.75]
    period_s: [0.16, 0.8]

eval:
  target_speeds_mps: [0.05, 0.10, 0.15, 0.20, 0.25, 0.30]
  seed: 100000
  episodes: 2
  cycles: 10
