"""Pretrained models shipped inside the package, named ``pretrained:<name>``.

``index.json`` lists each model: its file (beside this module), the scenario it was
trained on, how it was trained (the command and the commit) and what it measured. The
files are ordinary SB3 zips; like every saved model they load weights only
(``algos.registry.load_model``), so a shipped file cannot run code.

``python -m sb3_corridor.evaluate --policy pretrained:list`` prints the list and
``--policy pretrained:<name>`` evaluates one like any saved model.
"""

from __future__ import annotations

import json
from importlib.resources import files
from pathlib import Path
from typing import Any

PREFIX = "pretrained:"
FOLDER = Path(str(files("sb3_corridor") / "pretrained"))


def index() -> dict[str, dict[str, Any]]:
    """The shipped models by name (``index.json``)."""
    return json.loads((FOLDER / "index.json").read_text())


def is_pretrained(policy: str) -> bool:
    """Whether ``policy`` names a shipped model (``pretrained:<name>``)."""
    return policy.startswith(PREFIX)


def model_file(policy: str) -> str:
    """The file of ``pretrained:<name>``; ``ValueError`` naming the known ones otherwise."""
    name = policy[len(PREFIX) :]
    models = index()
    if name not in models:
        known = ", ".join(models) or "none"
        raise ValueError(
            f"policy: no pretrained model {name!r}; shipped: {known} (list them with "
            "--policy pretrained:list)"
        )
    return str(FOLDER / models[name]["file"])


def format_list() -> str:
    """The shipped models, one block each: name, what it is, how it was trained."""
    lines = []
    for name, entry in index().items():
        lines += [
            f"pretrained:{name}  ({entry['scenario']}, {entry['policy']})",
            f"  {entry['description']}",
            f"  trained with: {entry['command']}  (commit {entry['commit']})",
            f"  measured: {entry['measured']}",
        ]
    return "\n".join(lines)
