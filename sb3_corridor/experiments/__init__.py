"""Experiment suite: regenerate the paper's tables (I-VIII) from our own trained runs.

``tables`` defines the grids, ``methods`` recognises runs, ``grid`` evaluates cells with a
resumable cache, ``training_logs`` reads learning curves and timings, ``report`` writes
Markdown / JSON, ``cli`` is ``python -m sb3_corridor.experiments``.
"""
