# seeds-quick-shared.yml with the CV-mean reward terms paid per slot (env option
# cv_term_credit: own: each CV its own speed / smoothness instead of the CVs' mean, the
# slots' sum unchanged), on the same 10 training seeds (issue 40, item 7; issue 41).
# reports/findings.md, "Seeds that stop".
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick-own.yml --jobs 2
#   python -m sb3_corridor.plot quality --models logs/grids/seeds-quick-own \
#       --baselines throttle heuristic yield-always --out plots/seeds-quick-own
#
# Cost: 10 runs of 8e5 agent-steps (~13 min alone on the 2 cores, ~25 min each two side by
# side), then 2 columns x (4 baselines + 10 models) x 50 episodes. Resumable.
name: seeds-quick-own
out: logs/grids/seeds-quick-own
reports: reports/grids
seeds: [0, 2, 1, 3, 4, 5, 6, 7, 8, 9]
budgets: [8.0e+5]
scenarios:
  - congested
methods:
  hier-gat-own:
    algo: mappo
    policy: hier-gat
    preset: quick
    hyperparams:
      policy_kwargs: {action_mode: maneuver, local_context: true, control_log_std: [-1.2, -1.2],
                      corridor_credit: effect, shared_corridor: true}
    env_kwargs: {corridor_commit: true, cv_term_credit: own}
    label: "hier-gat (GNN-MAPPO), --preset quick, the CVs' speed and smoothness credited per slot"
evaluation:
  cv_rates: [0.67, 1.0]
  episodes: 50
  seed: 1
  baselines: [empty, nocontrol, heuristic, yield-always]
  model: best
