"""Collisions and unfinished episodes of several models, pooled per variant and CV rate,
from ``evaluate --json`` files (issue 42's "every learned row pooled <= 0.3 %").

    python -m sb3_corridor.evaluate --scenario S --cv-rate R --episodes 20 --seed 1 \\
        --policy M1.zip M2.zip ... --json OUT/S-R.json        # per variant and rate
    python reports/scripts/learned_collisions.py OUT/*.json
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path


def main(paths: list[str]) -> None:
    print("| variant | CV | episodes | collisions (CV-caused) | unfinished | slowest model [s] |")
    print("|---|---|---|---|---|---|")
    total = [0, 0, 0]
    for path in sorted(paths):
        rows = json.loads(Path(path).read_text())
        eps = [e for r in rows for e in r["per_episode"]]
        hit = sum(bool(e.get("collisions")) for e in eps)
        by_cv = sum(any(c.get("cause") == "cv" for c in e.get("collisions", [])) for e in eps)
        stuck = sum(r["unfinished"] for r in rows)
        slow = max(rows, key=lambda r: r["t_emv"]["mean"])
        seed = re.search(r"_s(\d+)-", slow["policy"])
        name = f"seed {seed.group(1)}" if seed else Path(slow["policy"]).parent.name
        variant, rate = Path(path).stem.rsplit("-", 1)
        print(f"| {variant} | {float(rate):.0%} | {len(eps)} | {hit} ({by_cv}) | {stuck} | "
              f"{name}: {slow['t_emv']['mean']:.1f} |")  # fmt: skip
        total = [total[0] + len(eps), total[1] + hit, total[2] + stuck]
    n, hit, stuck = total
    print(f"\npooled: {hit} of {n} episodes with a collision ({hit / n:.2%}), {stuck} unfinished")


if __name__ == "__main__":
    main(sys.argv[1:])
