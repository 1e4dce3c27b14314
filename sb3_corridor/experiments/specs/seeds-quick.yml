# Every seed of the quick preset (issue 40, item 7): `--scenario congested --preset quick`,
# the command make run trains, as the preset is at the commit it runs from (its first runs,
# at 61dbb2b, were the design before the committed platoon corridor: reports/findings.md,
# "Why seeds of --preset quick fail"), on 10 training seeds, evaluated on 100 shared held-out
# episodes at 33 / 67 / 100 % CV beside the rule and the constant corridor. How many seeds
# reach the rule, and each seed's curve (plot quality), before any fix is tried.
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick.yml --dry-run
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick.yml --jobs 2
#   python -m sb3_corridor.plot quality --models logs/grids/seeds-quick \
#       --baselines throttle heuristic yield-always --out plots/seeds-quick
#
# Cost: 10 runs of 8e5 agent-steps (~13 min alone on the 2 cores, ~25 min each two side by
# side), then 3 columns x (5 baselines + 10 models) x 100 episodes. Resumable: the same
# command continues a killed grid (finished runs and evaluated cells are kept).
name: seeds-quick
out: logs/grids/seeds-quick
reports: reports/grids
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
budgets: [8.0e+5]
scenarios:
  - congested
methods:
  hier-gat: {algo: mappo, policy: hier-gat, preset: quick, label: "hier-gat (GNN-MAPPO), --preset quick"}
evaluation:
  cv_rates: [0.33, 0.67, 1.0]
  episodes: 100
  seed: 1
  baselines: [empty, nocontrol, throttle, heuristic, yield-always]
  model: best
