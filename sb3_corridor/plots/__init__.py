"""Figures from saved runs, reports and recorded episodes (``python -m sb3_corridor.plot``).

``recording`` plays one evaluation episode of a policy and keeps its trajectories (never
training); ``figures`` draws learning curves, time-space diagrams, strategy timelines,
planner attention, sweeps over CV penetration / density and a bird's-eye GIF.
"""
