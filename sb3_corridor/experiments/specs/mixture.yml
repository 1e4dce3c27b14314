# One model for the three variants where a fixed rule is wrong (issue 28): hier-gat under
# MAPPO, trained from scratch on congested-mix (3 lanes, each episode one variant: a closed
# lane, a second EMV, a signalised junction), evaluated in each variant's columns on the
# same 100 episodes as the variants ablation (seed 1) beside both rules.
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/mixture.yml --jobs 1
#
# Cost: two runs of 1.2e6 agent-steps (about 1 h each beside one other job on 2 cores, with
# the observation layout given since 3dcabf3; 90 agent slots a step), then
# 3 scenarios x 3 columns x (5 baselines + the model) x 100 episodes. The budget is 1.5x a
# per-variant model's (ablation-variants.yml: 8e5 each), half of the three together; the
# variants ablation's own mixture row (2.4e6) is that spec's. The baselines' cells are the
# headroom's and the benchmark's (same cell keys): `experiments headroom` fills them too.
name: mixture
out: logs/grids/mixture
reports: reports/grids
seeds: [0, 1]
budgets: [1.2e+6]
scenarios:
  - congested-incident
  - congested-2emv          # 2 lanes: the mixture model runs on a road narrower than its own
  - congested-junction
methods:
  mix-hier-gat:
    algo: mappo
    policy: hier-gat
    preset: quick
    train_on: congested-mix
    label: "hier-gat, one model on the mixture (congested-mix)"
evaluation:
  cv_rates: [0.33, 0.67, 1.0]
  episodes: 100
  seed: 1
  baselines: [empty, nocontrol, throttle, heuristic, informed]
  model: best
