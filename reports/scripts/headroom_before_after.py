"""Before / after table of two headroom reports (issue 42's fix of the phantom collisions):
per variant, CV rate and policy, T_EMV and the episodes with a collision.

    python reports/scripts/headroom_before_after.py OLD.json reports/headroom.json

OLD.json: the report before the fix, e.g. ``git show 3dcabf3:reports/headroom.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

POLICIES = ("nocontrol", "heuristic", "informed", "yield-always")


def cells(path: str) -> dict[tuple[str, str, str], dict]:
    data = json.loads(Path(path).read_text())
    return {(c["section"], c["label"], r["policy"]): r for c in data["columns"] for r in c["rows"]}


def main(old_path: str, new_path: str) -> None:
    old, new = cells(old_path), cells(new_path)
    print(
        "| variant | CV | policy | T_EMV before → after [s] | collisions before → after | "
        "unfinished before → after |"
    )
    print("|---|---|---|---|---|---|")
    for key in new:
        section, label, policy = key
        if policy not in POLICIES or key not in old:
            continue
        a, b = old[key], new[key]
        print(
            f"| {section} | {label.split(' ')[0]} | {policy} | {a['t_emv']['mean']:.2f} → "
            f"{b['t_emv']['mean']:.2f} | {100 * a['collision_rate']:.0f} % → "
            f"{100 * b['collision_rate']:.0f} % | {a['unfinished']} → {b['unfinished']} |"
        )


if __name__ == "__main__":
    main(*sys.argv[1:3])
