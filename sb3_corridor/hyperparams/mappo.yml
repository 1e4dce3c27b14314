# MAPPO hyperparameters, rl-baselines3-zoo style: `default`, then blocks that override it
# (selected with --preset, or per scenario). Paper values: Appendix A / Sec. III-E.
default:
  policy: hier-gat
  n_timesteps: 1.0e6          # agent-steps (one per active or inactive slot per env step)
  n_envs: 4                   # simulations, one process each (libsumo); 4 keep 2 cores busy
  learning_rate: 3.0e-4       # actor
  critic_learning_rate: 1.0e-3
  n_steps: 128
  batch_size: 2304            # 4 env copies x 9 slots x 128 steps = 4608 rows: 2 minibatches
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  env_kwargs:
    max_vehicles: 26          # observation padding: fits the 20-25 vehicle generalization runs
    # The paper's reward is >= 0 every step and the episode ends when the EMV leaves, so it
    # pays to delay the EMV; a per-step cost above the largest step reward (~8.5) fixes
    # that (see EnvConfig.time_penalty). Set 0 for the paper's reward exactly.
    time_penalty: 9.0
  curriculum: paper           # paper | none | a list of {start, vehicles, cv_rate}
  eval:
    freq: 50000               # timesteps between evaluations
    episodes: 20
    env_kwargs: {vehicles: 9-12, cv_rate: 0.67-1.0}
  save_freq: 25000            # timesteps between checkpoints

# --preset quick: a small model that trains in <= 15 min on 2 CPU cores, then is evaluated
quick:
  n_timesteps: 4.0e5
  n_envs: 2
  n_steps: 64
  batch_size: 768             # 2 env copies x 12 slots x 64 steps = 1536 rows: 2 minibatches
  n_epochs: 5
  curriculum:
    - {start: 0.0, vehicles: 6-9, cv_rate: 0.67-1.0}
    - {start: 0.4, vehicles: 9-12, cv_rate: 0.33-1.0}
  eval:
    freq: 100000
    episodes: 10
    env_kwargs: {vehicles: 9-12, cv_rate: 0.67-1.0}
  save_freq: 50000

# --preset paper: the paper's curriculum and budget (10,000 episodes of ~80 steps with
# up to 9 agent slots; see `python -m sb3_corridor.benchmark train` for the projected time)
paper:
  n_timesteps: 7.2e6
  curriculum: paper
  eval:
    # each evaluation (20 episodes in a fresh worker process) stops training for ~25 s on
    # 2 cores: every 50k steps that is 144 of them (~1 h), every 250k 29 (~12 min)
    freq: 250000

# --scenario congested: blocks 'congested' <- 'congested-<preset>' apply instead of the
# paper presets (whose vehicle counts do not fit a jam). Curriculum over density
# (veh/km/lane, turned into the road's vehicle counts) and penetration, as the paper's
# over vehicles and penetration; model selection on the whole range (all three density
# levels' vehicle counts at the medium bottleneck, 0-100 % CV). With the default action
# mode the CVs change lanes and speed; --env-kwargs action_mode:hierarchical-lateral adds
# a lateral offset command (a rescue lane inside the lanes).
congested:
  env_kwargs:
    max_vehicles: 72          # the congested preset's padding (3 lanes / 400 m fit)
  curriculum:
    - {start: 0.0, density: 65-72.5, cv_rate: 0.67-1.0}
    - {start: 0.3, density: 78-85, cv_rate: 0.33-0.67}
    - {start: 0.7, density: 86-93, cv_rate: 0.0-0.33}
  eval:
    env_kwargs: {density: 65-93, cv_rate: 0.0-1.0}

# --scenario congested-mix: the three variants in one model (envs.scenarios); the second
# EMV's upstream queue on three lanes needs 96 vehicle rows (the family's 72 do not fit)
congested-mix:
  env_kwargs:
    max_vehicles: 96
  policy_kwargs: {corridor_context: true}

# the variants: the corridor head also reads the variant's fields (which lane is closed,
# where the EMV turns), so that the corridor's side can follow them (CorridorPolicy)
congested-incident:
  policy_kwargs: {corridor_context: true}
congested-2emv:
  policy_kwargs: {corridor_context: true}
congested-junction:
  policy_kwargs: {corridor_context: true}

congested-paper:
  n_timesteps: 7.2e6
  eval:
    freq: 250000

# --scenario congested --preset maneuver: the hierarchical policy whose strategies are
# manoeuvres the env executes and holds (action_mode maneuver, envs.actions), with the
# per-slot potential-based path_shaping term (envs.reward) and the clearance term counted
# with the EMV driver's lateral margin and no cap below a jam's blockers. The planner starts
# uniform (random plans at step 0); the refinements start with std 0.3 so that their
# noise cannot undo a yield.
congested-maneuver: &maneuver
  policy: hier-gat
  policy_kwargs:
    action_mode: maneuver
    local_context: true
    control_log_std: [-1.2, -1.2]
  n_timesteps: 1.5e6
  n_envs: 2
  n_steps: 64
  batch_size: 1088            # 2 env copies x 34 slots x 64 steps = 4352 rows: 4 minibatches
  n_epochs: 5
  env_kwargs:
    action_mode: maneuver
    reward_weights: {path_shaping: 2.0}
    reward_constants: {corridor_capacity: 12, corridor_margin: 0.3}
  curriculum:
    - {start: 0.0, density: 78-85, cv_rate: 0.67-1.0}
    - {start: 0.3, density: 78-85, cv_rate: 0.33-1.0}
    - {start: 0.6, density: 65-93, cv_rate: 0.33-1.0}
  eval:
    freq: 50000
    episodes: 10
    env_kwargs: {density: 78-85, cv_rate: 0.33-1.0}
  save_freq: 50000

# --scenario congested --preset quick: the maneuver design at a budget that fits the
# 30-minute time-to-quality target on 2 cores (issue 27); the curriculum keeps the medium
# density (the third stage of the maneuver preset is where its runs wobbled), eval every
# 50k agent-steps so that the time to 90 % of the rule is resolved to ~1 min.
#
# The platoon's corridor is one committed decision (issue 40, item 7): the CVs of an env
# step draw their corridor lane together (shared_corridor), each holds it from its first
# decision knowing the EMV on (corridor_commit), and the draw is credited only where it
# acts (corridor_credit: effect). Without them the corridor head stayed at P(lane 0)
# 0.48-0.58 and evaluation's argmax decided the seed (reports/findings.md, "Why seeds of
# --preset quick fail": seeds-quick.yml against seeds-quick-shared.yml). The CV-mean reward
# terms are paid per slot (cv_term_credit: own): with the team mean the per-slot return
# cannot tell the aggressive yield from the normal one, and runs drifted to the aggressive
# one (make run's seed 0 after issue 42's physics: 43 % at 67 % CV; with the own credit 77 %,
# reports/findings.md, "Seeds that stop"). The variants' and the mixture's quick runs
# inherit the platoon corridor; the own credit they do not (their blocks below).
congested-quick:
  <<: *maneuver
  n_timesteps: 8.0e5
  policy_kwargs:
    action_mode: maneuver
    local_context: true
    control_log_std: [-1.2, -1.2]
    shared_corridor: true
    corridor_credit: effect
  env_kwargs:
    action_mode: maneuver
    reward_weights: {path_shaping: 2.0}
    reward_constants: {corridor_capacity: 12, corridor_margin: 0.3}
    corridor_commit: true
    cv_term_credit: own
  curriculum:
    - {start: 0.0, density: 78-85, cv_rate: 0.67-1.0}
    - {start: 0.3, density: 78-85, cv_rate: 0.33-1.0}

# the variants' quick presets keep the team mean of the CV-mean reward terms: on
# congested-incident the own credit pulled the strategy head to accelerate (P 0.34-0.71,
# 28.7 s with lane 0 closed where every rule gives the floor), the team mean learned the
# yield (16.67 s there at 100k; reports/findings.md, "The corridor draw as an option");
# the other variants were measured with the team mean only
congested-2emv-quick: &variant_quick
  env_kwargs: {cv_term_credit: team}
congested-junction-quick: *variant_quick
congested-mix-quick: *variant_quick
# congested-incident's quick preset learns its corridor's side per closed lane (issue 40,
# item 1): the platoon's draw an option trained as a bandit (option_objective: value, the
# head fitted to each draw's return) and the platoon's strategies drawn per episode
# (strategy_noise: episode). Seed 0 with incident_lane [0, 2]: the informed side in 100 of
# 100 episodes of each case, where the option's clipped update and the joint one held the
# rule's side in both (reports/findings.md, "congested-incident: the side follows ...")
congested-incident-quick:
  env_kwargs: {cv_term_credit: team}
  policy_kwargs: {corridor_update: option, strategy_noise: episode}
  option_objective: value
