# seeds-quick-own.yml with the platoon's corridor draw trained as an option (policy
# option corridor_update: option, algos.options: each draw credited with the team's mean
# reward to its episode's end, its own clip, entropy coefficient and value head), on the
# same 10 training seeds (issue 40, item 7). Seed 2 first: with the joint corridor it held
# the side without a rescue lane the whole run.
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick-option.yml --jobs 2
#   python -m sb3_corridor.plot quality --models logs/grids/seeds-quick-option \
#       --baselines throttle heuristic yield-always --out plots/seeds-quick-option
#
# Cost: 10 runs of 8e5 agent-steps (~13 min alone on the 2 cores, ~25 min each two side by
# side), then 2 columns x (4 baselines + 10 models) x 50 episodes. Resumable.
name: seeds-quick-option
out: logs/grids/seeds-quick-option
reports: reports/grids
seeds: [2, 0, 1, 3, 4, 5, 6, 7, 8, 9]
budgets: [8.0e+5]
scenarios:
  - congested
methods:
  hier-gat-option:
    algo: mappo
    policy: hier-gat
    preset: quick
    hyperparams:
      policy_kwargs: {action_mode: maneuver, local_context: true, control_log_std: [-1.2, -1.2],
                      corridor_credit: effect, shared_corridor: true, corridor_update: option}
    env_kwargs: {corridor_commit: true, cv_term_credit: own}
    label: "hier-gat (GNN-MAPPO), --preset quick, the corridor draw trained as an option"
evaluation:
  cv_rates: [0.67, 1.0]
  episodes: 50
  seed: 1
  baselines: [empty, nocontrol, heuristic, yield-always]
  model: best
