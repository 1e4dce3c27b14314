"""A training whose SUMO worker is SIGKILLed part-way against the same training unkilled
(same seed and budget), for issue 42's "a killed run's model is as good" (docs/training.md):

    python reports/scripts/kill_a_worker.py plain OUT     # and, beside it:
    python reports/scripts/kill_a_worker.py killed OUT
    python -m sb3_corridor.evaluate --scenario congested --cv-rate 0.67 --episodes 100 \
        --seed 1 --policy OUT/plain/mappo/congested-quick_1/best_model.zip \
        OUT/killed/mappo/congested-quick_1/best_model.zip nocontrol empty --json eval.json

``killed`` kills one simulation worker once the run's first checkpoint exists.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.workers import kill_a_simulation_worker  # noqa: E402


def main(which: str, out_root: str) -> int:
    out = Path(out_root) / which
    train = [
        "--algo",
        "mappo",
        "--scenario",
        "congested",
        "--preset",
        "quick",
        "--seed",
        "3",
        "-n",
        "4e5",
    ]
    cmd = [sys.executable, "-m", "sb3_corridor.train", *train, "-f", str(out)]
    start = time.time()
    with open(Path(out_root) / f"{which}.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        if which == "killed":
            kill_a_simulation_worker(proc.pid, lambda: any(out.rglob("run_state.json")), 3000)
            print(f"killed a worker at {time.time() - start:.0f} s", flush=True)
        code = proc.wait()
    print(f"exit {code} after {time.time() - start:.0f} s")
    return code


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
