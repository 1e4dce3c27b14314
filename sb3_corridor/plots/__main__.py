"""``python -m sb3_corridor.plots``: the same tool as ``python -m sb3_corridor.plot``."""

import sys

from sb3_corridor.plots.cli import main

if __name__ == "__main__":
    sys.exit(main())
