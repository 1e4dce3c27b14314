# The paper's ablations on `congested` (issue 27): hierarchical GAT vs flat GAT vs GCN vs
# MLP under MAPPO, and QMIX and MAAC with their own action sets; 3 training seeds each at
# one budget, evaluated on 100 shared episodes at 33 / 67 / 100 % CV against the baselines.
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/ablation.yml --dry-run
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/ablation.yml --jobs 1
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/ablation.yml --ray auto
#
# Cost (docs/grids.md): 18 runs of the congested-quick preset (8e5 agent-steps, 2 SUMO
# processes each, ~16 min on one free core), then 3 columns x (5 baselines + 18 models) x
# 100 episodes. congested-quick is the maneuver design (issue 27): the hierarchical
# variants (hier-gat, gcn, mlp) choose held manoeuvres; flat-gat has no planner, so it
# commands [accel, lane, lateral offset] every step (the lateral action mode) and
# measures "without the hierarchy" with the held manoeuvres gone too.
name: ablation
out: logs/grids/ablation
reports: reports/grids         # the reports (Markdown + JSON), kept in the repository
seeds: [0, 1, 2]
budgets: [8.0e+5]           # agent-steps per run: the congested-quick preset's budget
scenarios:
  - congested               # medium density, hv_compliance 0.5 (envs/scenarios.py)
methods:                    # preset quick on congested = hyperparams blocks congested <- congested-quick
  hier-gat: {algo: mappo, policy: hier-gat, preset: quick, label: "hier-gat (GNN-MAPPO)"}
  flat-gat:
    algo: mappo
    policy: flat-gat
    preset: quick
    label: "flat-gat (w/o hierarchy: lateral commands)"
    env_kwargs: {action_mode: lateral, corridor_commit: false}  # no corridor lane to hold
    # the preset's corridor options are the planner's: off for a flat policy (-params
    # mappings merge into the preset's since 451d281, so they are named)
    hyperparams: {policy_kwargs: {action_mode: lateral, local_context: true, control_log_std: null,
                                  shared_corridor: false, corridor_credit: all, corridor_context: false}}
  gcn: {algo: mappo, policy: gcn, preset: quick, label: "gcn (w/o attention)"}
  mlp: {algo: mappo, policy: mlp, preset: quick, label: "mlp (w/o graph)"}
  qmix: {algo: qmix, preset: quick, label: QMIX}
  maac: {algo: maac, preset: quick, label: MAAC}
evaluation:
  cv_rates: [0.33, 0.67, 1.0]
  episodes: 100
  seed: 1                   # the benchmark's seed root; training and model selection use others
  baselines: [empty, nocontrol, throttle, heuristic, yield-always]
  model: best
