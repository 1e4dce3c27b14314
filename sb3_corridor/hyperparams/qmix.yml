# QMIX (paper Appendix C): agent Q-network [128, 128] on the 19-d local observation,
# monotonic mixing hypernetwork (hidden 64) on the global state, epsilon-greedy, target
# networks, replay of joint transitions. Actions: 5 accelerations x 3 lane commands
# (env action_mode: discrete). Budget, curriculum, evaluation and env options come from
# mappo.yml's block of the same name (shared_with).
shared_with: mappo
default:
  policy: qmix
  learning_rate: 5.0e-4
  buffer_size: 500000         # agent-steps (joint transitions x slots)
  learning_starts: 10000      # agent-steps of uniform random actions first
  batch_size: 32              # joint transitions per gradient step
  train_freq: 1               # vector steps between gradient steps
  gradient_steps: 1
  gamma: 0.99
  target_update_interval: 20000   # agent-steps
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  max_grad_norm: 10.0
  # one gradient step per vector step: a second torch thread contends with the 4 SUMO
  # processes (python -m sb3_corridor.benchmark threads: 1.26x faster with 1, idle machine)
  num_threads: 1
quick:
  buffer_size: 200000
  learning_starts: 5000
paper: {}
