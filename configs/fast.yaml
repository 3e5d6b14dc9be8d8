# Fast gaits: a gait table 0.05-0.30 m/s that the realism gate accepts (6 min 41 s wall
# on 2 cores shared with other jobs, load average 5).
#   dogzilla-gait search --config configs/fast.yaml --out runs/fast
#   dogzilla-gait bench top-speed runs/fast/best_gait.json
# Compared with search.yaml: the period is searched down to 8 control periods (0.16 s at
# 20 ms), the feet move in diagonal pairs (a trot) on half an ellipse, and the objective
# charges the realism gate's cost (foot slip above 4 mm per stance, speed above 1.1 x the
# kinematic speed) so the search does not buy speed with sliding feet. Every search
# rejects, before simulating it, a gait whose joint step at the 20 ms deploy sample
# period is more than the servos turn (12 deg); the ellipse asks for pi/8 of the
# rectangle's peak foot speed, so more fast gaits are ones deploy can send.
# The box (search.ranges) is the fast trots' corner of the env's action box. CMA-ES
# starts at the box centre with a sixth of each range as its step; from the action box's
# centre (T 0.68 s, beta 0.70) 120 trials per speed ended at 0.25 and 0.30 m/s on 9 mm
# steps that walked 0.222 and 0.216 m/s in bench top-speed and slid 5.4 and 8.7 mm, while
# the trots that track 0.25-0.30 m/s have T 0.25-0.36 s, beta 0.52-0.62 and a 14-17 mm
# step. The objective charges slip above 4 mm, a millimetre inside the 5 mm bench
# top-speed judges: a trial meets one world, and with 5 mm here a search of the 0.25 and
# 0.30 m/s targets alone gave a 0.25 m/s row that slid 5.2 mm in held-out worlds.
seed: 0

env:
  max_cycles: 10
  phase_order: trot
  shape: ellipse
  action_fields: [xs_mm, xg_mm, zm_mm, beta, period_s]
  realism_weight: 5.0       # a gait at twice the slip limit loses 5 (a 0.05 m/s error: 1)
  realism_slip_mm: 4.0      # headroom below the bench's 5 mm (see above)
  randomize: true           # every trial meets another world (vary_episode_seed)...
  randomize_options:
    latency_range_s: [0.040, 0.100]

search:
  sampler: cmaes
  n_trials: 200
  cycles: 5
  warmup_cycles: 1
  episode_seed: 0
  vary_episode_seed: true
  study: fast
  realism: "off"            # "reject" scores any gait past a limit like a fall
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
