"""``python -m sb3_corridor.experiments``: see :mod:`sb3_corridor.experiments.cli`."""

import sys

from sb3_corridor.experiments.cli import main

sys.exit(main())
