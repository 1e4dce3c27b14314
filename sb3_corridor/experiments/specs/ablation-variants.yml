# The ablation where a fixed rule is wrong (issue 28): hierarchical GAT vs flat GAT vs MLP
# under MAPPO, trained from scratch on each variant of `congested` (a closed lane, a second
# EMV, a signalised junction) and evaluated on 100 shared episodes at 33 / 67 / 100 % CV
# beside the plain rule and the informed rule that knows the variant.
#
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/ablation-variants.yml --dry-run
#   python -m sb3_corridor.experiments grid sb3_corridor/experiments/specs/ablation-variants.yml --jobs 2
#
# Cost (docs/grids.md): 9 runs of the congested-quick preset (8e5 agent-steps, 10-37 min
# each on a shared core) and the mixture's run (2.4e6), then 3 scenarios x 3 columns x
# (5 baselines + 3 models) x 100 episodes (+ the mixture's model in every column). One training seed: adding seeds 1
# and 2 to `seeds` later trains only their runs (every finished run and cell is kept). `preempt` is not a row here (it needs a
# junction and the baselines are the same for every scenario): the benchmark has it.
name: ablation-variants
out: logs/grids/ablation-variants
reports: reports/grids         # the reports (Markdown + JSON), kept in the repository
seeds: [0]
budgets: [8.0e+5]           # agent-steps per run: the congested-quick preset's budget
scenarios:
  - congested-incident      # 3 lanes, one closed 120-170 m in (envs/scenarios.py)
  - congested-2emv          # a second EMV 5-25 s behind the first
  - congested-junction      # 3 lanes to a signalised junction; the EMV turns or not
methods:                    # preset quick on congested-* = hyperparams blocks congested <- congested-quick
  hier-gat: {algo: mappo, policy: hier-gat, preset: quick, label: "hier-gat (GNN-MAPPO)"}
  flat-gat:
    algo: mappo
    policy: flat-gat
    preset: quick
    label: "flat-gat (w/o hierarchy: lateral commands)"
    env_kwargs: {action_mode: lateral, corridor_commit: false}  # no corridor lane to hold
    # the preset's corridor options are the planner's: off for a flat policy (-params
    # mappings merge into the preset's since 451d281, so they are named; the incident's
    # corridor option and platoon strategy numbers since 41650ec)
    hyperparams: {policy_kwargs: {action_mode: lateral, local_context: true, control_log_std: null,
                                  shared_corridor: false, corridor_credit: all, corridor_context: false,
                                  corridor_update: joint, strategy_noise: independent}}
  mlp: {algo: mappo, policy: mlp, preset: quick, label: "mlp (w/o graph)"}
  # one model for all three (issue 28): trained once on congested-mix (3 lanes, each
  # episode one variant), evaluated in every scenario's columns; on congested-2emv
  # (2 lanes) it runs on a road narrower than the one it trained on. Its budget is the
  # three per-variant models' together: it replaces them, and at 8e5 it saw a third of
  # each variant's episodes (90 agent slots a step, not 51-60: 8e5 agent-steps are 57 %
  # of the env-steps of a per-variant run, spread over three variants)
  mix-hier-gat:
    algo: mappo
    policy: hier-gat
    preset: quick
    train_on: congested-mix
    budgets: [2.4e+6]
    label: "hier-gat, one model on the mixture (congested-mix)"
evaluation:
  cv_rates: [0.33, 0.67, 1.0]
  episodes: 100
  seed: 1                   # the benchmark's seed root; training and model selection use others
  baselines: [empty, nocontrol, throttle, heuristic, informed]
  model: best
