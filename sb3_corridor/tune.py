"""``python -m sb3_corridor.tune``: see :mod:`sb3_corridor.tuning.cli`."""

import sys

from sb3_corridor.tuning.cli import main

if __name__ == "__main__":
    sys.exit(main())
