# MAAC (DQJL baseline, paper Appendix C): LSTM actor on the 19-d local observation with a
# binary yield / no-yield action (env action_mode: yield), centralized critic [256, 256, 512].
# Budget, simulations, curriculum, evaluation and env options come from mappo.yml's block
# of the same name (shared_with), so every algorithm trains under identical conditions.
shared_with: mappo
default:
  policy: maac
  learning_rate: 5.0e-4
  n_steps: 32                 # rollout length per slot; one update = one A2C step on it
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
quick: {}
paper: {}
