"""``python -m sb3_corridor.train``: see :mod:`sb3_corridor.training.cli`."""

import sys

from sb3_corridor.training.cli import main

if __name__ == "__main__":
    sys.exit(main())
