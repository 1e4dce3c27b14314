# seeds-quick-commit.yml with one corridor draw for all CVs of an env step
# (shared_corridor: the platoon's side, as the head that chooses it reads the global
# graph), the seed that flipped there (0) first (issue 40, item 7). reports/findings.md, "Why seeds of --preset quick fail".
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/seeds-quick-shared.yml --jobs 2
#   python -m sb3_corridor.plot quality --models logs/grids/seeds-quick-shared \
#       --baselines throttle heuristic yield-always --out plots/seeds-quick-shared
#
# Cost: 10 runs of 8e5 agent-steps (~13 min alone on the 2 cores, ~25 min each two side by
# side), then 2 columns x (4 baselines + 10 models) x 50 episodes. Resumable.
name: seeds-quick-shared
out: logs/grids/seeds-quick-shared
reports: reports/grids
seeds: [0, 2, 1, 3, 4, 5, 6, 7, 8, 9]
budgets: [8.0e+5]
scenarios:
  - congested
methods:
  hier-gat-shared:
    algo: mappo
    policy: hier-gat
    preset: quick
    hyperparams:
      policy_kwargs: {action_mode: maneuver, local_context: true, control_log_std: [-1.2, -1.2],
                      corridor_credit: effect, shared_corridor: true}
    # the team mean, as when it ran (the preset credits per slot since "Seeds that stop")
    env_kwargs: {corridor_commit: true, cv_term_credit: team}
    label: "hier-gat (GNN-MAPPO), --preset quick, one corridor draw per step, committed, credited where it acts"
evaluation:
  cv_rates: [0.67, 1.0]
  episodes: 50
  seed: 1
  baselines: [empty, nocontrol, heuristic, yield-always]
  model: best
