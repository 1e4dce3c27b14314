# The quick preset with the corridor committed (env option corridor_commit: each CV draws
# its lane once, knowing the EMV, and holds it) and credited only where it acts
# (corridor_credit: effect), on the 10 training seeds of seeds-quick.yml, everything else
# equal (issue 40, item 7); beside seeds-quick.yml (neither) and seeds-quick-effect.yml
# (the credit alone). reports/findings.md, "Why seeds of --preset quick fail".
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick-commit.yml --jobs 2
#   python -m sb3_corridor.plot quality --models logs/grids/seeds-quick-commit \
#       --baselines throttle heuristic yield-always --out plots/seeds-quick-commit
#
# Cost: 10 runs of 8e5 agent-steps (~13 min alone on the 2 cores, ~25 min each two side by
# side), then 2 columns x (4 baselines + 10 models) x 50 episodes. Resumable.
name: seeds-quick-commit
out: logs/grids/seeds-quick-commit
reports: reports/grids
seeds: [1, 2, 3, 0, 4, 5, 6, 7, 8, 9]
budgets: [8.0e+5]
scenarios:
  - congested
methods:
  hier-gat-commit:
    algo: mappo
    policy: hier-gat
    preset: quick
    hyperparams:
      policy_kwargs: {action_mode: maneuver, local_context: true, control_log_std: [-1.2, -1.2],
                      corridor_credit: effect, shared_corridor: false}
    # the team mean, as when it ran (the preset credits per slot since "Seeds that stop")
    env_kwargs: {corridor_commit: true, cv_term_credit: team}
    label: "hier-gat (GNN-MAPPO), --preset quick, corridor committed and credited where it acts"
evaluation:
  cv_rates: [0.67, 1.0]
  episodes: 50
  seed: 1
  baselines: [empty, nocontrol, heuristic, yield-always]
  model: best
