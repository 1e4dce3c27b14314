"""``python -m sb3_corridor.evaluate``: see :mod:`sb3_corridor.evaluation.cli`."""

import sys

from sb3_corridor.evaluation.cli import main

if __name__ == "__main__":
    sys.exit(main())
