# The mixture model of mixture.yml with one change: the CVs of an env step draw their
# corridor lane together (CorridorPolicy `shared_corridor`), so a new side of the
# corridor is explored by the whole platoon at once instead of by one CV against the rest.
# Same seeds, budget, scenarios and evaluation episodes as mixture.yml: its rows are the
# paired comparison (does a joint draw let the side follow the variant?).
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/mixture-shared.yml --jobs 2
#
# Cost: as mixture.yml (two runs of 1.2e6 agent-steps, about 1 h each on one core, then
# 3 scenarios x 3 columns x (5 baselines + the model) x 100 episodes; the baselines'
# cells are the benchmark's and the headroom's when their code is the same).
name: mixture-shared
out: logs/grids/mixture-shared
reports: reports/grids
seeds: [0, 1]
budgets: [1.2e+6]
scenarios:
  - congested-incident
  - congested-2emv          # 2 lanes: the mixture model runs on a road narrower than its own
  - congested-junction
methods:
  mix-shared-hier-gat:
    algo: mappo
    policy: hier-gat
    preset: quick
    train_on: congested-mix
    # the preset's policy_kwargs for congested-mix (hyperparams/mappo.yml), plus the option
    hyperparams:
      policy_kwargs: {action_mode: maneuver, local_context: true,
                      control_log_std: [-1.2, -1.2], corridor_context: true,
                      shared_corridor: true, corridor_credit: all}
    label: "hier-gat on the mixture, one corridor draw per step (shared_corridor)"
evaluation:
  cv_rates: [0.33, 0.67, 1.0]
  episodes: 100
  seed: 1
  baselines: [empty, nocontrol, throttle, heuristic, informed]
  model: best
