# Fast gaits: a gait table 0.05-0.30 m/s that the realism gate accepts (about 10 min on
# 2 cores).
#   dogzilla-gait search --config configs/fast.yaml --out runs/fast
#   dogzilla-gait bench top-speed runs/fast/best_gait.json
# Compared with search.yaml: the period is searched down to 8 control periods (0.16 s at
# 20 ms), the feet move in diagonal pairs (a trot) on half an ellipse, and the objective
# charges the realism gate's cost (foot slip above 5 mm per stance, speed above 1.1 x the
# kinematic speed) so the search does not buy speed with sliding feet. Every search
# rejects, before simulating it, a gait whose joint step at the 20 ms deploy sample
# period is more than the servos turn (12 deg); the ellipse asks for pi/8 of the
# rectangle's peak foot speed, so more fast gaits are ones deploy can send.
seed: 0

env:
  max_cycles: 10
  phase_order: trot
  shape: ellipse
  action_fields: [xs_mm, xg_mm, zm_mm, beta, period_s]
  realism_weight: 5.0       # a gait at twice the slip limit loses 5 (a 0.05 m/s error: 1)
  randomize: true           # every trial meets another world (vary_episode_seed)...
  randomize_options:
    latency_range_s: [0.040, 0.100]

search:
  sampler: cmaes
  n_trials: 120
  cycles: 5
  warmup_cycles: 1
  episode_seed: 0
  vary_episode_seed: true
  study: fast
  realism: "off"            # "reject" scores any gait past a limit like a fall

eval:
  target_speeds_mps: [0.05, 0.10, 0.15, 0.20, 0.25, 0.30]
  seed: 100000
  episodes: 2
  cycles: 10
