"""Optuna studies over the reward weights and the algorithms' main hyperparameters.

``samplers`` (rl-zoo3 style: ``sample_<algo>_params`` + a converter to constructor
arguments, plus the env's reward weights, which zoo never samples), ``objective`` (a
short training run judged by its periodic evaluation, with pruning), ``study`` (storage:
an Optuna journal file by default, any RDB URL such as PostgreSQL for many machines;
parallel trials are worker *processes*, libsumo allowing one simulation per process),
``export`` (best trial -> a ``tuned`` block of ``hyperparams/<algo>.yml``), ``cli``.
"""
