algo: mappo
seed: 5
policy: hier-gat
n_timesteps: 800000.0
n_envs: 2
env_kwargs:
  max_vehicles: 72
  time_penalty: 9.0
  action_mode: maneuver
  reward_weights:
    path_shaping: 2.0
  reward_constants:
    corridor_capacity: 12
    corridor_margin: 0.3
    shaping_gamma: 0.99
  corridor_commit: true
  cv_term_credit: own
curriculum:
- start: 0.0
  density: 78-85
  cv_rate: 0.67-1.0
- start: 0.3
  density: 78-85
  cv_rate: 0.33-1.0
eval:
  freq: 50000
  episodes: 10
  env_kwargs:
    vehicles: 9-12
    cv_rate: 0.33-1.0
    density: 78-85
save_freq: 50000
scenario: congested
hyperparams:
  learning_rate: 0.0003
  critic_learning_rate: 0.001
  n_steps: 64
  batch_size: 1088
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    action_mode: maneuver
    local_context: true
    control_log_std:
    - -1.2
    - -1.2
    corridor_credit: effect
    shared_corridor: true
algo_kwargs:
  learning_rate: 0.0003
  critic_learning_rate: 0.001
  n_steps: 64
  batch_size: 1088
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    action_mode: maneuver
    local_context: true
    control_log_std:
    - -1.2
    - -1.2
    corridor_credit: effect
    shared_corridor: true
    observation_layout:
      max_vehicles: 72
      v2x: true
      incident: false
      follower: false
      junction: false
env:
  road_length: 200.0
  lanes: 2
  lane_width: 3.5
  speed_limit: 13.89
  upstream_length: 100.0
  downstream_length: 300.0
  bottleneck_length: 200.0
  bottleneck_speed: 5.0
  step_length: 0.5
  time_limit: 120.0
  vehicles:
  - 31
  - 34
  density: null
  cv_rate:
  - 0.67
  - 1.0
  position_noise: 1.0
  speed_mean: 5.0
  speed_std: 0.5
  speed_range:
  - 3.5
  - 6.5
  length_mean: 4.5
  length_std: 1.0
  length_range:
  - 2.0
  - 8.0
  min_gap: 2.5
  hv_sigma: 0.5
  hv_speed_gain: null
  cv_accel: 4.0
  cv_decel: 4.5
  cv_max_speed: null
  emv_depart_pos: -50.0
  emv_depart_speed: 8.0
  emv_speed: 12.0
  emv_lane: null
  emv_length: 6.5
  emv_width: 2.16
  bluelight: false
  bluelight_reactiondist: 50.0
  lateral_resolution: 0.25
  traffic: jam
  sublane: true
  vehicle_width: 1.8
  min_gap_lat: 0.3
  hv_min_gap_lat: 0.6
  cv_safety: true
  max_speed_lat: 1.0
  emv_lateral: gap
  emv_lookahead: 60.0
  hv_compliance: 0.5
  siren_range: 25.0
  siren_reaction_time: 1.0
  v2x: true
  v2x_range: 300.0
  v2x_latency: 0.1
  v2x_loss: 0.0
  queue_upstream: 0.0
  emv_count: 1
  emv_headway:
  - 5.0
  - 25.0
  incident_vehicles: 0
  incident_lane: null
  incident_position:
  - 120.0
  - 170.0
  junction: false
  signal_red:
  - 10.0
  - 40.0
  emv_turn: null
  emv_red_speed: 5.0
  preempt_distance: 0.0
  observe_variants: []
  sumo_args: []
  reward_weights:
    emv_progress: 5.0
    corridor_clearance: 2.0
    collision: 1.0
    traffic_efficiency: 0.5
    smoothness: 0.2
    path_shaping: 2.0
  reward_constants:
    corridor_length: 50.0
    corridor_capacity: 12
    collision_penalty: -10.0
    normal_speed: 4.5
    smoothness_scale: 0.1
    corridor_margin: 0.3
    shaping_gamma: 0.99
  max_vehicles: 72
  n_agent_slots: 34
  cv_mode: controlled
  backend: auto
  action_mode: maneuver
  planner_interval: 5
  schedule_file: null
  time_penalty: 9.0
  corridor_commit: true
  cv_term_credit: own
eval_env:
  road_length: 200.0
  lanes: 2
  lane_width: 3.5
  speed_limit: 13.89
  upstream_length: 100.0
  downstream_length: 300.0
  bottleneck_length: 200.0
  bottleneck_speed: 5.0
  step_length: 0.5
  time_limit: 120.0
  vehicles:
  - 31
  - 34
  density:
  - 78.0
  - 85.0
  cv_rate:
  - 0.33
  - 1.0
  position_noise: 1.0
  speed_mean: 5.0
  speed_std: 0.5
  speed_range:
  - 3.5
  - 6.5
  length_mean: 4.5
  length_std: 1.0
  length_range:
  - 2.0
  - 8.0
  min_gap: 2.5
  hv_sigma: 0.5
  hv_speed_gain: null
  cv_accel: 4.0
  cv_decel: 4.5
  cv_max_speed: null
  emv_depart_pos: -50.0
  emv_depart_speed: 8.0
  emv_speed: 12.0
  emv_lane: null
  emv_length: 6.5
  emv_width: 2.16
  bluelight: false
  bluelight_reactiondist: 50.0
  lateral_resolution: 0.25
  traffic: jam
  sublane: true
  vehicle_width: 1.8
  min_gap_lat: 0.3
  hv_min_gap_lat: 0.6
  cv_safety: true
  max_speed_lat: 1.0
  emv_lateral: gap
  emv_lookahead: 60.0
  hv_compliance: 0.5
  siren_range: 25.0
  siren_reaction_time: 1.0
  v2x: true
  v2x_range: 300.0
  v2x_latency: 0.1
  v2x_loss: 0.0
  queue_upstream: 0.0
  emv_count: 1
  emv_headway:
  - 5.0
  - 25.0
  incident_vehicles: 0
  incident_lane: null
  incident_position:
  - 120.0
  - 170.0
  junction: false
  signal_red:
  - 10.0
  - 40.0
  emv_turn: null
  emv_red_speed: 5.0
  preempt_distance: 0.0
  observe_variants: []
  sumo_args: []
  reward_weights:
    emv_progress: 5.0
    corridor_clearance: 2.0
    collision: 1.0
    traffic_efficiency: 0.5
    smoothness: 0.2
    path_shaping: 2.0
  reward_constants:
    corridor_length: 50.0
    corridor_capacity: 12
    collision_penalty: -10.0
    normal_speed: 4.5
    smoothness_scale: 0.1
    corridor_margin: 0.3
    shaping_gamma: 0.99
  max_vehicles: 72
  n_agent_slots: null
  cv_mode: controlled
  backend: auto
  action_mode: maneuver
  planner_interval: 5
  schedule_file: null
  time_penalty: 9.0
  corridor_commit: true
  cv_term_credit: own
stages:
- start: 0.0
  vehicles:
  - 31
  - 34
  cv_rate:
  - 0.67
  - 1.0
- start: 0.3
  vehicles:
  - 31
  - 34
  cv_rate:
  - 0.33
  - 1.0
