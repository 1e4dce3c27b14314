# TRPO (sb3-contrib) with the hierarchical GAT policy: the paper's "PPO -> TRPO" ablation.
# learning_rate is the critic's; the actor moves by a KL-constrained line search.
# Budget, curriculum, evaluation and env options come from mappo.yml (shared_with).
shared_with: mappo
default:
  policy: hier-gat
  learning_rate: 1.0e-3
  n_steps: 128
  batch_size: 2304            # critic minibatches
  n_critic_updates: 10
  gamma: 0.99
  gae_lambda: 0.95
  target_kl: 0.01
  cg_max_steps: 15
quick:
  n_steps: 64
  batch_size: 768
  n_critic_updates: 5
  # the policy step (15 Hessian-vector products through the GAT) on every 4th row and
  # 10 CG steps: without them the quick budget takes ~1 h on 2 cores instead of ~20 min
  sub_sampling_factor: 4
  cg_max_steps: 10
paper: {}
