"""The paper's tables and our benchmark, regenerated from our own runs.

``tables`` defines the paper's grids (Tables I-VIII), ``benchmark`` the baselines on
``congested`` and ``paper`` (``columns`` evaluates and prints its columns, ``headroom``
the variants where a fixed rule is wrong), ``quality`` time to quality, ``compute``
inference cost; ``cli`` is ``python -m sb3_corridor.experiments`` (its ``grid`` subtool
runs the grid runner, ``sb3_corridor.grid``). What they share with the grid runner (the
cell cache, run folders' facts, report formatting) is ``sb3_corridor.results``; the
specs of our grids are ``specs/``.
"""
