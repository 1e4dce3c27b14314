"""The experiment grid runner: a YAML spec of methods x scenarios x budgets x seeds,
resolved (``spec``, ``plan``), trained and evaluated resumably by a scheduler on a local
or Ray backend (``scheduler``, ``backends``), and reported (``report``). Its command is
``python -m sb3_corridor.experiments grid SPEC.yml`` (``experiments.cli``); the specs of
our own experiments are ``sb3_corridor/experiments/specs/``.
"""
