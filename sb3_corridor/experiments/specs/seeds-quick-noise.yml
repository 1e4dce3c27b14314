# seeds-quick-option.yml with the platoon exploring together: the CVs of an env copy draw
# their strategies with one uniform number per episode (policy option strategy_noise:
# episode, algos.exploration), on the same 10 training seeds (issue 40, item 7). With
# independent draws a lone CV's yield among accelerating ones pays nothing, so a seed
# whose platoon starts out accelerating stays there (seeds 1, 7 and 8 of the option grid
# for 150-500k agent-steps; reports/findings.md, "Two equilibria of the strategy head").
# Seeds 1 and 8 first: the option grid's slowest.
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick-noise.yml --jobs 2
#   python -m sb3_corridor.plot quality --models logs/grids/seeds-quick-noise \
#       --baselines throttle heuristic yield-always --out plots/seeds-quick-noise
#
# Cost: 10 runs of 8e5 agent-steps (~25 min each two side by side on the 2 cores), then
# 2 columns x (4 baselines + 10 models) x 50 episodes. Resumable.
name: seeds-quick-noise
out: logs/grids/seeds-quick-noise
reports: reports/grids
seeds: [1, 8, 0, 2, 3, 4, 5, 6, 7, 9]
budgets: [8.0e+5]
scenarios:
  - congested
methods:
  hier-gat-noise:
    algo: mappo
    policy: hier-gat
    preset: quick
    hyperparams:
      policy_kwargs: {action_mode: maneuver, local_context: true, control_log_std: [-1.2, -1.2],
                      corridor_credit: effect, shared_corridor: true, corridor_update: option,
                      strategy_noise: episode}
    env_kwargs: {corridor_commit: true, cv_term_credit: own}
    label: "hier-gat (GNN-MAPPO), --preset quick, corridor as an option, the platoon's strategies drawn per episode"
evaluation:
  cv_rates: [0.67, 1.0]
  episodes: 50
  seed: 1
  baselines: [empty, nocontrol, heuristic, yield-always]
  model: best
