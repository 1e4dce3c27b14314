"""``python -m sb3_corridor.plot``: see :mod:`sb3_corridor.plots.cli`."""

import sys

from sb3_corridor.plots.cli import main

if __name__ == "__main__":
    sys.exit(main())
